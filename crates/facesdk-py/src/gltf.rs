//! Bindings of `facesdk-gltf`: GLB bytes from typed records (meshes of primitives,
//! materials, images, animations, data arrays) that `facesdk.export` has checked and
//! made C-contiguous float32/uint32/uint8 arrays.

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArray,
};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::arrays::{elements, rows};
use crate::errors::{guarded, Domain, Failure, Raise};

const DOMAIN: Domain = Domain::Export;

type F32Rows = Py<PyArray2<f32>>;

/// One primitive: positions (n, 3), triangles (m, 3), optional normals (n, 3) and
/// uvs (n, 2), a material index, and targets as (position deltas, normal deltas).
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbPrimitive {
    positions: F32Rows,
    triangles: Py<PyArray2<u32>>,
    normals: Option<F32Rows>,
    uvs: Option<F32Rows>,
    material: Option<usize>,
    targets: Vec<(F32Rows, Option<F32Rows>)>,
}

#[pymethods]
impl GlbPrimitive {
    #[new]
    #[pyo3(signature = (positions, triangles, *, normals=None, uvs=None, material=None, targets=Vec::new()))]
    fn new(
        positions: F32Rows,
        triangles: Py<PyArray2<u32>>,
        normals: Option<F32Rows>,
        uvs: Option<F32Rows>,
        material: Option<usize>,
        targets: Vec<(F32Rows, Option<F32Rows>)>,
    ) -> Self {
        Self {
            positions,
            triangles,
            normals,
            uvs,
            material,
            targets,
        }
    }
}

/// One mesh (and its node): primitives, target names, node extras as JSON text.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbMesh {
    name: String,
    primitives: Vec<Py<GlbPrimitive>>,
    target_names: Vec<String>,
    extras: Option<String>,
}

#[pymethods]
impl GlbMesh {
    #[new]
    #[pyo3(signature = (name, primitives, *, target_names=Vec::new(), extras=None))]
    fn new(
        name: String,
        primitives: Vec<Py<GlbPrimitive>>,
        target_names: Vec<String>,
        extras: Option<String>,
    ) -> Self {
        Self {
            name,
            primitives,
            target_names,
            extras,
        }
    }

    /// The mesh's name (and its node's).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }
}

/// A material: name, linear RGBA, texture image index, roughness.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbMaterial {
    name: String,
    color: [f32; 4],
    texture: Option<usize>,
    roughness: f32,
}

#[pymethods]
impl GlbMaterial {
    #[new]
    #[pyo3(signature = (name, color, *, texture=None, roughness=0.8))]
    fn new(name: String, color: [f32; 4], texture: Option<usize>, roughness: f32) -> Self {
        Self {
            name,
            color,
            texture,
            roughness,
        }
    }
}

/// An image: PNG, JPEG or WebP bytes, and for WebP an optional PNG/JPEG fallback.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbImage {
    data: Py<PyBytes>,
    fallback: Option<Py<PyBytes>>,
    name: String,
}

#[pymethods]
impl GlbImage {
    #[new]
    #[pyo3(signature = (data, *, fallback=None, name="texture".to_string()))]
    fn new(data: Py<PyBytes>, fallback: Option<Py<PyBytes>>, name: String) -> Self {
        Self {
            data,
            fallback,
            name,
        }
    }
}

/// An animation: name, key times (k,), weights (k, targets), step or linear.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbAnimation {
    name: String,
    times: Py<PyArray1<f32>>,
    weights: F32Rows,
    step: bool,
}

#[pymethods]
impl GlbAnimation {
    #[new]
    #[pyo3(signature = (name, times, weights, *, step=false))]
    fn new(name: String, times: Py<PyArray1<f32>>, weights: F32Rows, step: bool) -> Self {
        Self {
            name,
            times,
            weights,
            step,
        }
    }
}

/// A data array: name and a float32 (n,) or (n, 3), uint32 (n,) or (n, 3), or
/// uint8 (n,) array.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlbArray {
    name: String,
    data: Py<PyUntypedArray>,
}

#[pymethods]
impl GlbArray {
    #[new]
    fn new(name: String, data: Py<PyUntypedArray>) -> Self {
        Self { name, data }
    }
}

