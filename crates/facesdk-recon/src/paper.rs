//! The numeric steps of one pass of the paper's iteration (§2.1, steps 1 and 2).
//!
//! The Python SDK drives the iteration (which branch, when to stop, which iterate to
//! keep); each pass calls [`orthographic_step`] on the rescaled measurements and
//! [`perspective_eval`] on the original ones.

use crate::dense::{mat_vec, symmetric_eigen, M3, V3};
use crate::factor::{factorize, Affine};
use crate::{check_marks, Mark, ReconError};

/// The metric shape and poses that step 1 produces.
#[derive(Debug, Clone, PartialEq)]
pub struct OrthoStep {
    /// Per photo the rotation whose rows are I, J and K = I × J.
    pub rotations: Vec<M3>,
    /// Per photo the centroid's image in the λ-scaled units of equation (1).
    pub centroid: Vec<[f64; 2]>,
    /// Per photo the scale of its motion rows (1 when the rescaling is consistent).
    pub scale: Vec<f64>,
}

/// Q with `M Q` scaled-orthographic in every photo: rows of equal length, orthogonal.
///
/// Solves `|a Q|² = |b Q|²`, `(a Q)·(b Q) = 0` for `L = Q Qᵀ` (6 unknowns, linear) with
/// the mean squared row length fixed to 1. With fewer than 3 photos the system is
/// underdetermined and the solution nearest the isotropic one is taken. A noisy L may
/// be indefinite: its eigenvalues are clipped to a small positive floor.
fn metric_upgrade(m: &[[[f64; 3]; 2]]) -> Option<M3> {
    let g = |x: &[f64; 3], y: &[f64; 3]| {
        [
            x[0] * y[0],
            x[0] * y[1] + x[1] * y[0],
            x[0] * y[2] + x[2] * y[0],
            x[1] * y[1],
            x[1] * y[2] + x[2] * y[1],
            x[2] * y[2],
        ]
    };
    let mut ctc = [0.0f64; 36];
    let mut norm_row = [0.0f64; 6];
    for rows in m {
        let (a, b) = (&rows[0], &rows[1]);
        let (gaa, gbb, gab) = (g(a, a), g(b, b), g(a, b));
        let c1: [f64; 6] = std::array::from_fn(|i| gaa[i] - gbb[i]);
        for i in 0..6 {
            norm_row[i] += 0.5 * (gaa[i] + gbb[i]) / m.len() as f64;
            for j in 0..6 {
                ctc[i * 6 + j] += c1[i] * c1[j] + gab[i] * gab[j];
            }
        }
    }
    let l: [f64; 6] = if m.len() >= 3 {
        let (_, vectors) = symmetric_eigen(&ctc, 6);
        std::array::from_fn(|i| vectors[i * 6])
    } else {
        let iso = [1.0, 0.0, 0.0, 1.0, 0.0, 1.0];
        let eps = 1e-3
            * (0..6)
                .map(|i| ctc[i * 6 + i])
                .fold(0.0, f64::max)
                .max(1e-12);
        let mut a = crate::dense::Square::zeros(6);
        a.a.copy_from_slice(&ctc);
        for i in 0..6 {
            a.add(i, i, eps);
        }
        let mut b: Vec<f64> = iso.iter().map(|v| eps * v).collect();
        if !a.cholesky_solve(&mut b) {
            return None;
        }
        std::array::from_fn(|i| b[i])
    };
    let scale: f64 = (0..6).map(|i| norm_row[i] * l[i]).sum();
    if scale.is_nan() || scale.abs() <= 1e-300 {
        return None;
    }
    let l = l.map(|v| v / scale);
    let lm = [l[0], l[1], l[2], l[1], l[3], l[4], l[2], l[4], l[5]];
    let (values, vectors) = symmetric_eigen(&lm, 3);
    let floor = 1e-4 * values[2].max(1e-12);
    let mut q = [[0.0; 3]; 3];
    for (k, &w) in values.iter().enumerate() {
        let root = w.max(floor).sqrt();
        for (i, row) in q.iter_mut().enumerate() {
            row[k] = vectors[i * 3 + k] * root;
        }
    }
    Some(q)
}

