//! Least-squares kernels of the facesdk reconstruction (Erdem, §2.1).
//!
//! The Python SDK runs the paper's iteration (factor, upgrade, distance ratios,
//! rescale, repeat) and the refinement that follows it; the two inner solves it repeats
//! are here, because they are small dense problems solved many times per subject:
//!
//! - [`factorize`]: the orthographic factorization with missing marks,
//!   `q ≈ M S + t`, by Levenberg–Marquardt over motion, translation and shape at once.
//! - [`bundle_adjust`]: the perspective reprojection error over all camera poses,
//!   points and an optional shared focal length, with a Cauchy loss.
//!
//! - [`orthographic_step`] and [`perspective_eval`]: the numeric work of one pass of
//!   the paper's iteration (factor and upgrade; distance ratios, rescaling factors and
//!   error).
//!
//! The solvers eliminate the per-point 3×3 blocks (Schur complement) and solve the reduced
//! system with a dense Cholesky factorization.
//!
//! # Conventions
//! Camera frame x right, y down, z forward; `X_cam = R X + t`; pixel
//! `u = f x / z + c_x`, `v = f y / z + c_y`. Matrices are row-major `[[f64; 3]; 3]`.
//! All arithmetic is `f64`: the problems are small, and conditioning matters more than
//! speed per flop.

// Index loops over small fixed-size matrices read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

mod bundle;
mod dense;
mod error;
mod factor;
mod paper;

pub use bundle::{bundle_adjust, BundleOptions, BundleProblem, BundleReport, BundleState};
pub use error::ReconError;
pub use factor::{factorize, Affine, FactorReport};
pub use paper::{
    orthographic_step, paper_iteration, perspective_eval, BranchResult, IterationOptions,
    IterationResult, OrthoStep, PerspectiveEval,
};

/// One mark: which photo, which landmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mark {
    /// Index of the photo.
    pub view: u32,
    /// Index of the feature point.
    pub point: u32,
}

pub(crate) fn check_marks(
    marks: &[Mark],
    n_values: usize,
    n_views: usize,
    n_points: usize,
) -> Result<(), ReconError> {
    if marks.len() != n_values {
        return Err(ReconError::LengthMismatch {
            what: "measurements",
            expected: marks.len(),
            actual: n_values,
        });
    }
    if marks.is_empty() {
        return Err(ReconError::NoMarks);
    }
    for (index, m) in marks.iter().enumerate() {
        if m.view as usize >= n_views {
            return Err(ReconError::IndexOutOfRange {
                mark: index,
                what: "view",
                value: m.view,
                count: n_views,
            });
        }
        if m.point as usize >= n_points {
            return Err(ReconError::IndexOutOfRange {
                mark: index,
                what: "point",
                value: m.point,
                count: n_points,
            });
        }
    }
    Ok(())
}

pub(crate) fn all_finite<'a>(xs: impl IntoIterator<Item = &'a f64>) -> bool {
    xs.into_iter().all(|x| x.is_finite())
}
