//! Bindings of `facesdk-recon`: the paper's iteration and the bundle adjustment.

use facesdk_recon::{Affine, BundleOptions, BundleProblem, BundleState, Mark};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::prelude::*;

use crate::arrays::{elements, mats, rows};
use crate::errors::{guarded, Domain, Failure, Raise};

const DOMAIN: Domain = Domain::Reconstruction;

fn marks(
    view: &PyReadonlyArray1<'_, u32>,
    point: &PyReadonlyArray1<'_, u32>,
) -> PyResult<Vec<Mark>> {
    let (v, p) = (
        elements(view, "view", DOMAIN)?,
        elements(point, "point", DOMAIN)?,
    );
    if v.len() != p.len() {
        return Err(Failure::new(
            DOMAIN,
            format!(
                "view and point must have the same length, got {} and {}",
                v.len(),
                p.len()
            ),
        )
        .into());
    }
    Ok(v.iter()
        .zip(p)
        .map(|(&view, &point)| Mark { view, point })
        .collect())
}

fn array2<const K: usize>(py: Python<'_>, rows: &[[f64; K]]) -> Py<PyArray2<f64>> {
    Array2::from_shape_fn((rows.len(), K), |(i, j)| rows[i][j])
        .into_pyarray(py)
        .unbind()
}

fn array3<const R: usize, const C: usize>(
    py: Python<'_>,
    mats: &[[[f64; C]; R]],
) -> Py<PyArray3<f64>> {
    Array3::from_shape_fn((mats.len(), R, C), |(n, i, j)| mats[n][i][j])
        .into_pyarray(py)
        .unbind()
}

/// The best iterate of one depth branch of the paper's iteration.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct PaperBranch {
    /// (N, 3) the shape S, centred.
    #[pyo3(get)]
    shape: Py<PyArray2<f64>>,
    /// (F, 3, 3) per photo the rotation with rows I, J, K.
    #[pyo3(get)]
    rotations: Py<PyArray3<f64>>,
    /// (F, 2) per photo c of equation (1).
    #[pyo3(get)]
    centroid: Py<PyArray2<f64>>,
    /// (F,) per photo the distance ratio λ.
    #[pyo3(get)]
    distance_ratio: Py<PyArray1<f64>>,
    /// RMS perspective reprojection error, pixels.
    #[pyo3(get)]
    rms_px: f64,
}

/// What `paper_iteration` found: both branches' best iterates and the passes run.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct PaperIteration {
    /// Branch 0 starts from the factorization as found, branch 1 from its depth mirror.
    #[pyo3(get)]
    branches: (Py<PaperBranch>, Py<PaperBranch>),
    /// Passes of the iteration, the first (orthographic) one included.
    #[pyo3(get)]
    iterations: usize,
}

/// The paper's iteration (§2.1, steps 1–4), both depth branches.
#[pyfunction]
#[pyo3(signature = (
    p, q0, view, point, focal, m, t, s, *, max_iterations, threshold_px, stall_tolerance
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn paper_iteration(
    py: Python<'_>,
    p: PyReadonlyArray2<'_, f64>,
    q0: PyReadonlyArray2<'_, f64>,
    view: PyReadonlyArray1<'_, u32>,
    point: PyReadonlyArray1<'_, u32>,
    focal: PyReadonlyArray1<'_, f64>,
    m: PyReadonlyArray3<'_, f64>,
    t: PyReadonlyArray2<'_, f64>,
    s: PyReadonlyArray2<'_, f64>,
    max_iterations: usize,
    threshold_px: f64,
    stall_tolerance: f64,
) -> PyResult<PaperIteration> {
    guarded("paper_iteration", || {
        let p = rows::<f64, 2>(&p, "p", DOMAIN)?;
        let q0 = rows::<f64, 2>(&q0, "q0", DOMAIN)?;
        let marks = marks(&view, &point)?;
        let focal = elements(&focal, "focal", DOMAIN)?;
        let start = Affine {
            m: mats::<2, 3>(&m, "m", DOMAIN)?.to_vec(),
            t: rows::<f64, 2>(&t, "t", DOMAIN)?.to_vec(),
            s: rows::<f64, 3>(&s, "s", DOMAIN)?.to_vec(),
        };
        let options = facesdk_recon::IterationOptions {
            max_iterations,
            threshold_px,
            stall_tolerance,
        };
        let result = py
            .detach(|| facesdk_recon::paper_iteration(p, q0, &marks, focal, start, &options))
            .raise()?;
        let branch = |b: &facesdk_recon::BranchResult| {
            Py::new(
                py,
                PaperBranch {
                    shape: array2(py, &b.shape),
                    rotations: array3(py, &b.rotations),
                    centroid: array2(py, &b.centroid),
                    distance_ratio: Array1::from(b.lambda.clone()).into_pyarray(py).unbind(),
                    rms_px: b.rms_px,
                },
            )
        };
        let [b0, b1] = &result.branches;
        Ok(PaperIteration {
            branches: (branch(b0)?, branch(b1)?),
            iterations: result.iterations,
        })
    })
}