fn inv3_general(m: &M3) -> Option<M3> {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.is_nan() || det.abs() <= 1e-300 {
        return None;
    }
    let d = 1.0 / det;
    Some([
        [
            (m[1][1] * m[2][2] - m[1][2] * m[2][1]) * d,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * d,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * d,
        ],
        [
            (m[1][2] * m[2][0] - m[1][0] * m[2][2]) * d,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * d,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * d,
        ],
        [
            (m[1][0] * m[2][1] - m[1][1] * m[2][0]) * d,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * d,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * d,
        ],
    ])
}

fn cross(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The nearest pair of orthonormal rows to `a` (polar decomposition `(A Aᵀ)^-½ A`).
fn orthonormal_rows(a: &[[f64; 3]; 2]) -> [[f64; 3]; 2] {
    let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (p, q, r) = (dot(&a[0], &a[0]), dot(&a[0], &a[1]), dot(&a[1], &a[1]));
    // sqrt of the SPD 2×2 [[p, q], [q, r]]: (B + s I) / t with s = sqrt(det), t = sqrt(tr + 2s).
    let s = (p * r - q * q).max(0.0).sqrt();
    let t = (p + r + 2.0 * s).sqrt();
    let (sp, sq, sr) = ((p + s) / t, q / t, (r + s) / t);
    let det = sp * sr - sq * sq;
    let (ip, iq, ir) = (sr / det, -sq / det, sp / det);
    let row = |u: f64, v: f64| std::array::from_fn(|k| u * a[0][k] + v * a[1][k]);
    [row(ip, iq), row(iq, ir)]
}

/// Step 1 of a pass: factor the (rescaled) measurements `q`, upgrade to a metric shape,
/// move the origin to the centroid of the points and split every photo's motion into a
/// rotation, a scale and the centroid's position. `affine` is the start and is
/// overwritten by the upgraded, centred factorization.
///
/// # Errors
/// As [`factorize`]; the upgrade failing for degenerate marks is `Degenerate`.
pub fn orthographic_step(
    q: &[[f64; 2]],
    marks: &[Mark],
    affine: &mut Affine,
    max_iterations: usize,
    tolerance: f64,
) -> Result<OrthoStep, ReconError> {
    factorize(q, marks, affine, max_iterations, tolerance)?;
    let qm = metric_upgrade(&affine.m).ok_or(ReconError::Degenerate)?;
    let q_inv = inv3_general(&qm).ok_or(ReconError::Degenerate)?;
    let n = affine.s.len() as f64;
    let mut s: Vec<V3> = affine.s.iter().map(|p| mat_vec(&q_inv, p)).collect();
    let mut centroid = [0.0; 3];
    for p in &s {
        for k in 0..3 {
            centroid[k] += p[k] / n;
        }
    }
    for p in &mut s {
        for k in 0..3 {
            p[k] -= centroid[k];
        }
    }
    let mut out = OrthoStep {
        rotations: Vec::with_capacity(affine.m.len()),
        centroid: Vec::with_capacity(affine.m.len()),
        scale: Vec::with_capacity(affine.m.len()),
    };
    for (rows, t) in affine.m.iter_mut().zip(affine.t.iter_mut()) {
        for row in rows.iter_mut() {
            *row = std::array::from_fn(|j| (0..3).map(|k| row[k] * qm[k][j]).sum());
        }
        for (k, row) in rows.iter().enumerate() {
            t[k] += row[0] * centroid[0] + row[1] * centroid[1] + row[2] * centroid[2];
        }
        let sq = |r: &[f64; 3]| r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        let scale = (0.5 * (sq(&rows[0]) + sq(&rows[1]))).sqrt();
        let ij = orthonormal_rows(rows);
        out.rotations.push([ij[0], ij[1], cross(&ij[0], &ij[1])]);
        out.centroid.push([t[0] / scale, t[1] / scale]);
        out.scale.push(scale);
    }
    affine.s = s;
    Ok(out)
}

/// Step 2 and the error of step 4 for a metric solution, on the original normalized
/// measurements `p` (pixels relative to the principal point, divided by the focal).
#[derive(Debug, Clone, PartialEq)]
pub struct PerspectiveEval {
    /// Per photo the distance ratio λ^f of the paper's step 2.
    pub lambda: Vec<f64>,
    /// Per mark `λ^f + S_n·K^f`, the factor of step 3.
    pub depth: Vec<f64>,
    /// RMS over the marks of the perspective reprojection error, pixels.
    pub rms_px: f64,
}

/// λ^f = Σ (‖c + (S·I, S·J)‖ − ‖p‖ S·K) / Σ ‖p‖ over the visible marks of photo f, kept
/// large enough that every visible point stays in front of the camera, then the
/// rescaling factors and the reprojection error of equation (1).
///
/// # Errors
/// When the arrays disagree in length or an index is out of range.
pub fn perspective_eval(
    p: &[[f64; 2]],
    marks: &[Mark],
    focal: &[f64],
    shape: &[V3],
    rotations: &[M3],
    centroid: &[[f64; 2]],
) -> Result<PerspectiveEval, ReconError> {
    let n_views = rotations.len();
    check_marks(marks, p.len(), n_views, shape.len())?;
    for (what, len) in [("focal", focal.len()), ("centroid", centroid.len())] {
        if len != n_views {
            return Err(ReconError::LengthMismatch {
                what,
                expected: n_views,
                actual: len,
            });
        }
    }
    let radius = (shape
        .iter()
        .map(|s| s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
        .sum::<f64>()
        / shape.len().max(1) as f64)
        .sqrt();
    let mut num = vec![0.0; n_views];
    let mut den = vec![0.0; n_views];
    let mut floor = vec![f64::NEG_INFINITY; n_views];
    let proj: Vec<V3> = marks
        .iter()
        .map(|m| mat_vec(&rotations[m.view as usize], &shape[m.point as usize]))
        .collect();
    for ((m, pv), sp) in marks.iter().zip(p).zip(&proj) {
        let f = m.view as usize;
        let c = centroid[f];
        let pn = pv[0].hypot(pv[1]);
        num[f] += (c[0] + sp[0]).hypot(c[1] + sp[1]) - pn * sp[2];
        den[f] += pn;
        floor[f] = floor[f].max(-sp[2] + 0.05 * radius);
    }
    let lambda: Vec<f64> = (0..n_views)
        .map(|f| (num[f] / den[f].max(1e-12)).max(floor[f]))
        .collect();
    let mut sum = 0.0;
    let mut depth = Vec::with_capacity(marks.len());
    for ((m, pv), sp) in marks.iter().zip(p).zip(&proj) {
        let f = m.view as usize;
        let d = lambda[f] + sp[2];
        let c = centroid[f];
        let ex = ((c[0] + sp[0]) / d - pv[0]) * focal[f];
        let ey = ((c[1] + sp[1]) / d - pv[1]) * focal[f];
        sum += ex * ex + ey * ey;
        depth.push(d);
    }
    Ok(PerspectiveEval {
        lambda,
        depth,
        rms_px: (sum / marks.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dense::rodrigues;

    #[test]
    fn orthonormal_rows_are_orthonormal_and_nearest() {
        let a = [[1.1, 0.1, -0.2], [0.05, 0.9, 0.3]];
        let r = orthonormal_rows(&a);
        let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
        assert!((dot(&r[0], &r[0]) - 1.0).abs() < 1e-12);
        assert!((dot(&r[1], &r[1]) - 1.0).abs() < 1e-12);
        assert!(dot(&r[0], &r[1]).abs() < 1e-12);
        // Already orthonormal rows are kept.
        let rot = rodrigues(&[0.2, -0.4, 0.1]);
        let kept = orthonormal_rows(&[rot[0], rot[1]]);
        for k in 0..3 {
            assert!((kept[0][k] - rot[0][k]).abs() < 1e-12);
            assert!((kept[1][k] - rot[1][k]).abs() < 1e-12);
        }
    }

    #[test]
    fn upgrade_recovers_scaled_orthographic_cameras() {
        // Motions s_f R_f[0..2] seen through an unknown affine A: M = s R A^-1 style.
        let a: M3 = [[1.3, 0.2, -0.1], [0.1, 0.8, 0.3], [-0.2, 0.1, 1.1]];
        let mut m = Vec::new();
        for (k, s) in [0.9, 1.1, 1.0, 0.7, 1.2].iter().enumerate() {
            let r = rodrigues(&[0.3 * k as f64 - 0.5, 0.7 * k as f64, 0.1]);
            let rows: [[f64; 3]; 2] = std::array::from_fn(|i| {
                std::array::from_fn(|j| s * (0..3).map(|k2| r[i][k2] * a[k2][j]).sum::<f64>())
            });
            m.push(rows);
        }
        let q = metric_upgrade(&m).unwrap();
        for rows in &m {
            let u: [[f64; 3]; 2] = std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|k| rows[i][k] * q[k][j]).sum())
            });
            let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
            let (aa, bb, ab) = (dot(&u[0], &u[0]), dot(&u[1], &u[1]), dot(&u[0], &u[1]));
            assert!((aa - bb).abs() < 1e-9 * aa, "{aa} {bb}");
            assert!(ab.abs() < 1e-9 * aa);
        }
    }

    #[test]
    fn lambda_of_an_exact_perspective_scene() {
        // p = (c + S·I) / (λ + S·K) exactly: the formula returns λ and a zero error.
        let shape: Vec<V3> = (0..8)
            .map(|i| {
                let x = i as f64;
                [
                    0.1 * (x * 1.3).sin(),
                    0.1 * (x * 0.7).cos(),
                    0.05 * (x * 2.1).sin(),
                ]
            })
            .collect();
        let rotations = vec![rodrigues(&[0.1, 0.5, 0.0]), rodrigues(&[-0.2, -0.6, 0.1])];
        let centroid = vec![[0.02, -0.01], [0.0, 0.03]];
        let lambda = [0.6, 1.1];
        let mut marks = vec![];
        let mut p = vec![];
        for f in 0..2 {
            for (n, s) in shape.iter().enumerate() {
                let sp = mat_vec(&rotations[f], s);
                let d = lambda[f] + sp[2];
                marks.push(Mark {
                    view: f as u32,
                    point: n as u32,
                });
                p.push([(centroid[f][0] + sp[0]) / d, (centroid[f][1] + sp[1]) / d]);
            }
        }
        let ev =
            perspective_eval(&p, &marks, &[1000.0, 1000.0], &shape, &rotations, &centroid).unwrap();
        for f in 0..2 {
            assert!((ev.lambda[f] - lambda[f]).abs() < 1e-12, "{:?}", ev.lambda);
        }
        assert!(ev.rms_px < 1e-9);
    }
}

/// Settings of [`paper_iteration`] (the paper's step 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationOptions {
    /// The paper's "predetermined number of iterations".
    pub max_iterations: usize,
    /// Stop a branch when its RMS error is below this, pixels.
    pub threshold_px: f64,
    /// Stop a branch when a pass improves its best error by less than this fraction.
    pub stall_tolerance: f64,
}

