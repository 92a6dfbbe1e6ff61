//! Bindings of `facesdk-rig`: control normals, attachment (§2.3), deformation (§2.4)
//! and the global fit (§2.2).

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

use facesdk_rig::{AttachmentRef, FivePoints, MorphTarget, Morpher, RigError, Smoothing};
use glam::{DVec3, Vec3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::arrays::{elements, rows};
use crate::errors::{caught, guarded, Bug, Domain, Failure, Raise};

const DOMAIN: Domain = Domain::Adaptation;

fn vec3s<'a>(array: &'a PyReadonlyArray2<'_, f32>, name: &str) -> PyResult<&'a [Vec3]> {
    Ok(bytemuck::cast_slice(rows::<f32, 3>(array, name, DOMAIN)?))
}

/// Unit normal at every node of a control mesh (paper §2.3, step 1).
#[pyfunction]
pub(crate) fn control_normals<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    guarded("control_normals", || {
        let v = vec3s(&vertices, "vertices")?;
        let f = rows::<u32, 3>(&faces, "faces", DOMAIN)?;
        let normals = py.detach(|| facesdk_rig::control_normals(v, f)).raise()?;
        let flat: &[f32] = bytemuck::cast_slice(&normals);
        Ok(Array2::from_shape_vec((normals.len(), 3), flat.to_vec())
            .map_err(|e| Failure::new(DOMAIN, e))?
            .into_pyarray(py))
    })
}

/// How every geometry node rides on the control mesh.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct AttachResult {
    /// (L,) the control triangle of each node.
    #[pyo3(get)]
    triangle: Py<PyArray1<u32>>,
    /// (L, 3) the barycentric weights (α, β, γ) of each node's attachment point.
    #[pyo3(get)]
    weights: Py<PyArray2<f32>>,
    /// (L,) the signed distance d along the interpolated normal.
    #[pyo3(get)]
    distance: Py<PyArray1<f32>>,
    /// (L,) nodes no triangle's normal field reaches, given the closest point instead.
    #[pyo3(get)]
    fallback: Py<PyArray1<bool>>,
}

/// Attach every geometry node to a control triangle (paper §2.3); with sides, a node
/// of side s ≠ 0 only to triangles of side 0 or s.
#[pyfunction]
#[pyo3(signature = (
    geometry, control, faces, *, node_sides=None, triangle_sides=None, welds=None
))]
pub(crate) fn attach(
    py: Python<'_>,
    geometry: PyReadonlyArray2<'_, f32>,
    control: PyReadonlyArray2<'_, f32>,
    faces: PyReadonlyArray2<'_, u32>,
    node_sides: Option<PyReadonlyArray1<'_, u8>>,
    triangle_sides: Option<PyReadonlyArray1<'_, u8>>,
    welds: Option<PyReadonlyArray2<'_, u32>>,
) -> PyResult<AttachResult> {
    guarded("attach", || {
        let g = vec3s(&geometry, "geometry")?;
        let c = vec3s(&control, "control")?;
        let f = rows::<u32, 3>(&faces, "faces", DOMAIN)?;
        let sides = match (&node_sides, &triangle_sides) {
            (Some(n), Some(t)) => Some(facesdk_rig::Sides {
                nodes: elements(n, "node_sides", DOMAIN)?,
                triangles: elements(t, "triangle_sides", DOMAIN)?,
            }),
            (None, None) => None,
            _ => {
                return Err(Failure::new(
                    DOMAIN,
                    "node_sides and triangle_sides: give both or neither",
                )
                .into())
            }
        };
        let welds = match &welds {
            Some(w) => rows::<u32, 2>(w, "welds", DOMAIN)?,
            None => &[],
        };
        let att = py
            .detach(|| facesdk_rig::attach_sided(g, c, f, sides, welds))
            .raise()?;
        let weights: Vec<f32> = att.weights.iter().flatten().copied().collect();
        Ok(AttachResult {
            triangle: Array1::from(att.triangle).into_pyarray(py).unbind(),
            weights: Array2::from_shape_vec((att.distance.len(), 3), weights)
                .map_err(|e| Failure::new(DOMAIN, e))?
                .into_pyarray(py)
                .unbind(),
            distance: Array1::from(att.distance).into_pyarray(py).unbind(),
            fallback: Array1::from(att.fallback).into_pyarray(py).unbind(),
        })
    })
}

