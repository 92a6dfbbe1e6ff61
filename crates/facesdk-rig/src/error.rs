//! The one error type of the rig.

/// Everything that can go wrong when the rig is given a mesh.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "triangle {triangle} refers to vertex {index}, but there are only {vertex_count} vertices"
    )]
    IndexOutOfRange {
        /// The offending triangle.
        triangle: usize,
        /// The vertex index it holds.
        index: u32,
        /// How many vertices the mesh has.
        vertex_count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFiniteVertex {
        /// The offending vertex.
        vertex: usize,
    },
    /// A triangle has (nearly) zero area, so it has no normal.
    #[error("triangle {triangle} is degenerate (zero area)")]
    DegenerateTriangle {
        /// The offending triangle.
        triangle: usize,
    },
    /// The mesh has no triangles.
    #[error("the mesh has no triangles")]
    Empty,
}