fn busy(what: &str) -> PyErr {
    Failure::new(DOMAIN, format!("{what}: is being written elsewhere")).into()
}

fn read2<'py, T: numpy::Element>(
    py: Python<'py>,
    array: &Py<PyArray2<T>>,
    what: &str,
) -> PyResult<PyReadonlyArray2<'py, T>> {
    array.bind(py).try_readonly().map_err(|_| busy(what))
}

/// A data array's borrowed values, by dtype and shape.
enum HeldArray<'py> {
    F32(PyReadonlyArray1<'py, f32>),
    F32Vec3(PyReadonlyArray2<'py, f32>),
    U32(PyReadonlyArray1<'py, u32>),
    U32Vec3(PyReadonlyArray2<'py, u32>),
    U8(PyReadonlyArray1<'py, u8>),
}

fn hold_array<'py>(py: Python<'py>, a: &GlbArray) -> PyResult<HeldArray<'py>> {
    let what = format!("array {:?}", a.name);
    let any = a.data.bind(py).as_any();
    macro_rules! try_kind {
        ($kind:ident, $arr:ty) => {
            if let Ok(x) = any.cast::<$arr>() {
                return Ok(HeldArray::$kind(x.try_readonly().map_err(|_| busy(&what))?));
            }
        };
    }
    try_kind!(F32, PyArray1<f32>);
    try_kind!(F32Vec3, PyArray2<f32>);
    try_kind!(U32, PyArray1<u32>);
    try_kind!(U32Vec3, PyArray2<u32>);
    try_kind!(U8, PyArray1<u8>);
    Err(Failure::new(
        DOMAIN,
        format!("{what}: expected float32 or uint32 (n,) or (n, 3), or uint8 (n,)"),
    )
    .into())
}

fn array_data<'a>(name: &str, held: &'a HeldArray<'_>) -> PyResult<facesdk_gltf::ArrayData<'a>> {
    let what = format!("array {name:?}");
    Ok(match held {
        HeldArray::F32(a) => facesdk_gltf::ArrayData::F32(elements(a, &what, DOMAIN)?),
        HeldArray::F32Vec3(a) => {
            facesdk_gltf::ArrayData::F32Vec3(rows::<f32, 3>(a, &what, DOMAIN)?)
        }
        HeldArray::U32(a) => facesdk_gltf::ArrayData::U32(elements(a, &what, DOMAIN)?),
        HeldArray::U32Vec3(a) => {
            facesdk_gltf::ArrayData::U32Vec3(rows::<u32, 3>(a, &what, DOMAIN)?)
        }
        HeldArray::U8(a) => facesdk_gltf::ArrayData::U8(elements(a, &what, DOMAIN)?),
    })
}

/// A primitive's arrays, borrowed for as long as the GLB is being written.
struct HeldPrimitive<'py> {
    positions: PyReadonlyArray2<'py, f32>,
    triangles: PyReadonlyArray2<'py, u32>,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uvs: Option<PyReadonlyArray2<'py, f32>>,
    targets: Vec<(
        PyReadonlyArray2<'py, f32>,
        Option<PyReadonlyArray2<'py, f32>>,
    )>,
}

fn hold_primitive<'py>(
    py: Python<'py>,
    p: &GlbPrimitive,
    what: &str,
) -> PyResult<HeldPrimitive<'py>> {
    let field = |f: &str| format!("{what} {f}");
    let opt =
        |a: &Option<F32Rows>, f: &str| a.as_ref().map(|a| read2(py, a, &field(f))).transpose();
    Ok(HeldPrimitive {
        positions: read2(py, &p.positions, &field("positions"))?,
        triangles: read2(py, &p.triangles, &field("triangles"))?,
        normals: opt(&p.normals, "normals")?,
        uvs: opt(&p.uvs, "uvs")?,
        targets: p
            .targets
            .iter()
            .enumerate()
            .map(|(i, (d, n))| {
                let t = format!("target {i}");
                Ok((read2(py, d, &field(&t))?, opt(n, &t)?))
            })
            .collect::<PyResult<_>>()?,
    })
}