/// Move the geometry nodes with the control mesh (paper §2.4), into `out` when given
/// (an (L, 3) float32 C-contiguous array, reused across frames) or a new array.
#[pyfunction]
#[pyo3(signature = (
    triangle, weights, distance, control_nodes, control, faces, *, welds=None, threads=None,
    out=None
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn deform<'py>(
    py: Python<'py>,
    triangle: PyReadonlyArray1<'py, u32>,
    weights: PyReadonlyArray2<'py, f32>,
    distance: PyReadonlyArray1<'py, f32>,
    control_nodes: usize,
    control: PyReadonlyArray2<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
    welds: Option<PyReadonlyArray2<'py, u32>>,
    threads: Option<usize>,
    out: Option<Bound<'py, PyArray2<f32>>>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    guarded("deform", || {
        let tri = elements(&triangle, "triangle", DOMAIN)?;
        let att = AttachmentRef {
            triangle: tri,
            weights: rows::<f32, 3>(&weights, "weights", DOMAIN)?,
            distance: elements(&distance, "distance", DOMAIN)?,
            control_nodes,
            welds: match &welds {
                Some(w) => rows::<u32, 2>(w, "welds", DOMAIN)?,
                None => &[],
            },
        };
        let c = vec3s(&control, "control")?;
        let f = rows::<u32, 3>(&faces, "faces", DOMAIN)?;
        let out = match out {
            Some(array) => {
                if array.shape() != [tri.len(), 3] {
                    return Err(Failure::new(
                        DOMAIN,
                        format!(
                            "out: expected shape ({}, 3), got {:?}",
                            tri.len(),
                            array.shape()
                        ),
                    )
                    .into());
                }
                array
            }
            None => PyArray2::<f32>::zeros(py, [tri.len(), 3], false),
        };
        {
            let mut rw = out.try_readwrite().map_err(|_| {
                Failure::new(
                    DOMAIN,
                    "out: must be a writeable array not in use elsewhere",
                )
            })?;
            let slice = rw
                .as_slice_mut()
                .map_err(|_| Failure::new(DOMAIN, "out: must be C-contiguous"))?;
            let nodes: &mut [Vec3] = bytemuck::cast_slice_mut(slice);
            py.detach(|| facesdk_rig::deform_into(&att, c, f, threads, nodes))
                .raise()?;
        }
        Ok(out)
    })
}

/// The §2.2 map `X' = linear (X − source_anchor) + target_anchor`.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct GlobalFitResult {
    /// (3, 3) rotation and per-axis scale together.
    #[pyo3(get)]
    linear: Py<PyArray2<f64>>,
    /// (3,) the generic head's eyebrow mid-point.
    #[pyo3(get)]
    source_anchor: Py<PyArray1<f64>>,
    /// (3,) the person's eyebrow mid-point.
    #[pyo3(get)]
    target_anchor: Py<PyArray1<f64>>,
    /// (3,) ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio, along the person's axes.
    #[pyo3(get)]
    scale: Py<PyArray1<f64>>,
    /// (3, 3) the rotation alone (V onto v, U's plane onto u's).
    #[pyo3(get)]
    rotation: Py<PyArray2<f64>>,
}

