//! Python bindings of facesdk (`facesdk._core`): conversions of arrays and errors only.
//! The logic lives in the other crates; do not add any here.

use facesdk_recon::{Affine, BundleOptions, BundleProblem, BundleState, Mark, ReconError};
use facesdk_rig::{AttachmentRef, FivePoints, RigError};
use glam::Vec3;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

create_exception!(
    _core,
    RigInputError,
    PyException,
    "Raised by the native rig for an invalid mesh; facesdk re-raises it as AdaptationError."
);
create_exception!(
    _core,
    ExportInputError,
    PyException,
    "Raised by the native GLB writer; facesdk re-raises it as ExportError."
);
create_exception!(
    _core,
    ReconInputError,
    PyException,
    "Raised by the native reconstruction kernels for invalid arrays."
);

fn rig_err(err: RigError) -> PyErr {
    RigInputError::new_err(err.to_string())
}

fn recon_err(err: ReconError) -> PyErr {
    ReconInputError::new_err(err.to_string())
}

/// Rows of an (n, K) array as fixed-size arrays.
fn rows<const K: usize, T: numpy::Element + Copy + Default>(
    array: &PyReadonlyArray2<'_, T>,
    name: &str,
) -> PyResult<Vec<[T; K]>> {
    let view = array.as_array();
    if view.ncols() != K {
        return Err(ReconInputError::new_err(format!(
            "{name}: expected shape (n, {K}), got {:?}",
            view.shape()
        )));
    }
    Ok(view
        .rows()
        .into_iter()
        .map(|r| {
            let mut out = [T::default(); K];
            for (o, v) in out.iter_mut().zip(r.iter()) {
                *o = *v;
            }
            out
        })
        .collect())
}

/// Matrices of an (n, R, C) array.
fn mats<const R: usize, const C: usize>(
    array: &PyReadonlyArray3<'_, f64>,
    name: &str,
) -> PyResult<Vec<[[f64; C]; R]>> {
    let view = array.as_array();
    let shape = view.shape();
    if shape[1] != R || shape[2] != C {
        return Err(ReconInputError::new_err(format!(
            "{name}: expected shape (n, {R}, {C}), got {shape:?}"
        )));
    }
    Ok(view
        .outer_iter()
        .map(|m| {
            let mut out = [[0.0; C]; R];
            for (i, row) in out.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell = m[[i, j]];
                }
            }
            out
        })
        .collect())
}

fn marks(
    view: &PyReadonlyArray1<'_, u32>,
    point: &PyReadonlyArray1<'_, u32>,
) -> PyResult<Vec<Mark>> {
    let (v, p) = (view.as_array(), point.as_array());
    if v.len() != p.len() {
        return Err(ReconInputError::new_err(format!(
            "view and point must have the same length, got {} and {}",
            v.len(),
            p.len()
        )));
    }
    Ok(v.iter()
        .zip(p.iter())
        .map(|(&view, &point)| Mark { view, point })
        .collect())
}

fn to_array2<const K: usize>(rows: &[[f64; K]]) -> Array2<f64> {
    Array2::from_shape_fn((rows.len(), K), |(i, j)| rows[i][j])
}

fn to_array3<const R: usize, const C: usize>(mats: &[[[f64; C]; R]]) -> Array3<f64> {
    Array3::from_shape_fn((mats.len(), R, C), |(n, i, j)| mats[n][i][j])
}

/// Unit normal at every node of a control mesh (paper §2.3, step 1).
#[pyfunction]
fn control_normals<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let v: Vec<Vec3> = rows::<3, f32>(&vertices, "vertices")
        .map_err(|e| RigInputError::new_err(e.to_string()))?
        .into_iter()
        .map(Vec3::from_array)
        .collect();
    let f = rows::<3, u32>(&faces, "faces").map_err(|e| RigInputError::new_err(e.to_string()))?;
    let normals = py
        .detach(|| facesdk_rig::control_normals(&v, &f))
        .map_err(rig_err)?;
    let out = Array2::from_shape_fn((normals.len(), 3), |(i, j)| normals[i][j]);
    Ok(out.into_pyarray(py))
}

type OrthoOut<'py> = (
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
);

