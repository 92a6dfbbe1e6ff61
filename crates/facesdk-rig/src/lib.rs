//! The facesdk rig: a geometry mesh rides on a lower-resolution control mesh.
//!
//! This crate implements the mesh side of Erdem's method ("A new method for generating
//! 3-D face models for personalized user interaction"): the node normals of the control
//! mesh (§2.3, step 1), on which the attachment of geometry nodes and their deformation
//! (§2.4) are built.
//!
//! # Conventions
//! - Units are metres; the head frame is right-handed, +Y up, +Z out of the face, +X
//!   toward the person's left (the glTF frame).
//! - Triangles are counter-clockwise seen from outside the surface, so the right-hand
//!   normal `(B - A) x (C - A)` points outward.
//! - Positions are stored as [`glam::Vec3`] (12 bytes, the layout numpy and glTF use).
//!
//! This crate does not depend on Python; the binding crate `facesdk-py` wraps it.

mod error;
mod mesh;

pub use error::RigError;
pub use mesh::{control_normals, validate_mesh, TriangleIndex};