fn five(array: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<FivePoints> {
    let p = rows::<f64, 3>(array, name, DOMAIN)?;
    if p.len() != 5 {
        return Err(Failure::new(
            DOMAIN,
            format!(
                "{name}: expected 5 points (r1, r2, f1, f2, b), got {}",
                p.len()
            ),
        )
        .into());
    }
    let v = |i: usize| DVec3::from_array(p[i]);
    Ok(FivePoints {
        right_ear_top: v(0),
        left_ear_top: v(1),
        right_eyebrow_inner: v(2),
        left_eyebrow_inner: v(3),
        lip_center: v(4),
    })
}

fn mat3(py: Python<'_>, m: glam::DMat3) -> Py<PyArray2<f64>> {
    // glam is column-major; numpy rows are the matrix rows.
    Array2::from_shape_fn((3, 3), |(i, j)| m.col(j)[i])
        .into_pyarray(py)
        .unbind()
}

fn vec3(py: Python<'_>, v: DVec3) -> Py<PyArray1<f64>> {
    Array1::from(v.to_array().to_vec())
        .into_pyarray(py)
        .unbind()
}

/// The global adaptation of §2.2 from the five feature points of each head.
#[pyfunction]
pub(crate) fn global_fit(
    py: Python<'_>,
    generic: PyReadonlyArray2<'_, f64>,
    person: PyReadonlyArray2<'_, f64>,
) -> PyResult<GlobalFitResult> {
    guarded("global_fit", || {
        let fit = facesdk_rig::global_fit(&five(&generic, "generic")?, &five(&person, "person")?)
            .raise()?;
        Ok(GlobalFitResult {
            linear: mat3(py, fit.linear),
            source_anchor: vec3(py, fit.source_anchor),
            target_anchor: vec3(py, fit.target_anchor),
            scale: vec3(py, fit.scale),
            rotation: mat3(py, fit.rotation),
        })
    })
}

/// Morph targets of a skin: per target, the displacement and normal change of every
/// skin node.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct MorphTargets {
    /// (T, L, 3) position deltas.
    #[pyo3(get)]
    positions: Py<PyArray3<f32>>,
    /// (T, L, 3) normal deltas.
    #[pyo3(get)]
    normals: Py<PyArray3<f32>>,
}

/// A target as its job left it.
type Made = Result<Result<MorphTarget, RigError>, Bug>;

/// Why a batch has no result: a bad input found while making a target, or a bug.
enum Failed {
    Rig(RigError),
    Bug(Bug),
}

/// A sealed batch whose last target is made: its targets, and the sums wanted (W and
/// the (W, T) weights).
type ToMix = (Result<Vec<MorphTarget>, Failed>, usize, Vec<f32>);

/// A batch's weighted sums (or its targets), W · n · 3 values each, as the arrays
/// handed back hold them.
struct Mixed {
    outputs: usize,
    positions: Vec<f32>,
    normals: Vec<f32>,
}

/// What happened to the targets added to a [`MorphBuilder`] since its last finish.
#[derive(Default)]
struct Batch {
    /// One per target, in the order added: `None` while it is being made.
    made: Vec<Option<Made>>,
    /// Targets still being made.
    pending: usize,
    /// Whether `seal` was called: the batch takes no more targets, and `finish` waits
    /// for its sums.
    sealed: bool,
    /// The weights (W, T) the batch is sealed with, until its sums are being made (as
    /// soon as its last target is).
    mix: Option<(usize, Vec<f32>)>,
    /// The sums of a sealed batch, once made.
    mixed: Option<Result<Mixed, Failed>>,
}

impl Batch {
    /// The targets made, in order, or the first failure.
    fn take_targets(&mut self) -> Result<Vec<MorphTarget>, Failed> {
        let mut targets = Vec::with_capacity(self.made.len());
        for m in std::mem::take(&mut self.made) {
            match m {
                Some(Ok(Ok(t))) => targets.push(t),
                Some(Ok(Err(e))) => return Err(Failed::Rig(e)),
                Some(Err(bug)) => return Err(Failed::Bug(bug)),
                None => unreachable!("a finished batch has every target made"),
            }
        }
        Ok(targets)
    }

    /// When the batch is sealed and its last target made: what its sums need.
    fn ready_to_mix(&mut self) -> Option<ToMix> {
        if self.pending > 0 || self.mixed.is_some() {
            return None;
        }
        let (outputs, weights) = self.mix.take()?;
        Some((self.take_targets(), outputs, weights))
    }
}

/// The weighted sums of `targets` (each `n` long) by `weights` (W, T).
fn mix_batch(
    targets: Result<Vec<MorphTarget>, Failed>,
    outputs: usize,
    weights: &[f32],
    n: usize,
) -> Result<Mixed, Failed> {
    let targets = targets?;
    // Zeroed floats come from the allocator already zero (no pass over them first).
    let mut positions = vec![0.0_f32; outputs * n * 3];
    let mut normals = vec![0.0_f32; outputs * n * 3];
    if !targets.is_empty() && n > 0 {
        caught("MorphBuilder.seal", || {
            facesdk_rig::mix_targets(
                &targets,
                weights,
                bytemuck::cast_slice_mut(&mut positions),
                bytemuck::cast_slice_mut(&mut normals),
            )
        })
        .map_err(Failed::Bug)?
        .map_err(Failed::Rig)?;
    }
    Ok(Mixed {
        outputs,
        positions,
        normals,
    })
}

