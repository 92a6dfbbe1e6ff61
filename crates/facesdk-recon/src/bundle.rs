//! Robust perspective bundle adjustment (the refinement after the paper's iteration).

use crate::dense::{inv3, mat_mul, mat_vec, rodrigues, Square, M3, V3};
use crate::factor::group_by_point;
use crate::{all_finite, check_marks, Mark, ReconError};

/// What was measured: the marks, their pixel positions, and per photo its principal
/// point and whether its focal length is unknown.
#[derive(Debug, Clone, Copy)]
pub struct BundleProblem<'a> {
    /// Which photo and point each measurement belongs to.
    pub marks: &'a [Mark],
    /// Pixel position of each mark.
    pub uv: &'a [[f64; 2]],
    /// Principal point of each photo, pixels.
    pub principal: &'a [[f64; 2]],
    /// Photos whose focal length is unknown; they share one estimated focal length.
    pub focal_free: &'a [bool],
}

/// The unknowns, overwritten by the solution.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleState {
    /// Per photo `R` in `X_cam = R X + t` (row-major).
    pub rotations: Vec<M3>,
    /// Per photo `t`.
    pub translations: Vec<V3>,
    /// The 3-D points.
    pub points: Vec<V3>,
    /// Per photo focal length, pixels (free photos move together).
    pub focal: Vec<f64>,
}

/// Settings of [`bundle_adjust`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleOptions {
    /// Scale of the Cauchy loss in pixels: residuals well above it lose their pull.
    pub cauchy_scale: f64,
    /// Most Levenberg–Marquardt steps.
    pub max_iterations: usize,
    /// Stop when a step lowers the cost by less than this fraction.
    pub tolerance: f64,
}

impl Default for BundleOptions {
    fn default() -> Self {
        Self {
            cauchy_scale: 3.0,
            max_iterations: 60,
            tolerance: 1e-7,
        }
    }
}

/// How a bundle adjustment ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleReport {
    /// Accepted steps.
    pub iterations: usize,
    /// Final robust cost, `Σ c²/2 · ln(1 + |r|²/c²)` in pixels².
    pub cost: f64,
    /// Whether it stopped because the cost stopped decreasing (not for lack of steps).
    pub converged: bool,
}

/// Residual of one mark and its camera-frame point, or None behind the camera.
#[inline]
fn project(p: &BundleProblem<'_>, s: &BundleState, i: usize) -> Option<([f64; 2], V3)> {
    let m = p.marks[i];
    let (f, n) = (m.view as usize, m.point as usize);
    let rx = mat_vec(&s.rotations[f], &s.points[n]);
    let t = s.translations[f];
    let y = [rx[0] + t[0], rx[1] + t[1], rx[2] + t[2]];
    // NaN compares false, so it is rejected along with points behind the camera.
    if y[2].is_nan() || y[2] <= 0.0 {
        return None;
    }
    let fl = s.focal[f];
    let pp = p.principal[f];
    Some((
        [
            fl * y[0] / y[2] + pp[0] - p.uv[i][0],
            fl * y[1] / y[2] + pp[1] - p.uv[i][1],
        ],
        y,
    ))
}

fn robust_cost(p: &BundleProblem<'_>, s: &BundleState, c2: f64) -> Option<f64> {
    let mut total = 0.0;
    for i in 0..p.marks.len() {
        let (r, _) = project(p, s, i)?;
        total += 0.5 * c2 * ((r[0] * r[0] + r[1] * r[1]) / c2).ln_1p();
    }
    total.is_finite().then_some(total)
}