fn as_primitive<'a>(
    p: &GlbPrimitive,
    h: &'a HeldPrimitive<'_>,
    what: &str,
) -> PyResult<facesdk_gltf::Primitive<'a>> {
    let field = |f: &str| format!("{what} {f}");
    let opt3 = |a: &'a Option<PyReadonlyArray2<'_, f32>>, f: &str| {
        a.as_ref()
            .map(|a| rows::<f32, 3>(a, &field(f), DOMAIN))
            .transpose()
    };
    let mut targets = Vec::with_capacity(h.targets.len());
    for (i, (d, n)) in h.targets.iter().enumerate() {
        let t = format!("target {i}");
        targets.push(facesdk_gltf::Target {
            positions: rows::<f32, 3>(d, &field(&t), DOMAIN)?,
            normals: opt3(n, &t)?,
        });
    }
    Ok(facesdk_gltf::Primitive {
        positions: rows::<f32, 3>(&h.positions, &field("positions"), DOMAIN)?,
        triangles: rows::<u32, 3>(&h.triangles, &field("triangles"), DOMAIN)?,
        normals: opt3(&h.normals, "normals")?,
        uvs: h
            .uvs
            .as_ref()
            .map(|a| rows::<f32, 2>(a, &field("uvs"), DOMAIN))
            .transpose()?,
        material: p.material,
        targets,
    })
}

/// Write a scene as GLB bytes.
#[pyfunction]
#[pyo3(signature = (
    meshes, *, materials=Vec::new(), images=Vec::new(), animations=Vec::new(),
    arrays=Vec::new(), extras=None, generator="facesdk", quantize=false, meshopt=false,
    sparse=true, position_bits=16, normal_bits=8, uv_bits=16
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_glb<'py>(
    py: Python<'py>,
    meshes: Vec<PyRef<'py, GlbMesh>>,
    materials: Vec<PyRef<'py, GlbMaterial>>,
    images: Vec<PyRef<'py, GlbImage>>,
    animations: Vec<PyRef<'py, GlbAnimation>>,
    arrays: Vec<PyRef<'py, GlbArray>>,
    extras: Option<String>,
    generator: &str,
    quantize: bool,
    meshopt: bool,
    sparse: bool,
    position_bits: u8,
    normal_bits: u8,
    uv_bits: u8,
) -> PyResult<Bound<'py, PyBytes>> {
    guarded("write_glb", || {
        // Every array borrowed first, then the scene of slices into them.
        let prims: Vec<Vec<PyRef<'py, GlbPrimitive>>> = meshes
            .iter()
            .map(|m| m.primitives.iter().map(|p| p.bind(py).borrow()).collect())
            .collect();
        let mut held = Vec::with_capacity(meshes.len());
        for (m, ps) in meshes.iter().zip(&prims) {
            let mut h = Vec::with_capacity(ps.len());
            for (i, p) in ps.iter().enumerate() {
                h.push(hold_primitive(
                    py,
                    p,
                    &format!("mesh {:?} primitive {i}", m.name),
                )?);
            }
            held.push(h);
        }
        let anim_held = animations
            .iter()
            .map(|a| {
                let what = format!("animation {:?}", a.name);
                Ok((
                    a.times.bind(py).try_readonly().map_err(|_| busy(&what))?,
                    read2(py, &a.weights, &what)?,
                ))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let array_held = arrays
            .iter()
            .map(|a| hold_array(py, a))
            .collect::<PyResult<Vec<_>>>()?;
        let image_bytes: Vec<(Bound<'py, PyBytes>, Option<Bound<'py, PyBytes>>)> = images
            .iter()
            .map(|i| {
                (
                    i.data.bind(py).clone(),
                    i.fallback.as_ref().map(|f| f.bind(py).clone()),
                )
            })
            .collect();

        let mut scene = facesdk_gltf::Scene {
            generator,
            extras: extras.as_deref(),
            ..Default::default()
        };
        for ((m, ps), hs) in meshes.iter().zip(&prims).zip(&held) {
            let mut primitives = Vec::with_capacity(ps.len());
            for (i, (p, h)) in ps.iter().zip(hs).enumerate() {
                primitives.push(as_primitive(
                    p,
                    h,
                    &format!("mesh {:?} primitive {i}", m.name),
                )?);
            }
            scene.meshes.push(facesdk_gltf::Mesh {
                name: &m.name,
                primitives,
                target_names: m.target_names.iter().map(String::as_str).collect(),
                extras: m.extras.as_deref(),
            });
        }
        scene.materials = materials
            .iter()
            .map(|m| facesdk_gltf::Material {
                name: &m.name,
                base_color: m.color,
                texture: m.texture,
                roughness: m.roughness,
            })
            .collect();
        scene.images = images
            .iter()
            .zip(&image_bytes)
            .map(|(i, (data, fallback))| facesdk_gltf::Image {
                data: data.as_bytes(),
                fallback: fallback.as_ref().map(|f| f.as_bytes()),
                name: &i.name,
            })
            .collect();
        for (a, (times, weights)) in animations.iter().zip(&anim_held) {
            let what = format!("animation {:?}", a.name);
            scene.animations.push(facesdk_gltf::Animation {
                name: &a.name,
                times: elements(times, &what, DOMAIN)?,
                weights: elements(weights, &what, DOMAIN)?,
                interpolation: if a.step {
                    facesdk_gltf::Interpolation::Step
                } else {
                    facesdk_gltf::Interpolation::Linear
                },
            });
        }
        for (a, h) in arrays.iter().zip(&array_held) {
            scene.arrays.push(facesdk_gltf::DataArray {
                name: &a.name,
                data: array_data(&a.name, h)?,
            });
        }
        let options = facesdk_gltf::Options {
            quantize,
            meshopt,
            sparse,
            position_bits,
            normal_bits,
            uv_bits,
        };
        let bytes = py
            .detach(|| facesdk_gltf::write_glb(&scene, &options))
            .raise()?;
        Ok(PyBytes::new(py, &bytes))
    })
}

/// A GLB with its EXT_meshopt_compression views decoded (unchanged without them).
#[pyfunction]
pub(crate) fn decompress_glb<'py>(
    py: Python<'py>,
    data: &Bound<'py, PyBytes>,
) -> PyResult<Bound<'py, PyBytes>> {
    guarded("decompress_glb", || {
        let bytes = data.as_bytes();
        let plain = py.detach(|| facesdk_gltf::decompress_glb(bytes)).raise()?;
        Ok(PyBytes::new(py, &plain))
    })
}