/// Mixes a sealed batch whose last target is made (on the calling thread) and wakes
/// whoever waits for it.
fn mix_when_ready(batch: &(Mutex<Batch>, Condvar), n: usize) {
    let (state, done) = batch;
    let ready = lock(state).ready_to_mix();
    if let Some((targets, outputs, weights)) = ready {
        let mixed = mix_batch(targets, outputs, &weights, n);
        lock(state).mixed = Some(mixed);
    }
    done.notify_all();
}

/// The skin's morph targets (§2.4), each made on the native threads as soon as it is
/// added, while the caller goes on (with the next target's control displacement).
/// `seal` gives the weights of the sums wanted, made as soon as the last target is,
/// while the caller goes on again; `finish` waits and hands them back (or, unsealed,
/// the targets themselves).
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct MorphBuilder {
    morpher: Arc<Morpher>,
    batch: Arc<(Mutex<Batch>, Condvar)>,
}

fn lock(batch: &Mutex<Batch>) -> MutexGuard<'_, Batch> {
    batch.lock().unwrap_or_else(PoisonError::into_inner)
}

fn raise_failed<T>(f: Failed) -> PyResult<T> {
    match f {
        Failed::Rig(e) => Err(Failure::from(e).into()),
        Failed::Bug(bug) => bug.raise(),
    }
}

/// `positions` and `normals` as (W, n, 3) arrays, without a copy.
fn morph_arrays(py: Python<'_>, m: Mixed, n: usize) -> PyResult<MorphTargets> {
    let array = |flat: Vec<f32>| -> PyResult<Py<PyArray3<f32>>> {
        Ok(Array3::from_shape_vec((m.outputs, n, 3), flat)
            .map_err(|e| Failure::new(DOMAIN, e))?
            .into_pyarray(py)
            .unbind())
    };
    Ok(MorphTargets {
        positions: array(m.positions)?,
        normals: array(m.normals)?,
    })
}