/// The best iterate of one depth branch.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchResult {
    /// The shape S (centred).
    pub shape: Vec<V3>,
    /// Per photo the rotation with rows I, J, K.
    pub rotations: Vec<M3>,
    /// Per photo c of equation (1).
    pub centroid: Vec<[f64; 2]>,
    /// Per photo λ.
    pub lambda: Vec<f64>,
    /// RMS perspective reprojection error, pixels.
    pub rms_px: f64,
}

/// What [`paper_iteration`] returns: the best iterate of each branch (the first pass's
/// factorization and its depth mirror) and the number of passes run.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationResult {
    /// Branch 0 starts from the factorization as found, branch 1 from its mirror.
    pub branches: [BranchResult; 2],
    /// Passes of the iteration (the first, orthographic one included).
    pub iterations: usize,
}

#[derive(Clone)]
struct State {
    affine: Affine,
    step: OrthoStep,
    eval: PerspectiveEval,
}

impl State {
    fn result(&self) -> BranchResult {
        BranchResult {
            shape: self.affine.s.clone(),
            rotations: self.step.rotations.clone(),
            centroid: self.step.centroid.clone(),
            lambda: self.eval.lambda.clone(),
            rms_px: self.eval.rms_px,
        }
    }
}

/// The depth mirror S_z → −S_z of an iterate, with the rotations to match.
fn mirrored(
    st: &State,
    p: &[[f64; 2]],
    marks: &[Mark],
    focal: &[f64],
) -> Result<State, ReconError> {
    let flip = |v: [f64; 3]| [v[0], v[1], -v[2]];
    let mut affine = st.affine.clone();
    for rows in &mut affine.m {
        *rows = [flip(rows[0]), flip(rows[1])];
    }
    for s in &mut affine.s {
        *s = flip(*s);
    }
    let mut step = st.step.clone();
    for r in &mut step.rotations {
        let (i, j) = (flip(r[0]), flip(r[1]));
        *r = [i, j, cross(&i, &j)];
    }
    let eval = perspective_eval(p, marks, focal, &affine.s, &step.rotations, &step.centroid)?;
    Ok(State { affine, step, eval })
}

