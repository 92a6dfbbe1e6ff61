//! Python bindings of facesdk (`facesdk._core`): conversions of arrays, results and
//! errors only. The logic lives in the other crates; do not add any here.
//!
//! One module per crate it wraps; [`errors`] is the one place native errors become the
//! public `facesdk.errors` classes, and every binding runs inside
//! [`errors::guarded`], so a panic (a bug) is an `InternalError`, never a
//! `PanicException`. Results come back as small frozen classes with typed getters
//! (declared in `python/facesdk/_core.pyi`), not tuples or dicts.

mod arrays;
mod errors;
mod gltf;
mod recon;
mod render;
mod rig;
mod texture;

use pyo3::prelude::*;

/// The native core of facesdk.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::quiet_panics();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<recon::PaperBranch>()?;
    m.add_class::<recon::PaperIteration>()?;
    m.add_class::<recon::BundleResult>()?;
    m.add_class::<rig::AttachResult>()?;
    m.add_class::<rig::GlobalFitResult>()?;
    m.add_class::<rig::MorphTargets>()?;
    m.add_class::<rig::MorphBuilder>()?;
    m.add_class::<render::RenderResult>()?;
    m.add_class::<texture::TexelSamples>()?;
    m.add_class::<gltf::GlbPrimitive>()?;
    m.add_class::<gltf::GlbMesh>()?;
    m.add_class::<gltf::GlbMaterial>()?;
    m.add_class::<gltf::GlbImage>()?;
    m.add_class::<gltf::GlbAnimation>()?;
    m.add_class::<gltf::GlbArray>()?;
    m.add_class::<gltf::DrawOrder>()?;
    m.add_class::<gltf::SimplifiedMesh>()?;
    m.add_function(wrap_pyfunction!(recon::paper_iteration, m)?)?;
    m.add_function(wrap_pyfunction!(recon::bundle_adjust, m)?)?;
    m.add_function(wrap_pyfunction!(rig::control_normals, m)?)?;
    m.add_function(wrap_pyfunction!(rig::attach, m)?)?;
    m.add_function(wrap_pyfunction!(rig::deform, m)?)?;
    m.add_function(wrap_pyfunction!(rig::global_fit, m)?)?;
    m.add_function(wrap_pyfunction!(rig::mix_rows, m)?)?;
    m.add_function(wrap_pyfunction!(rig::untangle_lids, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(render::srgb8_to_linear, m)?)?;
    m.add_function(wrap_pyfunction!(render::linear_to_srgb8, m)?)?;
    m.add_function(wrap_pyfunction!(texture::sample_texels, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::write_glb, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::decompress_glb, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::optimize_order, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::gather_rows, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::moving_vertices, m)?)?;
    m.add_function(wrap_pyfunction!(gltf::simplify_mesh, m)?)?;
    Ok(())
}