fn validate(p: &BundleProblem<'_>, s: &BundleState, o: &BundleOptions) -> Result<(), ReconError> {
    let n_views = s.rotations.len();
    check_marks(p.marks, p.uv.len(), n_views, s.points.len())?;
    for (what, len) in [
        ("translations", s.translations.len()),
        ("focal", s.focal.len()),
        ("principal", p.principal.len()),
        ("focal_free", p.focal_free.len()),
    ] {
        if len != n_views {
            return Err(ReconError::LengthMismatch {
                what,
                expected: n_views,
                actual: len,
            });
        }
    }
    if !all_finite(p.uv.iter().flatten()) {
        return Err(ReconError::NonFinite { what: "uv" });
    }
    if !all_finite(p.principal.iter().flatten()) {
        return Err(ReconError::NonFinite { what: "principal" });
    }
    if !all_finite(s.rotations.iter().flatten().flatten())
        || !all_finite(s.translations.iter().flatten())
        || !all_finite(s.points.iter().flatten())
    {
        return Err(ReconError::NonFinite {
            what: "starting poses and points",
        });
    }
    if !s.focal.iter().all(|f| f.is_finite() && *f > 0.0) {
        return Err(ReconError::NotPositive { what: "focal" });
    }
    if !(o.cauchy_scale.is_finite() && o.cauchy_scale > 0.0) {
        return Err(ReconError::NotPositive {
            what: "cauchy_scale",
        });
    }
    Ok(())
}