fn det_cross(a: &[V3], b: &[V3]) -> f64 {
    // det(Aᵀ B) for the 3×3 matrix Σ_n a_n b_nᵀ.
    let mut m = [[0.0; 3]; 3];
    for (x, y) in a.iter().zip(b) {
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += x[i] * y[j];
            }
        }
    }
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The paper's iteration (§2.1, steps 1–4) on normalized measurements `p`, both depth
/// branches.
///
/// The first pass factors `q0` (the measurements themselves for the paper's orthographic
/// start, or measurements already rescaled by known depths) from `start`; every later
/// pass rescales the *original* measurements, `q = p (λ + S·K)`, factors them from the
/// previous factorization, upgrades, and computes λ and the error. Each branch keeps its
/// mirror class from pass to pass (the new shape is mirrored when det(S_oldᵀ S_new) < 0),
/// stops below `threshold_px` or when it stalls, and keeps its best iterate; after the
/// third pass a branch more than twice as bad as the other is dropped.
///
/// # Errors
/// As [`orthographic_step`] and [`perspective_eval`].
pub fn paper_iteration(
    p: &[[f64; 2]],
    q0: &[[f64; 2]],
    marks: &[Mark],
    focal: &[f64],
    start: Affine,
    options: &IterationOptions,
) -> Result<IterationResult, ReconError> {
    let mut affine = start;
    let step = orthographic_step(q0, marks, &mut affine, 50, 1e-8)?;
    let eval = perspective_eval(p, marks, focal, &affine.s, &step.rotations, &step.centroid)?;
    let first = State { affine, step, eval };
    let second = mirrored(&first, p, marks, focal)?;
    let mut current = [first, second];
    let mut best = current.clone();
    let mut active = [true, true];
    let mut iterations = 1;
    for it in 1..options.max_iterations {
        if !active.iter().any(|&a| a) {
            break;
        }
        iterations = it + 1;
        for k in 0..2 {
            if !active[k] {
                continue;
            }
            let prev = &current[k];
            let q: Vec<[f64; 2]> = p
                .iter()
                .zip(&prev.eval.depth)
                .map(|(pv, d)| [pv[0] * d, pv[1] * d])
                .collect();
            let mut affine = prev.affine.clone();
            let step = orthographic_step(&q, marks, &mut affine, 3, 1e-7)?;
            let eval =
                perspective_eval(p, marks, focal, &affine.s, &step.rotations, &step.centroid)?;
            let mut st = State { affine, step, eval };
            if det_cross(&prev.affine.s, &st.affine.s) < 0.0 {
                st = mirrored(&st, p, marks, focal)?;
            }
            let best_err = best[k].eval.rms_px;
            let stalled = st.eval.rms_px >= best_err
                || best_err - st.eval.rms_px < options.stall_tolerance * best_err;
            if st.eval.rms_px < best_err {
                best[k] = st.clone();
            }
            let done = st.eval.rms_px < options.threshold_px || stalled;
            current[k] = st;
            if done {
                active[k] = false;
            }
        }
        if active[0] && active[1] && it >= 2 {
            let (e0, e1) = (best[0].eval.rms_px, best[1].eval.rms_px);
            if e0 > 2.0 * e1 {
                active[0] = false;
            } else if e1 > 2.0 * e0 {
                active[1] = false;
            }
        }
    }
    Ok(IterationResult {
        branches: [best[0].result(), best[1].result()],
        iterations,
    })
}
