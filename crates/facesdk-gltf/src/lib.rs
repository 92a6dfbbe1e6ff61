//! GLB writer of facesdk: meshes of triangle primitives with normals, UVs and morph
//! targets; materials with PNG, JPEG or WebP textures; morph-weight animations; typed
//! data arrays for readers that re-animate a model; optionally `KHR_mesh_quantization`
//! and `EXT_meshopt_compression`.
//!
//! Written with `gltf-json` and checked in the tests by the `gltf` reader (and, from
//! Python, by pygltflib, trimesh and the Khronos glTF-Validator: 0 errors, 0 warnings
//! for every option). The output follows the glTF 2.0 conventions facesdk uses
//! everywhere: metres, +Y up, +Z out of the face.
//!
//! # Layout of a file
//! - One node per [`Mesh`], named like it, in one scene; a mesh has one or more
//!   [`Primitive`]s (TRIANGLES). A mesh with morph targets names them in
//!   `mesh.extras.targetNames` and has `mesh.weights` all zero; every one of its
//!   primitives has that many targets, in that order (a glTF rule).
//! - Every [`Animation`] drives the `weights` of every node whose mesh has targets (one
//!   sampler, one channel per such node), so all of them must name the same targets.
//! - Data arrays ([`DataArray`]) are accessors that nothing in the scene uses; the
//!   scene's `extras.facesdk.arrays` maps each name to its accessor index.
//! - One binary buffer (the GLB's) holds everything, every view 4-byte aligned. With
//!   meshopt, compressed views point into it and their uncompressed layout lives in a
//!   second, data-less fallback buffer, as `EXT_meshopt_compression` specifies.
//!
//! # Options
//! See [`Options`] for quantization (its precision), meshopt and sparse targets.
//! [`decompress_glb`] turns a meshopt file back into a plain one for readers without
//! the extension.
//!
//! This crate depends on no other facesdk crate but `facesdk-mesh` (the triangle
//! check), and on no Python.

mod buffer;
mod check;
mod decode;
mod error;
mod glb;
mod order;
mod quantize;
mod simplify;
mod write;

pub use decode::decompress_glb;
pub use error::{ExportError, Place};
pub use order::{gather_rows, moving_vertices, optimize_order, Order, RowsError};
pub use simplify::{simplify, Simplified, SimplifyLimits};
pub use write::write_glb;

/// Per-vertex displacements of one morph target of a primitive.
#[derive(Debug, Clone, Copy)]
pub struct Target<'a> {
    /// Position displacements, one per vertex, metres.
    pub positions: &'a [[f32; 3]],
    /// Normal displacements, one per vertex, if any.
    pub normals: Option<&'a [[f32; 3]]>,
}

/// A triangle list with its vertex attributes and morph targets.
#[derive(Debug, Clone, Default)]
pub struct Primitive<'a> {
    /// Vertex positions, metres.
    pub positions: &'a [[f32; 3]],
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: &'a [[u32; 3]],
    /// Vertex normals (written normalized; a zero normal is an error).
    pub normals: Option<&'a [[f32; 3]]>,
    /// Texture coordinates (glTF's: origin at the top-left of the image).
    pub uvs: Option<&'a [[f32; 2]]>,
    /// Index into [`Scene::materials`]; `None` is glTF's default material.
    pub material: Option<usize>,
    /// One entry per name in [`Mesh::target_names`], in that order.
    pub targets: Vec<Target<'a>>,
}

/// A mesh on its own node (node and mesh share the name).
#[derive(Debug, Clone, Default)]
pub struct Mesh<'a> {
    /// Name of the mesh and of its node.
    pub name: &'a str,
    /// Its primitives, at least one.
    pub primitives: Vec<Primitive<'a>>,
    /// Names of its morph targets (`mesh.extras.targetNames`); empty for a still mesh.
    pub target_names: Vec<&'a str>,
    /// JSON text for the node's `extras`.
    pub extras: Option<&'a str>,
}

/// A metallic-roughness material (metallic 0).
#[derive(Debug, Clone, Copy)]
pub struct Material<'a> {
    /// Its name.
    pub name: &'a str,
    /// Base colour factor, linear RGBA in [0, 1] (multiplies the texture).
    pub base_color: [f32; 4],
    /// Index into [`Scene::images`] of the base colour texture.
    pub texture: Option<usize>,
    /// Roughness factor in [0, 1].
    pub roughness: f32,
}

impl Default for Material<'_> {
    fn default() -> Self {
        Self {
            name: "material",
            base_color: [0.8, 0.8, 0.8, 1.0],
            texture: None,
            roughness: 0.8,
        }
    }
}

/// A texture image, embedded as given: PNG, JPEG or WebP (told by its magic bytes).
///
/// WebP needs `EXT_texture_webp`: with a `fallback` (PNG or JPEG) the texture's plain
/// `source` is the fallback and the extension is only used; without one it is required.
#[derive(Debug, Clone, Copy)]
pub struct Image<'a> {
    /// The encoded image.
    pub data: &'a [u8],
    /// PNG or JPEG bytes for viewers without WebP support (WebP images only).
    pub fallback: Option<&'a [u8]>,
    /// The image's name.
    pub name: &'a str,
}