/// A primitive's triangles and vertices in a new order (see `facesdk_gltf::Order`).
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct DrawOrder {
    /// (m, 3) the triangles, renumbered for the new vertex order.
    #[pyo3(get)]
    triangles: Py<numpy::PyArray2<u32>>,
    /// (n,) for each new vertex, the old one it is.
    #[pyo3(get)]
    vertices: Py<numpy::PyArray1<u32>>,
    /// (m,) for each new triangle, the old one it is.
    #[pyo3(get)]
    triangle_order: Py<numpy::PyArray1<u32>>,
}

/// A triangle and vertex order that draws fast and compresses small.
#[pyfunction]
pub(crate) fn optimize_order(
    py: Python<'_>,
    triangles: numpy::PyReadonlyArray2<'_, u32>,
    vertex_count: usize,
) -> PyResult<DrawOrder> {
    use numpy::IntoPyArray;

    guarded("optimize_order", || {
        let tri = crate::arrays::rows::<u32, 3>(&triangles, "triangles", DOMAIN)?;
        let order = py
            .detach(|| facesdk_gltf::optimize_order(tri, vertex_count))
            .map_err(|e| Failure::new(DOMAIN, e))?;
        let n = order.triangles.len();
        let flat: Vec<u32> = order.triangles.into_iter().flatten().collect();
        Ok(DrawOrder {
            triangles: numpy::ndarray::Array2::from_shape_vec((n, 3), flat)
                .map_err(|e| Failure::new(DOMAIN, e))?
                .into_pyarray(py)
                .unbind(),
            vertices: numpy::ndarray::Array1::from(order.vertices)
                .into_pyarray(py)
                .unbind(),
            triangle_order: numpy::ndarray::Array1::from(order.triangle_order)
                .into_pyarray(py)
                .unbind(),
        })
    })
}

/// Triangles of a still part of a mesh, simplified (see `facesdk_gltf::simplify`).
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct SimplifiedMesh {
    /// (m, 3) the kept triangles, over the original vertices.
    #[pyo3(get)]
    triangles: Py<numpy::PyArray2<u32>>,
    /// The result's error, in position units.
    #[pyo3(get)]
    error: f32,
}