/// Step 1 of a pass of the paper's iteration: factor, upgrade, centre, split poses.
#[pyfunction]
#[pyo3(signature = (q, view, point, m, t, s, *, max_iterations, tolerance))]
#[allow(clippy::too_many_arguments)]
fn orthographic_step<'py>(
    py: Python<'py>,
    q: PyReadonlyArray2<'py, f64>,
    view: PyReadonlyArray1<'py, u32>,
    point: PyReadonlyArray1<'py, u32>,
    m: PyReadonlyArray3<'py, f64>,
    t: PyReadonlyArray2<'py, f64>,
    s: PyReadonlyArray2<'py, f64>,
    max_iterations: usize,
    tolerance: f64,
) -> PyResult<OrthoOut<'py>> {
    let q = rows::<2, f64>(&q, "q")?;
    let marks = marks(&view, &point)?;
    let mut state = Affine {
        m: mats::<2, 3>(&m, "m")?,
        t: rows::<2, f64>(&t, "t")?,
        s: rows::<3, f64>(&s, "s")?,
    };
    let step = py
        .detach(|| {
            facesdk_recon::orthographic_step(&q, &marks, &mut state, max_iterations, tolerance)
        })
        .map_err(recon_err)?;
    Ok((
        to_array3(&state.m).into_pyarray(py),
        to_array2(&state.t).into_pyarray(py),
        to_array2(&state.s).into_pyarray(py),
        to_array3(&step.rotations).into_pyarray(py),
        to_array2(&step.centroid).into_pyarray(py),
        Array1::from(step.scale).into_pyarray(py),
    ))
}

type BranchOut<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    f64,
);

/// The paper's iteration (§2.1, steps 1–4), both depth branches.
#[pyfunction]
#[pyo3(signature = (
    p, q0, view, point, focal, m, t, s, *, max_iterations, threshold_px, stall_tolerance
))]
#[allow(clippy::too_many_arguments)]
fn paper_iteration<'py>(
    py: Python<'py>,
    p: PyReadonlyArray2<'py, f64>,
    q0: PyReadonlyArray2<'py, f64>,
    view: PyReadonlyArray1<'py, u32>,
    point: PyReadonlyArray1<'py, u32>,
    focal: PyReadonlyArray1<'py, f64>,
    m: PyReadonlyArray3<'py, f64>,
    t: PyReadonlyArray2<'py, f64>,
    s: PyReadonlyArray2<'py, f64>,
    max_iterations: usize,
    threshold_px: f64,
    stall_tolerance: f64,
) -> PyResult<(Vec<BranchOut<'py>>, usize)> {
    let p = rows::<2, f64>(&p, "p")?;
    let q0 = rows::<2, f64>(&q0, "q0")?;
    let marks = marks(&view, &point)?;
    let focal: Vec<f64> = focal.as_array().iter().copied().collect();
    let start = Affine {
        m: mats::<2, 3>(&m, "m")?,
        t: rows::<2, f64>(&t, "t")?,
        s: rows::<3, f64>(&s, "s")?,
    };
    let options = facesdk_recon::IterationOptions {
        max_iterations,
        threshold_px,
        stall_tolerance,
    };
    let result = py
        .detach(|| facesdk_recon::paper_iteration(&p, &q0, &marks, &focal, start, &options))
        .map_err(recon_err)?;
    let branches = result
        .branches
        .into_iter()
        .map(|b| {
            (
                to_array2(&b.shape).into_pyarray(py),
                to_array3(&b.rotations).into_pyarray(py),
                to_array2(&b.centroid).into_pyarray(py),
                Array1::from(b.lambda).into_pyarray(py),
                b.rms_px,
            )
        })
        .collect();
    Ok((branches, result.iterations))
}

type EvalOut<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, f64);

/// Step 2 of a pass: distance ratios, rescaling factors and the reprojection error.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn perspective_eval<'py>(
    py: Python<'py>,
    p: PyReadonlyArray2<'py, f64>,
    view: PyReadonlyArray1<'py, u32>,
    point: PyReadonlyArray1<'py, u32>,
    focal: PyReadonlyArray1<'py, f64>,
    shape: PyReadonlyArray2<'py, f64>,
    rotations: PyReadonlyArray3<'py, f64>,
    centroid: PyReadonlyArray2<'py, f64>,
) -> PyResult<EvalOut<'py>> {
    let p = rows::<2, f64>(&p, "p")?;
    let marks = marks(&view, &point)?;
    let focal: Vec<f64> = focal.as_array().iter().copied().collect();
    let shape = rows::<3, f64>(&shape, "shape")?;
    let rotations = mats::<3, 3>(&rotations, "rotations")?;
    let centroid = rows::<2, f64>(&centroid, "centroid")?;
    let ev = facesdk_recon::perspective_eval(&p, &marks, &focal, &shape, &rotations, &centroid)
        .map_err(recon_err)?;
    Ok((
        Array1::from(ev.lambda).into_pyarray(py),
        Array1::from(ev.depth).into_pyarray(py),
        ev.rms_px,
    ))
}