/// A bundle adjustment's solution and how it ended.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct BundleResult {
    /// (F, 3, 3) per photo `R` of `X_cam = R X + t`.
    #[pyo3(get)]
    rotations: Py<PyArray3<f64>>,
    /// (F, 3) per photo `t`.
    #[pyo3(get)]
    translations: Py<PyArray2<f64>>,
    /// (N, 3) the 3-D points.
    #[pyo3(get)]
    points: Py<PyArray2<f64>>,
    /// (F,) per photo the focal length, pixels.
    #[pyo3(get)]
    focal: Py<PyArray1<f64>>,
    /// Accepted Levenberg–Marquardt steps.
    #[pyo3(get)]
    iterations: usize,
    /// Final robust cost, pixels².
    #[pyo3(get)]
    cost: f64,
    /// Whether it stopped because the cost stopped decreasing.
    #[pyo3(get)]
    converged: bool,
}

/// Cauchy-robust perspective bundle adjustment over poses, points and a shared focal.
#[pyfunction]
#[pyo3(signature = (
    uv, view, point, principal, focal_free, rotations, translations, points, focal,
    *, cauchy_scale, max_iterations, tolerance
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn bundle_adjust(
    py: Python<'_>,
    uv: PyReadonlyArray2<'_, f64>,
    view: PyReadonlyArray1<'_, u32>,
    point: PyReadonlyArray1<'_, u32>,
    principal: PyReadonlyArray2<'_, f64>,
    focal_free: PyReadonlyArray1<'_, bool>,
    rotations: PyReadonlyArray3<'_, f64>,
    translations: PyReadonlyArray2<'_, f64>,
    points: PyReadonlyArray2<'_, f64>,
    focal: PyReadonlyArray1<'_, f64>,
    cauchy_scale: f64,
    max_iterations: usize,
    tolerance: f64,
) -> PyResult<BundleResult> {
    guarded("bundle_adjust", || {
        let uv = rows::<f64, 2>(&uv, "uv", DOMAIN)?;
        let marks = marks(&view, &point)?;
        let principal = rows::<f64, 2>(&principal, "principal", DOMAIN)?;
        let free = elements(&focal_free, "focal_free", DOMAIN)?;
        let mut state = BundleState {
            rotations: mats::<3, 3>(&rotations, "rotations", DOMAIN)?.to_vec(),
            translations: rows::<f64, 3>(&translations, "translations", DOMAIN)?.to_vec(),
            points: rows::<f64, 3>(&points, "points", DOMAIN)?.to_vec(),
            focal: elements(&focal, "focal", DOMAIN)?.to_vec(),
        };
        let options = BundleOptions {
            cauchy_scale,
            max_iterations,
            tolerance,
        };
        let problem = BundleProblem {
            marks: &marks,
            uv,
            principal,
            focal_free: free,
        };
        let report = py
            .detach(|| facesdk_recon::bundle_adjust(&problem, &mut state, &options))
            .raise()?;
        Ok(BundleResult {
            rotations: array3(py, &state.rotations),
            translations: array2(py, &state.translations),
            points: array2(py, &state.points),
            focal: Array1::from(state.focal).into_pyarray(py).unbind(),
            iterations: report.iterations,
            cost: report.cost,
            converged: report.converged,
        })
    })
}
