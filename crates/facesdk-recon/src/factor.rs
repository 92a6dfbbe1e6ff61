//! Orthographic factorization with missing marks (paper §2.1, step 1).

use crate::dense::{inv3, Square};
use crate::{all_finite, check_marks, Mark, ReconError};

/// An affine (orthographic) model of every photo: `q ≈ M S + t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Affine {
    /// Per photo, the two rows of its 2×3 motion matrix.
    pub m: Vec<[[f64; 3]; 2]>,
    /// Per photo, the image of the shape's origin.
    pub t: Vec<[f64; 2]>,
    /// Per point, its 3-D position (defined up to an affine transform).
    pub s: Vec<[f64; 3]>,
}

/// How a factorization ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FactorReport {
    /// Gauss–Newton steps taken.
    pub iterations: usize,
    /// Final sum of squared residuals.
    pub cost: f64,
}

fn cost(q: &[[f64; 2]], marks: &[Mark], st: &Affine) -> f64 {
    let mut c = 0.0;
    for (mark, qv) in marks.iter().zip(q) {
        let (f, n) = (mark.view as usize, mark.point as usize);
        let s = &st.s[n];
        for k in 0..2 {
            let m = &st.m[f][k];
            let e = m[0] * s[0] + m[1] * s[1] + m[2] * s[2] + st.t[f][k] - qv[k];
            c += e * e;
        }
    }
    c
}

/// Marks grouped by point: `order[start[n]..start[n + 1]]` are the marks of point n.
pub(crate) fn group_by_point(marks: &[Mark], n_points: usize) -> (Vec<usize>, Vec<usize>) {
    let mut start = vec![0usize; n_points + 1];
    for m in marks {
        start[m.point as usize + 1] += 1;
    }
    for n in 0..n_points {
        start[n + 1] += start[n];
    }
    let mut fill = start.clone();
    let mut order = vec![0usize; marks.len()];
    for (i, m) in marks.iter().enumerate() {
        let slot = &mut fill[m.point as usize];
        order[*slot] = i;
        *slot += 1;
    }
    (start, order)
}