type BundleOut<'py> = (
    Bound<'py, PyArray3<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    usize,
    f64,
    bool,
);

/// Cauchy-robust perspective bundle adjustment over poses, points and a shared focal.
#[pyfunction]
#[pyo3(signature = (
    uv, view, point, principal, focal_free, rotations, translations, points, focal,
    *, cauchy_scale, max_iterations, tolerance
))]
#[allow(clippy::too_many_arguments)]
fn bundle_adjust<'py>(
    py: Python<'py>,
    uv: PyReadonlyArray2<'py, f64>,
    view: PyReadonlyArray1<'py, u32>,
    point: PyReadonlyArray1<'py, u32>,
    principal: PyReadonlyArray2<'py, f64>,
    focal_free: PyReadonlyArray1<'py, bool>,
    rotations: PyReadonlyArray3<'py, f64>,
    translations: PyReadonlyArray2<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
    focal: PyReadonlyArray1<'py, f64>,
    cauchy_scale: f64,
    max_iterations: usize,
    tolerance: f64,
) -> PyResult<BundleOut<'py>> {
    let uv = rows::<2, f64>(&uv, "uv")?;
    let marks = marks(&view, &point)?;
    let principal = rows::<2, f64>(&principal, "principal")?;
    let free: Vec<bool> = focal_free.as_array().iter().copied().collect();
    let mut state = BundleState {
        rotations: mats::<3, 3>(&rotations, "rotations")?,
        translations: rows::<3, f64>(&translations, "translations")?,
        points: rows::<3, f64>(&points, "points")?,
        focal: focal.as_array().iter().copied().collect(),
    };
    let options = BundleOptions {
        cauchy_scale,
        max_iterations,
        tolerance,
    };
    let problem = BundleProblem {
        marks: &marks,
        uv: &uv,
        principal: &principal,
        focal_free: &free,
    };
    let report = py
        .detach(|| facesdk_recon::bundle_adjust(&problem, &mut state, &options))
        .map_err(recon_err)?;
    Ok((
        to_array3(&state.rotations).into_pyarray(py),
        to_array2(&state.translations).into_pyarray(py),
        to_array2(&state.points).into_pyarray(py),
        Array1::from(state.focal).into_pyarray(py),
        report.iterations,
        report.cost,
        report.converged,
    ))
}

fn contiguous<'a, T: numpy::Element>(
    array: &'a PyReadonlyArray2<'_, T>,
    name: &str,
    cols: usize,
) -> PyResult<&'a [T]> {
    let shape = array.shape();
    if shape[1] != cols {
        return Err(RigInputError::new_err(format!(
            "{name}: expected shape (n, {cols}), got {shape:?}"
        )));
    }
    array
        .as_slice()
        .map_err(|_| RigInputError::new_err(format!("{name}: must be C-contiguous")))
}

type AttachOut<'py> = (
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<bool>>,
);

/// Attach every geometry node to a control triangle (paper §2.3).
#[pyfunction]
fn attach<'py>(
    py: Python<'py>,
    geometry: PyReadonlyArray2<'py, f32>,
    control: PyReadonlyArray2<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
) -> PyResult<AttachOut<'py>> {
    let g: &[Vec3] = bytemuck::cast_slice(contiguous(&geometry, "geometry", 3)?);
    let c: &[Vec3] = bytemuck::cast_slice(contiguous(&control, "control", 3)?);
    let f: &[[u32; 3]] = bytemuck::cast_slice(contiguous(&faces, "faces", 3)?);
    let att = py
        .detach(|| facesdk_rig::attach(g, c, f))
        .map_err(rig_err)?;
    let weights: Vec<f32> = att.weights.iter().flatten().copied().collect();
    Ok((
        Array1::from(att.triangle).into_pyarray(py),
        Array2::from_shape_vec((att.distance.len(), 3), weights)
            .map_err(|e| RigInputError::new_err(e.to_string()))?
            .into_pyarray(py),
        Array1::from(att.distance).into_pyarray(py),
        Array1::from(att.fallback).into_pyarray(py),
    ))
}