/// Fewer triangles where a mesh does not move; its border and `locked` vertices stay.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub(crate) fn simplify_mesh(
    py: Python<'_>,
    positions: numpy::PyReadonlyArray2<'_, f32>,
    normals: numpy::PyReadonlyArray2<'_, f32>,
    uvs: numpy::PyReadonlyArray2<'_, f32>,
    triangles: numpy::PyReadonlyArray2<'_, u32>,
    locked: numpy::PyReadonlyArray1<'_, bool>,
    max_error: f32,
    normal_tolerance: f32,
    uv_tolerance: f32,
) -> PyResult<SimplifiedMesh> {
    use numpy::IntoPyArray;

    guarded("simplify_mesh", || {
        let p = crate::arrays::rows::<f32, 3>(&positions, "positions", DOMAIN)?;
        let n = crate::arrays::rows::<f32, 3>(&normals, "normals", DOMAIN)?;
        let t = crate::arrays::rows::<f32, 2>(&uvs, "uvs", DOMAIN)?;
        let tri = crate::arrays::rows::<u32, 3>(&triangles, "triangles", DOMAIN)?;
        let lock = crate::arrays::elements(&locked, "locked", DOMAIN)?;
        for (name, len) in [
            ("normals", n.len()),
            ("uvs", t.len()),
            ("locked", lock.len()),
        ] {
            if len != 0 && len != p.len() {
                return Err(Failure::new(
                    DOMAIN,
                    format!("{name}: {len} rows for {} positions", p.len()),
                )
                .into());
            }
        }
        let limits = facesdk_gltf::SimplifyLimits {
            max_error,
            normal_tolerance,
            uv_tolerance,
        };
        let s = py
            .detach(|| facesdk_gltf::simplify(p, n, t, tri, lock, limits))
            .map_err(|e| Failure::new(DOMAIN, e))?;
        let m = s.triangles.len();
        let flat: Vec<u32> = s.triangles.into_iter().flatten().collect();
        Ok(SimplifiedMesh {
            triangles: numpy::ndarray::Array2::from_shape_vec((m, 3), flat)
                .map_err(|e| Failure::new(DOMAIN, e))?
                .into_pyarray(py)
                .unbind(),
            error: s.error,
        })
    })
}

/// (T, len(keep), 3) the vertices `keep` of every target (T, n, 3), in parallel.
#[pyfunction]
pub(crate) fn gather_rows<'py>(
    py: Python<'py>,
    targets: numpy::PyReadonlyArray3<'py, f32>,
    keep: numpy::PyReadonlyArray1<'py, u32>,
) -> PyResult<Bound<'py, numpy::PyArray3<f32>>> {
    guarded("gather_rows", || {
        let (shape, flat) = crate::arrays::row_sets(&targets, "targets", DOMAIN)?;
        let keep = elements(&keep, "keep", DOMAIN)?;
        let out = numpy::PyArray3::<f32>::zeros(py, [shape[0], keep.len(), 3], false);
        {
            let mut w = out.readwrite();
            let o: &mut [[f32; 3]] =
                bytemuck::cast_slice_mut(w.as_slice_mut().map_err(|e| Failure::new(DOMAIN, e))?);
            py.detach(|| facesdk_gltf::gather_rows(flat, shape[0], keep, o))
                .map_err(|e| Failure::new(DOMAIN, e))?;
        }
        Ok(out)
    })
}

/// (n,) whether any of the targets (T, n, 3) moves each vertex.
#[pyfunction]
pub(crate) fn moving_vertices<'py>(
    py: Python<'py>,
    targets: numpy::PyReadonlyArray3<'py, f32>,
) -> PyResult<Bound<'py, numpy::PyArray1<bool>>> {
    use numpy::IntoPyArray;

    guarded("moving_vertices", || {
        let (shape, flat) = crate::arrays::row_sets(&targets, "targets", DOMAIN)?;
        let moving = if shape[0] == 0 {
            vec![false; shape[1]]
        } else {
            py.detach(|| facesdk_gltf::moving_vertices(flat, shape[0]))
                .map_err(|e| Failure::new(DOMAIN, e))?
        };
        Ok(numpy::ndarray::Array1::from(moving).into_pyarray(py))
    })
}