#[pymethods]
impl MorphBuilder {
    #[new]
    #[pyo3(signature = (
        triangle, weights, distance, control, control_faces, welds, skin_faces, normal_welds,
        smooth_welds, *, iterations, strength, contacts=None, up=[0.0, 1.0, 0.0]
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        triangle: PyReadonlyArray1<'_, u32>,
        weights: PyReadonlyArray2<'_, f32>,
        distance: PyReadonlyArray1<'_, f32>,
        control: PyReadonlyArray2<'_, f32>,
        control_faces: PyReadonlyArray2<'_, u32>,
        welds: PyReadonlyArray2<'_, u32>,
        skin_faces: PyReadonlyArray2<'_, u32>,
        normal_welds: PyReadonlyArray2<'_, u32>,
        smooth_welds: PyReadonlyArray2<'_, u32>,
        iterations: usize,
        strength: f32,
        contacts: Option<PyReadonlyArray2<'_, u32>>,
        up: [f32; 3],
    ) -> PyResult<Self> {
        guarded("MorphBuilder", || {
            let c = vec3s(&control, "control")?;
            let rig = facesdk_rig::MorphRig {
                attachment: AttachmentRef {
                    triangle: elements(&triangle, "triangle", DOMAIN)?,
                    weights: rows::<f32, 3>(&weights, "weights", DOMAIN)?,
                    distance: elements(&distance, "distance", DOMAIN)?,
                    control_nodes: c.len(),
                    welds: rows::<u32, 2>(&welds, "welds", DOMAIN)?,
                },
                control: c,
                control_faces: rows::<u32, 3>(&control_faces, "control_faces", DOMAIN)?,
                skin_faces: rows::<u32, 3>(&skin_faces, "skin_faces", DOMAIN)?,
                normal_welds: rows::<u32, 2>(&normal_welds, "normal_welds", DOMAIN)?,
                smooth_welds: rows::<u32, 2>(&smooth_welds, "smooth_welds", DOMAIN)?,
                contacts: match &contacts {
                    Some(c) => rows::<u32, 2>(c, "contacts", DOMAIN)?,
                    None => &[],
                },
                up: Vec3::from_array(up),
            };
            let smoothing = Smoothing {
                iterations,
                strength,
            };
            let morpher = py.detach(|| Morpher::new(&rig, smoothing)).raise()?;
            Ok(Self {
                morpher: Arc::new(morpher),
                batch: Arc::default(),
            })
        })
    }

    /// Starts the target of `displacement` (K, 3), smoothing leaving out the skin
    /// flagged in `skip` (n,) and keeping the lips in contact when `contact`; returns
    /// its index among the targets of this batch.
    #[pyo3(signature = (displacement, skip=None, contact=false))]
    fn add(
        &self,
        displacement: PyReadonlyArray2<'_, f32>,
        skip: Option<PyReadonlyArray1<'_, bool>>,
        contact: bool,
    ) -> PyResult<usize> {
        guarded("MorphBuilder.add", || {
            let d = vec3s(&displacement, "displacement")?.to_vec();
            let skip = match &skip {
                Some(s) => elements(s, "skip", DOMAIN)?.to_vec(),
                None => Vec::new(),
            };
            self.morpher.check(&d, &skip).raise()?;
            let index = {
                let mut b = lock(&self.batch.0);
                if b.sealed {
                    return Err(
                        Failure::new(DOMAIN, "add: the batch is sealed (finish it first)").into(),
                    );
                }
                b.made.push(None);
                b.pending += 1;
                b.made.len() - 1
            };
            let morpher = Arc::clone(&self.morpher);
            let batch = Arc::clone(&self.batch);
            rayon::spawn(move || {
                let made = caught("MorphBuilder.add", || morpher.target(&d, &skip, contact));
                {
                    let mut b = lock(&batch.0);
                    b.made[index] = Some(made);
                    b.pending -= 1;
                }
                mix_when_ready(&batch, morpher.skin_nodes());
            });
            Ok(index)
        })
    }

    /// Seals the batch: its weighted sums by `mix` (W, T), made on the native threads
    /// as soon as its last target is, for `finish` to hand back.
    fn seal(&self, mix: PyReadonlyArray2<'_, f32>) -> PyResult<()> {
        guarded("MorphBuilder.seal", || {
            let shape = mix.shape();
            let weights = elements(&mix, "mix", DOMAIN)?.to_vec();
            let ready = {
                let mut b = lock(&self.batch.0);
                if b.sealed {
                    return Err(Failure::new(DOMAIN, "seal: the batch is sealed already").into());
                }
                if shape[1] != b.made.len() {
                    return Err(Failure::new(
                        DOMAIN,
                        format!("mix: expected shape (W, {}), got {shape:?}", b.made.len()),
                    )
                    .into());
                }
                b.sealed = true;
                b.mix = Some((shape[0], weights));
                b.pending == 0
            };
            if ready {
                let batch = Arc::clone(&self.batch);
                let n = self.morpher.skin_nodes();
                rayon::spawn(move || mix_when_ready(&batch, n));
            }
            Ok(())
        })
    }

    /// Waits for the batch and hands back its weighted sums (W, n, 3) when sealed (by
    /// `seal`, or here by `mix`), else its targets (T, n, 3); the builder then starts a
    /// new batch.
    #[pyo3(signature = (mix=None))]
    fn finish(
        &self,
        py: Python<'_>,
        mix: Option<PyReadonlyArray2<'_, f32>>,
    ) -> PyResult<MorphTargets> {
        if let Some(m) = mix {
            self.seal(m)?;
        }
        guarded("MorphBuilder.finish", || {
            let n = self.morpher.skin_nodes();
            let result = py.detach(|| {
                let (state, done) = &*self.batch;
                let mut b = lock(state);
                // A sealed batch's targets are taken by whichever thread makes its sums.
                while b.pending > 0 || (b.sealed && b.mixed.is_none()) {
                    b = done.wait(b).unwrap_or_else(PoisonError::into_inner);
                }
                let out = match b.mixed.take() {
                    Some(mixed) => mixed,
                    None => b.take_targets().map(|targets| {
                        let outputs = targets.len();
                        let mut positions = Vec::with_capacity(outputs * n * 3);
                        let mut normals = Vec::with_capacity(outputs * n * 3);
                        for t in targets {
                            positions.extend_from_slice(bytemuck::cast_slice(&t.positions));
                            normals.extend_from_slice(bytemuck::cast_slice(&t.normals));
                        }
                        Mixed {
                            outputs,
                            positions,
                            normals,
                        }
                    }),
                };
                *b = Batch::default();
                out
            });
            match result {
                Ok(m) => morph_arrays(py, m, n),
                Err(f) => raise_failed(f),
            }
        })
    }
}