/// Move the geometry nodes with the control mesh (paper §2.4).
#[pyfunction]
#[pyo3(signature = (triangle, weights, distance, control_nodes, control, faces, *, threads=None))]
#[allow(clippy::too_many_arguments)]
fn deform<'py>(
    py: Python<'py>,
    triangle: PyReadonlyArray1<'py, u32>,
    weights: PyReadonlyArray2<'py, f32>,
    distance: PyReadonlyArray1<'py, f32>,
    control_nodes: usize,
    control: PyReadonlyArray2<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let tri: &[u32] = triangle
        .as_slice()
        .map_err(|_| RigInputError::new_err("triangle: must be C-contiguous"))?;
    let dist: &[f32] = distance
        .as_slice()
        .map_err(|_| RigInputError::new_err("distance: must be C-contiguous"))?;
    let att = AttachmentRef {
        triangle: tri,
        weights: bytemuck::cast_slice(contiguous(&weights, "weights", 3)?),
        distance: dist,
        control_nodes,
    };
    let c: &[Vec3] = bytemuck::cast_slice(contiguous(&control, "control", 3)?);
    let f: &[[u32; 3]] = bytemuck::cast_slice(contiguous(&faces, "faces", 3)?);
    let out = PyArray2::<f32>::zeros(py, [tri.len(), 3], false);
    {
        let mut rw = out.readwrite();
        let slice = rw
            .as_slice_mut()
            .map_err(|e| RigInputError::new_err(e.to_string()))?;
        let nodes: &mut [Vec3] = bytemuck::cast_slice_mut(slice);
        py.detach(|| facesdk_rig::deform_into(&att, c, f, threads, nodes))
            .map_err(rig_err)?;
    }
    Ok(out)
}

type GlobalOut<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
);

fn five(array: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<FivePoints> {
    let p = rows::<3, f64>(array, name).map_err(|e| RigInputError::new_err(e.to_string()))?;
    if p.len() != 5 {
        return Err(RigInputError::new_err(format!(
            "{name}: expected 5 points (r1, r2, f1, f2, b), got {}",
            p.len()
        )));
    }
    let v = |i: usize| glam::DVec3::from_array(p[i]);
    Ok(FivePoints {
        right_ear_top: v(0),
        left_ear_top: v(1),
        right_eyebrow_inner: v(2),
        left_eyebrow_inner: v(3),
        lip_center: v(4),
    })
}

fn mat3(m: glam::DMat3) -> Array2<f64> {
    // glam is column-major; numpy rows are the matrix rows.
    Array2::from_shape_fn((3, 3), |(i, j)| m.col(j)[i])
}

/// The global adaptation of §2.2 from the five feature points of each head.
#[pyfunction]
fn global_fit<'py>(
    py: Python<'py>,
    generic: PyReadonlyArray2<'py, f64>,
    person: PyReadonlyArray2<'py, f64>,
) -> PyResult<GlobalOut<'py>> {
    let fit = facesdk_rig::global_fit(&five(&generic, "generic")?, &five(&person, "person")?)
        .map_err(rig_err)?;
    Ok((
        mat3(fit.linear).into_pyarray(py),
        Array1::from(fit.source_anchor.to_array().to_vec()).into_pyarray(py),
        Array1::from(fit.target_anchor.to_array().to_vec()).into_pyarray(py),
        Array1::from(fit.scale.to_array().to_vec()).into_pyarray(py),
        mat3(fit.rotation).into_pyarray(py),
    ))
}

fn export_err(e: impl std::fmt::Display) -> PyErr {
    ExportInputError::new_err(e.to_string())
}

fn item<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Option<Bound<'py, PyAny>>> {
    d.get_item(key)
}

fn array2<'py, T: numpy::Element, const K: usize>(
    v: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<PyReadonlyArray2<'py, T>> {
    let a: PyReadonlyArray2<'py, T> = v.extract().map_err(|_| {
        export_err(format!(
            "{what}: expected a C-contiguous 2-D array of the right dtype"
        ))
    })?;
    if a.shape()[1] != K || a.as_slice().is_err() {
        return Err(export_err(format!(
            "{what}: expected a C-contiguous (n, {K}) array"
        )));
    }
    Ok(a)
}