/// Minimises the Cauchy-robust reprojection error over every photo's pose, every point
/// and, when some photos' focal length is unknown, one focal length they share.
///
/// Levenberg–Marquardt with iteratively reweighted Gauss–Newton steps: rotations move
/// by `R ← exp([ω]×) R`, the shared focal length by `f ← f·exp(δ)`. The point blocks
/// are eliminated (Schur complement) and the camera system solved by Cholesky. The
/// result keeps the gauge (origin, orientation, scale) near where the start put it.
/// If no step can lower the cost the start is returned unchanged.
///
/// # Errors
/// [`ReconError`] when the arrays disagree in length, an index is out of range, a
/// number is not finite or a focal length or the loss scale is not positive.
pub fn bundle_adjust(
    problem: &BundleProblem<'_>,
    state: &mut BundleState,
    options: &BundleOptions,
) -> Result<BundleReport, ReconError> {
    validate(problem, state, options)?;
    let n_views = state.rotations.len();
    let n_points = state.points.len();
    let any_free = problem.focal_free.iter().any(|&b| b);
    let dim = 6 * n_views + usize::from(any_free);
    let focal_index = 6 * n_views;
    let c2 = options.cauchy_scale * options.cauchy_scale;
    let (start, order) = group_by_point(problem.marks, n_points);
    let n_marks = problem.marks.len();
    let Some(mut current) = robust_cost(problem, state, c2) else {
        return Ok(BundleReport {
            iterations: 0,
            cost: f64::INFINITY,
            converged: false,
        });
    };
    let mut mu = 1e-4;
    let mut iterations = 0;
    let mut converged = false;
    // Per mark: camera Jacobian columns (up to 7) and W = w J_camᵀ J_X (7×3).
    let mut w_blocks = vec![[[0.0f64; 3]; 7]; n_marks];
    let mut cam_cols = vec![[0usize; 7]; n_marks];
    let mut n_cols = vec![6usize; n_marks];
    for _ in 0..options.max_iterations {
        let mut hcc = Square::zeros(dim);
        let mut gc = vec![0.0; dim];
        let mut hpp = vec![[[0.0f64; 3]; 3]; n_points];
        let mut gp = vec![[0.0f64; 3]; n_points];
        for i in 0..n_marks {
            let Some((r, y)) = project(problem, state, i) else {
                return Ok(BundleReport {
                    iterations,
                    cost: current,
                    converged: false,
                });
            };
            let m = problem.marks[i];
            let (f, n) = (m.view as usize, m.point as usize);
            let w = 1.0 / (1.0 + (r[0] * r[0] + r[1] * r[1]) / c2);
            let fl = state.focal[f];
            let iz = 1.0 / y[2];
            // d(pixel)/d(Y): A = f/z [[1, 0, -x/z], [0, 1, -y/z]].
            let a = [
                [fl * iz, 0.0, -fl * y[0] * iz * iz],
                [0.0, fl * iz, -fl * y[1] * iz * iz],
            ];
            let t = state.translations[f];
            let rx = [y[0] - t[0], y[1] - t[1], y[2] - t[2]];
            let mut jc = [[0.0f64; 7]; 2];
            let mut jx = [[0.0f64; 3]; 2];
            let rot = &state.rotations[f];
            for k in 0..2 {
                let ak = a[k];
                // d/dω of (ω × RX) = -[RX]×, so J_ω = A · (-[RX]×) = (RX × A_k).
                jc[k][0] = rx[1] * ak[2] - rx[2] * ak[1];
                jc[k][1] = rx[2] * ak[0] - rx[0] * ak[2];
                jc[k][2] = rx[0] * ak[1] - rx[1] * ak[0];
                jc[k][3..6].copy_from_slice(&ak);
                for j in 0..3 {
                    jx[k][j] = ak[0] * rot[0][j] + ak[1] * rot[1][j] + ak[2] * rot[2][j];
                }
            }
            let mut cols = [0usize; 7];
            for (c, col) in cols.iter_mut().enumerate().take(6) {
                *col = 6 * f + c;
            }
            let mut nc = 6;
            if problem.focal_free[f] {
                jc[0][6] = fl * y[0] * iz;
                jc[1][6] = fl * y[1] * iz;
                cols[6] = focal_index;
                nc = 7;
            }
            for a_i in 0..nc {
                gc[cols[a_i]] += w * (jc[0][a_i] * r[0] + jc[1][a_i] * r[1]);
                for b_i in 0..nc {
                    hcc.add(
                        cols[a_i],
                        cols[b_i],
                        w * (jc[0][a_i] * jc[0][b_i] + jc[1][a_i] * jc[1][b_i]),
                    );
                }
                for j in 0..3 {
                    w_blocks[i][a_i][j] = w * (jc[0][a_i] * jx[0][j] + jc[1][a_i] * jx[1][j]);
                }
            }
            for a_i in 0..3 {
                gp[n][a_i] += w * (jx[0][a_i] * r[0] + jx[1][a_i] * r[1]);
                for b_i in 0..3 {
                    hpp[n][a_i][b_i] += w * (jx[0][a_i] * jx[0][b_i] + jx[1][a_i] * jx[1][b_i]);
                }
            }
            cam_cols[i] = cols;
            n_cols[i] = nc;
        }
        let mut accepted = None;
        for _ in 0..12 {
            let mut a = hcc.clone();
            let mut b: Vec<f64> = gc.iter().map(|g| -g).collect();
            for d in 0..dim {
                let v = hcc.get(d, d);
                a.add(d, d, mu * v + 1e-12 * (1.0 + v));
            }
            let mut pinv = vec![[[0.0f64; 3]; 3]; n_points];
            let mut ok = true;
            for n in 0..n_points {
                let mut h = hpp[n];
                for d in 0..3 {
                    h[d][d] += mu * hpp[n][d][d] + 1e-12;
                }
                let Some(p) = inv3(&h) else {
                    ok = false;
                    break;
                };
                pinv[n] = p;
                let pg = mat_vec(&p, &gp[n]);
                let members = &order[start[n]..start[n + 1]];
                for &v1 in members {
                    let w1 = &w_blocks[v1];
                    // W1 P, one row per camera column of mark v1.
                    let mut w1p = [[0.0f64; 3]; 7];
                    for c in 0..n_cols[v1] {
                        w1p[c] = [
                            w1[c][0] * p[0][0] + w1[c][1] * p[1][0] + w1[c][2] * p[2][0],
                            w1[c][0] * p[0][1] + w1[c][1] * p[1][1] + w1[c][2] * p[2][1],
                            w1[c][0] * p[0][2] + w1[c][1] * p[1][2] + w1[c][2] * p[2][2],
                        ];
                        b[cam_cols[v1][c]] +=
                            w1[c][0] * pg[0] + w1[c][1] * pg[1] + w1[c][2] * pg[2];
                    }
                    for &v2 in members {
                        let w2 = &w_blocks[v2];
                        for c1 in 0..n_cols[v1] {
                            let row = cam_cols[v1][c1];
                            for c2i in 0..n_cols[v2] {
                                let col = cam_cols[v2][c2i];
                                // The Cholesky solve reads the lower triangle only.
                                if col > row {
                                    continue;
                                }
                                let s = w1p[c1][0] * w2[c2i][0]
                                    + w1p[c1][1] * w2[c2i][1]
                                    + w1p[c1][2] * w2[c2i][2];
                                a.add(row, col, -s);
                            }
                        }
                    }
                }
            }
            if !ok || !a.cholesky_solve(&mut b) {
                mu *= 10.0;
                continue;
            }
            let mut cand = state.clone();
            for f in 0..n_views {
                let w = [b[6 * f], b[6 * f + 1], b[6 * f + 2]];
                cand.rotations[f] = mat_mul(&rodrigues(&w), &state.rotations[f]);
                for k in 0..3 {
                    cand.translations[f][k] += b[6 * f + 3 + k];
                }
                if problem.focal_free[f] {
                    cand.focal[f] *= b[focal_index].exp();
                }
            }
            for n in 0..n_points {
                let mut rhs = gp[n];
                for &v in &order[start[n]..start[n + 1]] {
                    for c in 0..n_cols[v] {
                        let dc = b[cam_cols[v][c]];
                        for (j, x) in rhs.iter_mut().enumerate() {
                            *x += w_blocks[v][c][j] * dc;
                        }
                    }
                }
                let d = mat_vec(&pinv[n], &rhs);
                for k in 0..3 {
                    cand.points[n][k] -= d[k];
                }
            }
            if let Some(c) = robust_cost(problem, &cand, c2) {
                if c <= current {
                    accepted = Some((cand, c));
                    break;
                }
            }
            mu *= 6.0;
        }
        let Some((cand, c)) = accepted else { break };
        iterations += 1;
        let decrease = current - c;
        *state = cand;
        current = c;
        mu = (mu / 4.0).max(1e-9);
        if decrease <= options.tolerance * (current + decrease) {
            converged = true;
            break;
        }
    }
    Ok(BundleReport {
        iterations,
        cost: current,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Five cameras around a cloud of points, 0.5 m away, 1000 px focal.
    fn scene(seed: &mut u64) -> (Vec<Mark>, Vec<[f64; 2]>, BundleState) {
        let points: Vec<V3> = (0..14)
            .map(|_| [0.08 * lcg(seed), 0.08 * lcg(seed), 0.06 * lcg(seed)])
            .collect();
        let mut st = BundleState {
            rotations: vec![],
            translations: vec![],
            points,
            focal: vec![1000.0; 5],
        };
        for k in 0..5 {
            let yaw = (k as f64 - 2.0) * 0.5;
            let r = rodrigues(&[0.1 * lcg(seed), yaw, 0.05 * lcg(seed)]);
            st.rotations.push(r);
            st.translations
                .push([0.01 * lcg(seed), 0.01 * lcg(seed), 0.5]);
        }
        let mut marks = vec![];
        let mut uv = vec![];
        let pp = [[500.0, 500.0]; 5];
        for f in 0..5 {
            for n in 0..14 {
                if (f + n) % 5 == 0 {
                    continue;
                }
                marks.push(Mark {
                    view: f as u32,
                    point: n as u32,
                });
                let y = mat_vec(&st.rotations[f], &st.points[n]);
                let t = st.translations[f];
                let z = y[2] + t[2];
                uv.push([
                    1000.0 * (y[0] + t[0]) / z + pp[f][0],
                    1000.0 * (y[1] + t[1]) / z + pp[f][1],
                ]);
            }
        }
        (marks, uv, st)
    }

    fn reprojection_rms(p: &BundleProblem<'_>, s: &BundleState) -> f64 {
        let mut total = 0.0;
        for i in 0..p.marks.len() {
            let (r, _) = project(p, s, i).unwrap();
            total += r[0] * r[0] + r[1] * r[1];
        }
        (total / p.marks.len() as f64).sqrt()
    }

    #[test]
    fn converges_to_exact_solution_from_a_perturbed_start() {
        let mut seed = 3;
        let (marks, uv, truth) = scene(&mut seed);
        let pp = [[500.0, 500.0]; 5];
        let free = [false; 5];
        let problem = BundleProblem {
            marks: &marks,
            uv: &uv,
            principal: &pp,
            focal_free: &free,
        };
        let mut st = truth.clone();
        for p in &mut st.points {
            for x in p.iter_mut() {
                *x += 0.004 * lcg(&mut seed);
            }
        }
        for t in &mut st.translations {
            t[0] += 0.005;
        }
        let before = reprojection_rms(&problem, &st);
        let report = bundle_adjust(&problem, &mut st, &BundleOptions::default()).unwrap();
        let after = reprojection_rms(&problem, &st);
        assert!(before > 1.0, "{before}");
        assert!(after < 1e-5, "rms {after} after {report:?}");
    }

    #[test]
    fn estimates_a_shared_unknown_focal() {
        let mut seed = 11;
        let (marks, uv, truth) = scene(&mut seed);
        let pp = [[500.0, 500.0]; 5];
        let free = [true; 5];
        let problem = BundleProblem {
            marks: &marks,
            uv: &uv,
            principal: &pp,
            focal_free: &free,
        };
        let mut st = truth.clone();
        st.focal = vec![900.0; 5];
        let options = BundleOptions {
            max_iterations: 200,
            tolerance: 1e-14,
            ..BundleOptions::default()
        };
        bundle_adjust(&problem, &mut st, &options).unwrap();
        assert!(reprojection_rms(&problem, &st) < 1e-4);
        assert!((st.focal[0] - 1000.0).abs() < 0.5, "focal {}", st.focal[0]);
    }

    #[test]
    fn one_outlier_does_not_drag_the_rest() {
        let mut seed = 5;
        let (marks, mut uv, truth) = scene(&mut seed);
        uv[7][0] += 40.0;
        let pp = [[500.0, 500.0]; 5];
        let free = [false; 5];
        let problem = BundleProblem {
            marks: &marks,
            uv: &uv,
            principal: &pp,
            focal_free: &free,
        };
        let mut st = truth.clone();
        let options = BundleOptions {
            cauchy_scale: 1.0,
            ..BundleOptions::default()
        };
        bundle_adjust(&problem, &mut st, &options).unwrap();
        let (r, _) = project(&problem, &st, 7).unwrap();
        assert!(
            r[0].abs() > 35.0,
            "the outlier's residual stays visible: {r:?}"
        );
        let mut others = 0.0f64;
        for i in (0..marks.len()).filter(|&i| i != 7) {
            let (r, _) = project(&problem, &st, i).unwrap();
            others = others.max(r[0].hypot(r[1]));
        }
        assert!(others < 1.0, "largest other residual {others}");
    }

    #[test]
    fn invalid_input_is_an_error() {
        let mut seed = 1;
        let (marks, uv, mut st) = scene(&mut seed);
        let pp = [[500.0, 500.0]; 4];
        let free = [false; 5];
        let problem = BundleProblem {
            marks: &marks,
            uv: &uv,
            principal: &pp,
            focal_free: &free,
        };
        assert!(matches!(
            bundle_adjust(&problem, &mut st, &BundleOptions::default()),
            Err(ReconError::LengthMismatch {
                what: "principal",
                ..
            })
        ));
        let pp = [[500.0, 500.0]; 5];
        let problem = BundleProblem {
            principal: &pp,
            ..problem
        };
        st.focal[2] = -1.0;
        assert!(matches!(
            bundle_adjust(&problem, &mut st, &BundleOptions::default()),
            Err(ReconError::NotPositive { what: "focal" })
        ));
    }
}
