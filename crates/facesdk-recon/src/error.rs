//! The one error type of the reconstruction kernels.

/// Invalid input to a kernel. Numerical trouble is not an error: the solvers stop and
/// report how far they got.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReconError {
    /// Two arrays that must have one entry per mark (or per view, per point) differ.
    #[error("{what}: expected {expected} entries, got {actual}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        actual: usize,
    },
    /// A mark refers to a view or point that does not exist.
    #[error("mark {mark}: {what} index {value} is out of range (there are {count})")]
    IndexOutOfRange {
        /// The offending mark.
        mark: usize,
        /// `"view"` or `"point"`.
        what: &'static str,
        /// The index it holds.
        value: u32,
        /// How many there are.
        count: usize,
    },
    /// An input number is NaN or infinite.
    #[error("{what} contains a non-finite number")]
    NonFinite {
        /// Which array.
        what: &'static str,
    },
    /// There is nothing to solve.
    #[error("there are no marks")]
    NoMarks,
    /// The marks do not determine a metric shape (the metric upgrade has no solution).
    #[error("the marks do not determine a 3-D shape (metric upgrade failed)")]
    Degenerate,
    /// A parameter is out of its domain.
    #[error("{what} must be positive")]
    NotPositive {
        /// Which parameter.
        what: &'static str,
    },
}