struct HeldTarget<'py> {
    name: String,
    positions: PyReadonlyArray2<'py, f32>,
}

struct HeldAnimation<'py> {
    name: String,
    times: PyReadonlyArray1<'py, f32>,
    weights: PyReadonlyArray2<'py, f32>,
}

struct HeldMesh<'py> {
    name: String,
    positions: PyReadonlyArray2<'py, f32>,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uvs: Option<PyReadonlyArray2<'py, f32>>,
    triangles: PyReadonlyArray2<'py, u32>,
    color: [f32; 4],
    textured: bool,
    targets: Vec<HeldTarget<'py>>,
    animations: Vec<HeldAnimation<'py>>,
    extras: Option<String>,
}

fn hold<'py>(d: &Bound<'py, PyDict>) -> PyResult<HeldMesh<'py>> {
    let name: String = item(d, "name")?
        .ok_or_else(|| export_err("mesh without a name"))?
        .extract()?;
    let need = |key: &str| -> PyResult<Bound<'py, PyAny>> {
        item(d, key)?.ok_or_else(|| export_err(format!("mesh {name:?}: missing {key}")))
    };
    let positions = array2::<f32, 3>(&need("positions")?, &format!("mesh {name:?}: positions"))?;
    let triangles = array2::<u32, 3>(&need("triangles")?, &format!("mesh {name:?}: triangles"))?;
    let opt = |key: &str| -> PyResult<Option<Bound<'py, PyAny>>> {
        Ok(item(d, key)?.filter(|v| !v.is_none()))
    };
    let normals = opt("normals")?
        .map(|v| array2::<f32, 3>(&v, &format!("mesh {name:?}: normals")))
        .transpose()?;
    let uvs = opt("uvs")?
        .map(|v| array2::<f32, 2>(&v, &format!("mesh {name:?}: uvs")))
        .transpose()?;
    let color: [f32; 4] = opt("color")?
        .map(|v| v.extract())
        .transpose()?
        .unwrap_or([0.8, 0.8, 0.8, 1.0]);
    let textured: bool = opt("textured")?
        .map(|v| v.extract())
        .transpose()?
        .unwrap_or(false);
    let extras: Option<String> = opt("extras")?.map(|v| v.extract()).transpose()?;
    let mut targets = Vec::new();
    if let Some(list) = opt("targets")? {
        for entry in list.try_iter()? {
            let (tname, pos): (String, Bound<'py, PyAny>) = entry?.extract()?;
            let positions = array2::<f32, 3>(&pos, &format!("mesh {name:?}: target {tname:?}"))?;
            targets.push(HeldTarget {
                name: tname,
                positions,
            });
        }
    }
    let mut animations = Vec::new();
    if let Some(list) = opt("animations")? {
        for entry in list.try_iter()? {
            let (aname, times, weights): (String, PyReadonlyArray1<'py, f32>, Bound<'py, PyAny>) =
                entry?.extract()?;
            let weights: PyReadonlyArray2<'py, f32> = weights.extract().map_err(|_| {
                export_err(format!(
                    "animation {aname:?}: weights must be a 2-D float32 array"
                ))
            })?;
            if times.as_slice().is_err() || weights.as_slice().is_err() {
                return Err(export_err(format!(
                    "animation {aname:?}: arrays must be C-contiguous"
                )));
            }
            animations.push(HeldAnimation {
                name: aname,
                times,
                weights,
            });
        }
    }
    Ok(HeldMesh {
        name,
        positions,
        normals,
        uvs,
        triangles,
        color,
        textured,
        targets,
        animations,
        extras,
    })
}

