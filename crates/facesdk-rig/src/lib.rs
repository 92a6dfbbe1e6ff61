//! The facesdk rig: a geometry mesh rides on a lower-resolution control mesh.
//!
//! This crate implements the mesh side of Erdem's method ("A new method for generating
//! 3-D face models for personalized user interaction"): the node normals of the control
//! mesh (§2.3, step 1), the attachment of every geometry node to a control triangle
//! ([`attach`], §2.3) and the deformation that moves the geometry with the control
//! nodes ([`deform`], §2.4), and the global adaptation of the generic head to a
//! person's feature points ([`global_fit`], §2.2); and a shut eye's lids kept from
//! folding at its corners ([`untangle_lids`]).
//!
//! # Conventions
//! - Units are metres; the head frame is right-handed, +Y up, +Z out of the face, +X
//!   toward the person's left (the glTF frame).
//! - Triangles are counter-clockwise seen from outside the surface, so the right-hand
//!   normal `(B - A) x (C - A)` points outward.
//! - Positions are stored as [`glam::Vec3`] (12 bytes, the layout numpy and glTF use).
//!
//! This crate does not depend on Python; the binding crate `facesdk-py` wraps it.

mod attach;
mod deform;
mod error;
mod global;
mod lids;
mod mesh;
mod morph;
mod spatial;

pub use attach::{attach, attach_sided, Attachment, AttachmentRef, Sides};
pub use deform::{deform, deform_into, validate_attachment};
pub use error::RigError;
pub use global::{global_fit, FivePoints, GlobalFit};
pub use lids::{untangle_lids, LidNodes, Untangled, Untangling};
pub use mesh::{control_normals, control_normals_welded, validate_mesh};
pub use morph::{mix_rows, mix_targets, morph_targets, MorphRig, MorphTarget, Morpher, Smoothing};