/// For each basis of displacements (T, n_i, 3) in `bases`, its weighted sums
/// (W, n_i, 3) by `mix` (W, T), each in parallel over the sums.
#[pyfunction]
pub(crate) fn mix_rows<'py>(
    py: Python<'py>,
    bases: Vec<PyReadonlyArray3<'py, f32>>,
    mix: PyReadonlyArray2<'py, f32>,
) -> PyResult<Vec<Bound<'py, PyArray3<f32>>>> {
    guarded("mix_rows", || {
        let m = mix.shape();
        let weights = crate::arrays::elements(&mix, "mix", DOMAIN)?;
        let mut out = Vec::with_capacity(bases.len());
        for (b, basis) in bases.iter().enumerate() {
            let (shape, flat) = crate::arrays::row_sets(basis, &format!("bases[{b}]"), DOMAIN)?;
            let flat: &[Vec3] = bytemuck::cast_slice(flat);
            let (t, n) = (shape[0], shape[1]);
            if m[1] != t {
                return Err(Failure::new(
                    DOMAIN,
                    format!("bases[{b}] {shape:?} and mix {m:?}: expected (T, n, 3) and (W, T)"),
                )
                .into());
            }
            let sums = PyArray3::<f32>::zeros(py, [m[0], n, 3], false);
            if t > 0 && n > 0 {
                let rows: Vec<&[Vec3]> = flat.chunks(n).collect();
                let mut w = sums.readwrite();
                let o: &mut [Vec3] = bytemuck::cast_slice_mut(
                    w.as_slice_mut().map_err(|e| Failure::new(DOMAIN, e))?,
                );
                py.detach(|| facesdk_rig::mix_rows(&rows, weights, o))
                    .raise()?;
            }
            out.push(sums);
        }
        Ok(out)
    })
}

/// The turns, the lifts, and the counts of short and folded triangles.
type Untangled<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    usize,
    usize,
);

/// A shut eye's control-node turns kept from folding its corners
/// (`facesdk_rig::untangle_lids`): the turns (degrees), the lifts (mm), and how many
/// triangles still turn past the bound and how many over.
#[pyfunction]
#[pyo3(signature = (rel, cross, along, on_ball, faces, turns, weights, *, min_area, min_cos, stiffness, lift_cost, max_lift, iterations))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn untangle_lids<'py>(
    py: Python<'py>,
    rel: PyReadonlyArray2<'py, f64>,
    cross: PyReadonlyArray2<'py, f64>,
    along: PyReadonlyArray2<'py, f64>,
    on_ball: PyReadonlyArray1<'py, bool>,
    faces: PyReadonlyArray2<'py, u32>,
    turns: PyReadonlyArray1<'py, f64>,
    weights: PyReadonlyArray1<'py, f64>,
    min_area: f64,
    min_cos: f64,
    stiffness: f64,
    lift_cost: f64,
    max_lift: f64,
    iterations: usize,
) -> PyResult<Untangled<'py>> {
    guarded("untangle_lids", || {
        let nodes = facesdk_rig::LidNodes {
            rel: rows::<f64, 3>(&rel, "rel", DOMAIN)?,
            cross: rows::<f64, 3>(&cross, "cross", DOMAIN)?,
            along: rows::<f64, 3>(&along, "along", DOMAIN)?,
            on_ball: elements(&on_ball, "on_ball", DOMAIN)?,
        };
        let f = rows::<u32, 3>(&faces, "faces", DOMAIN)?;
        let t = elements(&turns, "turns", DOMAIN)?;
        let w = elements(&weights, "weights", DOMAIN)?;
        let settings = facesdk_rig::Untangling {
            min_area,
            min_cos,
            stiffness,
            lift_cost,
            max_lift,
            iterations,
        };
        let out = py
            .detach(|| facesdk_rig::untangle_lids(&nodes, f, t, w, &settings))
            .raise()?;
        Ok((
            Array1::from(out.turns).into_pyarray(py),
            Array1::from(out.lifts).into_pyarray(py),
            out.short,
            out.folded,
        ))
    })
}