#[allow(clippy::unwrap_used)] // every slice was checked to be contiguous in `hold`
fn as_mesh<'a>(h: &'a HeldMesh<'_>) -> facesdk_gltf::Mesh<'a> {
    let slice3 = |a: &'a PyReadonlyArray2<'_, f32>| -> &'a [[f32; 3]] {
        bytemuck::cast_slice(a.as_slice().unwrap())
    };
    facesdk_gltf::Mesh {
        name: &h.name,
        positions: slice3(&h.positions),
        normals: h.normals.as_ref().map(slice3),
        uvs: h
            .uvs
            .as_ref()
            .map(|a| bytemuck::cast_slice(a.as_slice().unwrap())),
        triangles: bytemuck::cast_slice(h.triangles.as_slice().unwrap()),
        color: h.color,
        textured: h.textured,
        targets: h
            .targets
            .iter()
            .map(|t| facesdk_gltf::MorphTarget {
                name: &t.name,
                positions: slice3(&t.positions),
                normals: None,
            })
            .collect(),
        animations: h
            .animations
            .iter()
            .map(|a| facesdk_gltf::Animation {
                name: &a.name,
                times: a.times.as_slice().unwrap(),
                weights: a.weights.as_slice().unwrap(),
            })
            .collect(),
        extras: h.extras.clone(),
    }
}

/// Write meshes (dicts of arrays) and an optional PNG/JPEG texture as GLB bytes.
#[pyfunction]
#[pyo3(signature = (meshes, *, texture=None, generator="facesdk"))]
fn write_glb<'py>(
    py: Python<'py>,
    meshes: Vec<Bound<'py, PyDict>>,
    texture: Option<Vec<u8>>,
    generator: &str,
) -> PyResult<Bound<'py, PyBytes>> {
    let held: Vec<HeldMesh<'py>> = meshes.iter().map(hold).collect::<PyResult<_>>()?;
    let scene = facesdk_gltf::Scene {
        meshes: held.iter().map(as_mesh).collect(),
        texture: texture.as_deref(),
        generator,
    };
    let bytes = facesdk_gltf::write_glb(&scene).map_err(export_err)?;
    Ok(PyBytes::new(py, &bytes))
}

type RenderOut<'py> = (
    Bound<'py, PyArray3<u8>>,
    Bound<'py, PyArray2<i32>>,
    Bound<'py, PyArray3<f32>>,
    Bound<'py, PyArray2<f32>>,
);

/// Render a mesh with a camera: RGBA, and triangle, barycentrics and depth per pixel.
#[pyfunction]
#[pyo3(signature = (
    positions, triangles, rotation, translation, focal_px, width, height, *,
    normals=None, uvs=None, texture=None, color=[0.8, 0.8, 0.8], specular=0.05,
    shininess=24.0, supersample=2, ambient=0.2, lights=None, cull_back_faces=true
))]
#[allow(clippy::too_many_arguments)]
fn render_mesh<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    triangles: PyReadonlyArray2<'py, u32>,
    rotation: PyReadonlyArray2<'py, f32>,
    translation: [f32; 3],
    focal_px: f32,
    width: u32,
    height: u32,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uvs: Option<PyReadonlyArray2<'py, f32>>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    color: [f32; 3],
    specular: f32,
    shininess: f32,
    supersample: u32,
    ambient: f32,
    lights: Option<Vec<([f32; 3], f32)>>,
    cull_back_faces: bool,
) -> PyResult<RenderOut<'py>> {
    let bad = |e: String| ExportInputError::new_err(e);
    let pos: &[[f32; 3]] = bytemuck::cast_slice(contiguous(&positions, "positions", 3)?);
    let tri: &[[u32; 3]] = bytemuck::cast_slice(contiguous(&triangles, "triangles", 3)?);
    let nrm: Option<&[[f32; 3]]> = match &normals {
        Some(a) => Some(bytemuck::cast_slice(contiguous(a, "normals", 3)?)),
        None => None,
    };
    let uv: Option<&[[f32; 2]]> = match &uvs {
        Some(a) => Some(bytemuck::cast_slice(contiguous(a, "uvs", 2)?)),
        None => None,
    };
    let rot = camera_rotation(&rotation)?;
    let tex = match &texture {
        Some(t) => {
            let shape = t.shape();
            let pixels = t
                .as_slice()
                .map_err(|_| bad("texture: must be C-contiguous".into()))?;
            Some(facesdk_render::Texture {
                pixels,
                width: shape[1] as u32,
                height: shape[0] as u32,
                channels: shape[2] as u32,
            })
        }
        None => None,
    };
    let mesh = facesdk_render::RenderMesh {
        positions: pos,
        normals: nrm,
        uvs: uv,
        triangles: tri,
        material: facesdk_render::Material {
            color: glam::Vec3::from_array(color),
            texture: tex,
            specular,
            shininess,
        },
    };
    let camera = facesdk_render::Camera {
        rotation: rot,
        translation: glam::Vec3::from_array(translation),
        focal_px,
        width,
        height,
    };
    let mut options = facesdk_render::RenderOptions {
        supersample,
        ambient,
        cull_back_faces,
        ..Default::default()
    };
    if let Some(ls) = lights {
        options.lights = ls
            .into_iter()
            .map(|(d, intensity)| facesdk_render::Light {
                direction: glam::Vec3::from_array(d),
                intensity,
            })
            .collect();
    }
    let out = py
        .detach(|| facesdk_render::render(&mesh, &camera, &options))
        .map_err(|e| bad(e.to_string()))?;
    let (w, h) = (width as usize, height as usize);
    let bary: Vec<f32> = out.barycentric.iter().flatten().copied().collect();
    Ok((
        Array3::from_shape_vec((h, w, 4), out.rgba)
            .map_err(|e| bad(e.to_string()))?
            .into_pyarray(py),
        Array2::from_shape_vec((h, w), out.triangle)
            .map_err(|e| bad(e.to_string()))?
            .into_pyarray(py),
        Array3::from_shape_vec((h, w, 2), bary)
            .map_err(|e| bad(e.to_string()))?
            .into_pyarray(py),
        Array2::from_shape_vec((h, w), out.depth)
            .map_err(|e| bad(e.to_string()))?
            .into_pyarray(py),
    ))
}