/// Fits `q ≈ M S + t` over the visible marks by Levenberg–Marquardt, starting from
/// `state` and overwriting it.
///
/// The unknowns are every photo's motion rows and translation (4 numbers per image
/// row) and every point (3 numbers), all at once; the translation is estimated with the
/// motion, never taken from the centroid of the visible marks. The points are
/// eliminated (Schur complement) and the 8F row unknowns solved by Cholesky. The
/// factorization is unique only up to an affine transform; the damping keeps the
/// solve well posed and leaves that freedom where the start put it.
///
/// # Errors
/// [`ReconError`] when the arrays disagree in length, an index is out of range or a
/// number is not finite.
pub fn factorize(
    q: &[[f64; 2]],
    marks: &[Mark],
    state: &mut Affine,
    max_iterations: usize,
    tolerance: f64,
) -> Result<FactorReport, ReconError> {
    let (n_views, n_points) = (state.m.len(), state.s.len());
    check_marks(marks, q.len(), n_views, n_points)?;
    if state.t.len() != n_views {
        return Err(ReconError::LengthMismatch {
            what: "translations",
            expected: n_views,
            actual: state.t.len(),
        });
    }
    if !all_finite(q.iter().flatten()) {
        return Err(ReconError::NonFinite {
            what: "measurements",
        });
    }
    if !all_finite(state.m.iter().flatten().flatten())
        || !all_finite(state.t.iter().flatten())
        || !all_finite(state.s.iter().flatten())
    {
        return Err(ReconError::NonFinite {
            what: "starting factorization",
        });
    }
    let (start, order) = group_by_point(marks, n_points);
    let n_rows = 2 * n_views;
    let dim = 4 * n_rows;
    let mut current = cost(q, marks, state);
    let mut mu = 1e-3;
    let mut iterations = 0;
    for _ in 0..max_iterations {
        // Normal equations. Row block r = 2f + k holds (M_fk, t_fk); its Jacobian for
        // a mark of point n is j = [S_n, 1]; the point's Jacobian is M_fk.
        let mut hcc = vec![[[0.0f64; 4]; 4]; n_rows];
        let mut gc = vec![[0.0f64; 4]; n_rows];
        let mut hpp = vec![[[0.0f64; 3]; 3]; n_points];
        let mut gp = vec![[0.0f64; 3]; n_points];
        for (mark, qv) in marks.iter().zip(q) {
            let (f, n) = (mark.view as usize, mark.point as usize);
            let s = state.s[n];
            let j = [s[0], s[1], s[2], 1.0];
            for k in 0..2 {
                let m = state.m[f][k];
                let e = m[0] * s[0] + m[1] * s[1] + m[2] * s[2] + state.t[f][k] - qv[k];
                let r = 2 * f + k;
                for a in 0..4 {
                    gc[r][a] += e * j[a];
                    for b in 0..4 {
                        hcc[r][a][b] += j[a] * j[b];
                    }
                }
                for a in 0..3 {
                    gp[n][a] += e * m[a];
                    for b in 0..3 {
                        hpp[n][a][b] += m[a] * m[b];
                    }
                }
            }
        }
        let mut accepted = None;
        for _ in 0..12 {
            let mut a = Square::zeros(dim);
            let mut b = vec![0.0; dim];
            for r in 0..n_rows {
                for i in 0..4 {
                    for k in 0..4 {
                        a.add(4 * r + i, 4 * r + k, hcc[r][i][k]);
                    }
                    a.add(4 * r + i, 4 * r + i, mu * hcc[r][i][i] + 1e-12);
                    b[4 * r + i] = -gc[r][i];
                }
            }
            let mut pinv = vec![[[0.0f64; 3]; 3]; n_points];
            let mut ok = true;
            for n in 0..n_points {
                let mut h = hpp[n];
                for d in 0..3 {
                    h[d][d] += mu * hpp[n][d][d] + 1e-12;
                }
                match inv3(&h) {
                    Some(p) => pinv[n] = p,
                    None => {
                        ok = false;
                        break;
                    }
                }
                let s = state.s[n];
                let j = [s[0], s[1], s[2], 1.0];
                let jj: [[f64; 4]; 4] =
                    std::array::from_fn(|i| std::array::from_fn(|k| j[i] * j[k]));
                let p = &pinv[n];
                let pg = crate::dense::mat_vec(p, &gp[n]);
                let members = &order[start[n]..start[n + 1]];
                for &v1 in members {
                    let f1 = marks[v1].view as usize;
                    for k1 in 0..2 {
                        let m1 = state.m[f1][k1];
                        let pm1 = crate::dense::mat_vec(p, &m1);
                        let r1 = 2 * f1 + k1;
                        let scale_b = m1[0] * pg[0] + m1[1] * pg[1] + m1[2] * pg[2];
                        for i in 0..4 {
                            b[4 * r1 + i] += j[i] * scale_b;
                        }
                        for &v2 in members {
                            let f2 = marks[v2].view as usize;
                            for k2 in 0..2 {
                                let r2 = 2 * f2 + k2;
                                // The Cholesky solve reads the lower triangle only.
                                if r2 > r1 {
                                    continue;
                                }
                                let m2 = state.m[f2][k2];
                                let c = pm1[0] * m2[0] + pm1[1] * m2[1] + pm1[2] * m2[2];
                                for (i, jj_row) in jj.iter().enumerate() {
                                    let start = (4 * r1 + i) * dim + 4 * r2;
                                    for (cell, &x) in a.a[start..start + 4].iter_mut().zip(jj_row) {
                                        *cell -= c * x;
                                    }
                                }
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
                for k in 0..2 {
                    let r = 2 * f + k;
                    for i in 0..3 {
                        cand.m[f][k][i] += b[4 * r + i];
                    }
                    cand.t[f][k] += b[4 * r + 3];
                }
            }
            for n in 0..n_points {
                let s = state.s[n];
                let j = [s[0], s[1], s[2], 1.0];
                let mut rhs = gp[n];
                for &v in &order[start[n]..start[n + 1]] {
                    let f = marks[v].view as usize;
                    for k in 0..2 {
                        let r = 2 * f + k;
                        let jd: f64 = (0..4).map(|i| j[i] * b[4 * r + i]).sum();
                        for (i, x) in rhs.iter_mut().enumerate() {
                            *x += state.m[f][k][i] * jd;
                        }
                    }
                }
                let d = crate::dense::mat_vec(&pinv[n], &rhs);
                for i in 0..3 {
                    cand.s[n][i] -= d[i];
                }
            }
            let c = cost(q, marks, &cand);
            if c.is_finite() && c <= current {
                accepted = Some((cand, c));
                break;
            }
            mu *= 8.0;
        }
        let Some((cand, c)) = accepted else { break };
        iterations += 1;
        let decrease = current - c;
        *state = cand;
        current = c;
        mu = (mu / 5.0).max(1e-10);
        if decrease <= tolerance * (current + decrease) || current < 1e-30 {
            break;
        }
    }
    Ok(FactorReport {
        iterations,
        cost: current,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random sequence in [-1, 1).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn recovers_an_exact_affine_model_with_missing_marks() {
        let mut seed = 7;
        let (nv, np) = (5, 14);
        let truth = Affine {
            m: (0..nv)
                .map(|_| [[0.0; 3]; 2].map(|r: [f64; 3]| r.map(|_| lcg(&mut seed))))
                .collect(),
            t: (0..nv).map(|_| [lcg(&mut seed), lcg(&mut seed)]).collect(),
            s: (0..np)
                .map(|_| [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)])
                .collect(),
        };
        let mut marks = Vec::new();
        let mut q = Vec::new();
        for f in 0..nv {
            for n in 0..np {
                if (f * 3 + n) % 4 == 0 {
                    continue; // a quarter of the marks are missing
                }
                marks.push(Mark {
                    view: f as u32,
                    point: n as u32,
                });
                let s = truth.s[n];
                let row = |k: usize| {
                    let m = truth.m[f][k];
                    m[0] * s[0] + m[1] * s[1] + m[2] * s[2] + truth.t[f][k]
                };
                q.push([row(0), row(1)]);
            }
        }
        // Start from a perturbed model.
        let mut start = truth.clone();
        for s in &mut start.s {
            for x in s.iter_mut() {
                *x += 0.3 * lcg(&mut seed);
            }
        }
        for t in &mut start.t {
            t[0] += 0.5;
        }
        let report = factorize(&q, &marks, &mut start, 100, 1e-15).unwrap();
        assert!(report.cost < 1e-16, "cost {}", report.cost);
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut st = Affine {
            m: vec![[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]],
            t: vec![[0.0, 0.0]],
            s: vec![[0.0; 3]; 2],
        };
        let marks = [Mark { view: 0, point: 5 }];
        assert!(matches!(
            factorize(&[[0.0, 0.0]], &marks, &mut st, 5, 1e-9),
            Err(ReconError::IndexOutOfRange { what: "point", .. })
        ));
        let marks = [Mark { view: 0, point: 1 }];
        assert!(matches!(
            factorize(&[[f64::NAN, 0.0]], &marks, &mut st, 5, 1e-9),
            Err(ReconError::NonFinite { .. })
        ));
        assert!(matches!(
            factorize(&[], &marks, &mut st, 5, 1e-9),
            Err(ReconError::LengthMismatch { .. })
        ));
    }
}