/// How an animation's weights run between keys.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear between keys.
    #[default]
    Linear,
    /// Each key's weights hold until the next key.
    Step,
}

/// Morph-target weights over time, played on every mesh with targets.
#[derive(Debug, Clone, Copy)]
pub struct Animation<'a> {
    /// Its name, e.g. an expression's.
    pub name: &'a str,
    /// Key times in seconds: finite, non-negative, increasing.
    pub times: &'a [f32],
    /// For each key, one weight per target name (keys × targets, row-major).
    pub weights: &'a [f32],
    /// Interpolation between keys.
    pub interpolation: Interpolation,
}

/// The values of a [`DataArray`].
///
/// glTF allows 32-bit unsigned integers only for primitive indices, so `U32` arrays
/// are stored as UNSIGNED_SHORT when every value is below 65536 and else as FLOAT
/// (exact up to 2^24, larger values are an error); read them back with the
/// accessor's component type and cast.
#[derive(Debug, Clone, Copy)]
pub enum ArrayData<'a> {
    /// float32 scalars (accessor SCALAR FLOAT).
    F32(&'a [f32]),
    /// float32 triples (VEC3 FLOAT).
    F32Vec3(&'a [[f32; 3]]),
    /// uint32 scalars (SCALAR UNSIGNED_SHORT or FLOAT, see above).
    U32(&'a [u32]),
    /// uint32 triples, e.g. triangles (VEC3 UNSIGNED_SHORT or FLOAT).
    U32Vec3(&'a [[u32; 3]]),
    /// uint8 scalars (SCALAR UNSIGNED_BYTE).
    U8(&'a [u8]),
}

/// A named typed array stored as an accessor that no mesh uses; the scene's
/// `extras.facesdk.arrays[name]` is its accessor index.
#[derive(Debug, Clone, Copy)]
pub struct DataArray<'a> {
    /// Its name (a key of `extras.facesdk.arrays`).
    pub name: &'a str,
    /// Its values (at least one).
    pub data: ArrayData<'a>,
}

/// Everything one GLB holds.
#[derive(Debug, Clone, Default)]
pub struct Scene<'a> {
    /// The meshes, one node each, at least one.
    pub meshes: Vec<Mesh<'a>>,
    /// Materials the primitives refer to by index.
    pub materials: Vec<Material<'a>>,
    /// Images the materials refer to by index (one texture each).
    pub images: Vec<Image<'a>>,
    /// Animations of the morph-target weights.
    pub animations: Vec<Animation<'a>>,
    /// Data arrays for readers (listed in the scene's extras).
    pub arrays: Vec<DataArray<'a>>,
    /// JSON text of the scene's `extras` (an object when there are arrays).
    pub extras: Option<&'a str>,
    /// Written to `asset.generator`.
    pub generator: &'a str,
}

/// How to encode the file. Every combination is validator-clean.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// `KHR_mesh_quantization` (required by the file): positions and position deltas
    /// as SHORT integers on one grid for the whole scene (each node's scale is the
    /// grid step, its translation the grid's centre; step = the largest of the
    /// scene's half extent and its largest position delta / 32767, e.g. 3.8 µm for a
    /// 25 cm head, so every coordinate is within half a step); normals and normal
    /// deltas as normalized BYTE (1/127; a normal turning past about 90 degrees, whose
    /// delta leaves [-1, 1], gets the delta toward the same direction that fits, when
    /// the primitive has normals; otherwise such a target keeps FLOAT); UVs in [0, 1]
    /// as normalized UNSIGNED_SHORT (1/65535; others keep FLOAT). VEC3 of 8/16-bit
    /// components are padded to 4-byte strides.
    pub quantize: bool,
    /// `EXT_meshopt_compression` (required by the file): vertex attributes, morph
    /// deltas, animation data and float/16-bit data arrays through meshoptimizer's
    /// codecs (vertex codec version 0, index codec for triangles, index-sequence codec
    /// for sparse indices and integer arrays), each view only where it gets smaller.
    pub meshopt: bool,
    /// Sparse accessors for targets of which fewer than a third of the vertices move
    /// (a target that moves nothing is one sparse zero). Measured on a sphere with 50
    /// localized targets, sparse is smaller with every other option too, meshopt
    /// included (its codec stores runs of zeros in a few bits, but the sparse values
    /// go through it as well).
    pub sparse: bool,
    /// With `quantize`: the bits of the position grid, 2–16 (16: 32767 steps each side
    /// of the centre; 14, gltfpack's default, is 4 times coarser, 15 µm on a 25 cm
    /// head). Values keep SHORT; fewer bits compress smaller.
    pub position_bits: u8,
    /// With `quantize`: bits of the targets' normal deltas, 2–8 (kept in BYTE). Vertex
    /// normals keep all 8 bits: fewer would leave them off unit length by more than
    /// glTF allows.
    pub normal_bits: u8,
    /// With `quantize`: bits of texture coordinates, 2–16 (kept in UNSIGNED_SHORT;
    /// 12 is a quarter texel of a 1024² texture).
    pub uv_bits: u8,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            quantize: false,
            meshopt: false,
            sparse: true,
            position_bits: 16,
            normal_bits: 8,
            uv_bits: 16,
        }
    }
}