/// A camera's (3, 3) rotation matrix as glam's column-major `Mat3`.
fn camera_rotation(rotation: &PyReadonlyArray2<'_, f32>) -> PyResult<glam::Mat3> {
    let r = rotation.as_array();
    if r.shape() != [3, 3] {
        return Err(ExportInputError::new_err("rotation: expected shape (3, 3)"));
    }
    Ok(glam::Mat3::from_cols_array_2d(&[
        [r[[0, 0]], r[[1, 0]], r[[2, 0]]],
        [r[[0, 1]], r[[1, 1]], r[[2, 1]]],
        [r[[0, 2]], r[[1, 2]], r[[2, 2]]],
    ]))
}

type SampleOut<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>);

/// Visibility, viewing-angle weight and linear colour of every texel in one photo.
#[pyfunction]
#[pyo3(signature = (
    positions, normals, corners, barycentric, hidden_spheres, rotation, translation,
    focal_px, width, height, depth, depth_scale, photo, *, grazing_cos, full_cos,
    view_angle, tolerance
))]
#[allow(clippy::too_many_arguments)]
fn sample_texels<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f32>,
    normals: PyReadonlyArray2<'py, f32>,
    corners: PyReadonlyArray2<'py, u32>,
    barycentric: PyReadonlyArray2<'py, f32>,
    hidden_spheres: PyReadonlyArray2<'py, f32>,
    rotation: PyReadonlyArray2<'py, f32>,
    translation: [f32; 3],
    focal_px: f32,
    width: u32,
    height: u32,
    depth: PyReadonlyArray2<'py, f32>,
    depth_scale: f32,
    photo: PyReadonlyArray3<'py, u8>,
    grazing_cos: f32,
    full_cos: f32,
    view_angle: bool,
    tolerance: f32,
) -> PyResult<SampleOut<'py>> {
    let bad = |e: String| ExportInputError::new_err(e);
    let pos: &[[f32; 3]] = bytemuck::cast_slice(contiguous(&positions, "positions", 3)?);
    let nrm: &[[f32; 3]] = bytemuck::cast_slice(contiguous(&normals, "normals", 3)?);
    let cor: &[[u32; 3]] = bytemuck::cast_slice(contiguous(&corners, "corners", 3)?);
    let bar: &[[f32; 2]] = bytemuck::cast_slice(contiguous(&barycentric, "barycentric", 2)?);
    let sph: &[[f32; 4]] = bytemuck::cast_slice(contiguous(&hidden_spheres, "hidden_spheres", 4)?);
    let rot = camera_rotation(&rotation)?;
    let dshape = depth.shape();
    let dmap = depth
        .as_slice()
        .map_err(|_| bad("depth: must be C-contiguous".into()))?;
    let pshape = photo.shape();
    if pshape[2] != 3 {
        return Err(bad(format!("photo: expected (h, w, 3), got {pshape:?}")));
    }
    let pixels = photo
        .as_slice()
        .map_err(|_| bad("photo: must be C-contiguous".into()))?;
    let texels = facesdk_render::Texels {
        positions: pos,
        normals: nrm,
        corners: cor,
        barycentric: bar,
        hidden_spheres: sph,
    };
    let camera = facesdk_render::Camera {
        rotation: rot,
        translation: glam::Vec3::from_array(translation),
        focal_px,
        width,
        height,
    };
    let depth_map = facesdk_render::DepthMap {
        depth: dmap,
        width: dshape[1] as u32,
        height: dshape[0] as u32,
        scale: depth_scale,
    };
    let image = facesdk_render::Photo {
        pixels,
        width: pshape[1] as u32,
        height: pshape[0] as u32,
    };
    let options = facesdk_render::SampleOptions {
        grazing_cos,
        full_cos,
        view_angle,
        tolerance,
    };
    let out = py
        .detach(|| facesdk_render::sample_texels(&texels, &camera, &depth_map, &image, &options))
        .map_err(|e| bad(e.to_string()))?;
    let n = out.weight.len();
    let colour: Vec<f32> = out.colour.iter().flatten().copied().collect();
    Ok((
        Array2::from_shape_vec((n, 3), colour)
            .map_err(|e| bad(e.to_string()))?
            .into_pyarray(py),
        Array1::from_vec(out.weight).into_pyarray(py),
    ))
}

/// Two-band blend of the photos' colours at every texel (the texture step).
#[pyfunction]
#[pyo3(signature = (colours, weights, seen, cells, size, sigma))]
fn blend_two_band<'py>(
    py: Python<'py>,
    colours: Vec<PyReadonlyArray2<'py, f32>>,
    weights: Vec<PyReadonlyArray1<'py, f32>>,
    seen: Vec<PyReadonlyArray1<'py, bool>>,
    cells: PyReadonlyArray1<'py, u32>,
    size: usize,
    sigma: f64,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let bad = |e: String| ExportInputError::new_err(e);
    if colours.len() != weights.len() || colours.len() != seen.len() {
        return Err(bad(
            "colours, weights and seen: one array per photo each".into()
        ));
    }
    let mut views = Vec::with_capacity(colours.len());
    for ((c, w), s) in colours.iter().zip(&weights).zip(&seen) {
        views.push(facesdk_render::ViewColours {
            colour: bytemuck::cast_slice(contiguous(c, "colours", 3)?),
            weight: w
                .as_slice()
                .map_err(|_| bad("weights: must be C-contiguous".into()))?,
            seen: s
                .as_slice()
                .map_err(|_| bad("seen: must be C-contiguous".into()))?,
        });
    }
    let cell = cells
        .as_slice()
        .map_err(|_| bad("cells: must be C-contiguous".into()))?;
    let out = py
        .detach(|| facesdk_render::blend_two_band(&views, cell, size, sigma))
        .map_err(|e| bad(e.to_string()))?;
    let n = out.len();
    let flat: Vec<f32> = out.iter().flatten().copied().collect();
    Ok(Array2::from_shape_vec((n, 3), flat)
        .map_err(|e| bad(e.to_string()))?
        .into_pyarray(py))
}

/// The native core of facesdk.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("RigInputError", m.py().get_type::<RigInputError>())?;
    m.add("ReconInputError", m.py().get_type::<ReconInputError>())?;
    m.add("ExportInputError", m.py().get_type::<ExportInputError>())?;
    m.add_function(wrap_pyfunction!(write_glb, m)?)?;
    m.add_function(wrap_pyfunction!(render_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(sample_texels, m)?)?;
    m.add_function(wrap_pyfunction!(blend_two_band, m)?)?;
    m.add_function(wrap_pyfunction!(control_normals, m)?)?;
    m.add_function(wrap_pyfunction!(attach, m)?)?;
    m.add_function(wrap_pyfunction!(deform, m)?)?;
    m.add_function(wrap_pyfunction!(global_fit, m)?)?;
    m.add_function(wrap_pyfunction!(orthographic_step, m)?)?;
    m.add_function(wrap_pyfunction!(perspective_eval, m)?)?;
    m.add_function(wrap_pyfunction!(paper_iteration, m)?)?;
    m.add_function(wrap_pyfunction!(bundle_adjust, m)?)?;
    Ok(())
}
