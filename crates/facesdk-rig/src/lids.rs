//! A shut eye without folds at its corners.
//!
//! A shutting lid turns each control node near the eye along its own meridian of the
//! eyeball by an angle (the lids' field, evaluated by the Python package). At the
//! eye's corners the opening narrows to nothing within a few millimetres, so the
//! angles change faster than the control mesh is fine, and some triangles there turn
//! over. [`untangle_lids`] changes the angles as little as it must, and lets nodes off
//! the eyeball stand a little farther off it, so that every triangle keeps facing the
//! way it faced: a smooth penalty on each triangle whose normal would turn past a bound
//! or whose area would shrink below a fraction of its own, minimized by L-BFGS.

use glam::DVec3;

use crate::RigError;

/// The control nodes near one eye, in millimetres from the eyeball's centre.
#[derive(Debug, Clone, Copy)]
pub struct LidNodes<'a> {
    /// Each node's position.
    pub rel: &'a [[f64; 3]],
    /// `k × rel`, with `k` the unit axis the node's meridian turns about.
    pub cross: &'a [[f64; 3]],
    /// `(k · rel) k`.
    pub along: &'a [[f64; 3]],
    /// Whether the node lies inside the eyeball (the hidden skin that joins the lids):
    /// it turns but never stands off the eyeball.
    pub on_ball: &'a [bool],
}

/// How [`untangle_lids`] weighs what it changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Untangling {
    /// A triangle's area along its own first normal must stay above this fraction of
    /// its first area.
    pub min_area: f64,
    /// The cosine of the largest turn of a triangle's normal.
    pub min_cos: f64,
    /// The weight of the triangles' penalty against the nodes' changes.
    pub stiffness: f64,
    /// The cost of a squared millimetre of standing off, against a squared degree of
    /// turn (both times the node's weight).
    pub lift_cost: f64,
    /// The farthest a node may stand off (mm).
    pub max_lift: f64,
    /// At most this many L-BFGS iterations.
    pub iterations: usize,
}

/// What [`untangle_lids`] found: each node's turn (degrees) and standing off (mm).
#[derive(Debug, Clone, PartialEq)]
pub struct Untangled {
    /// Each node's turn along its meridian (degrees; positive moves it down).
    pub turns: Vec<f64>,
    /// How much farther each node stands off the eyeball's centre than its turn puts
    /// it (mm, zero on the eyeball).
    pub lifts: Vec<f64>,
    /// How many triangles still turn past the bound or shrink below the fraction.
    pub short: usize,
    /// How many still turn over (past 90 degrees).
    pub folded: usize,
}

const RAD: f64 = std::f64::consts::PI / 180.0;
/// The penalty on a standing off outside `[0, max_lift]`.
const BOUND_STIFFNESS: f64 = 1e6;

fn v(a: &[f64; 3]) -> DVec3 {
    DVec3::from_array(*a)
}

/// A node turned by `turn` degrees and standing `lift` mm farther off: its position,
/// the position's derivative by the turn (per degree) and by the lift.
fn placed(
    rel: DVec3,
    cross: DVec3,
    along: DVec3,
    rho: f64,
    ball: bool,
    turn: f64,
    lift: f64,
) -> [DVec3; 3] {
    let (sin, cos) = (turn * RAD).sin_cos();
    let m = rel * cos + cross * sin + along * (1.0 - cos);
    let dm = (-rel * sin + cross * cos + along * sin) * RAD;
    // A turning lid stands out from the eyeball by 2ρ(1 − cos(θ/2)) (see the Python
    // package's lid field), which keeps a morph's straight line outside it.
    let (total, dlift) = if ball {
        (0.0, 0.0)
    } else {
        let cos_half = ((1.0 + cos) / 2.0).max(0.0).sqrt();
        let sin_half = ((1.0 - cos) / 2.0).max(0.0).sqrt();
        (
            2.0 * rho * (1.0 - cos_half) + lift,
            rho * sin_half * turn.signum() * RAD,
        )
    };
    let scale = 1.0 + total / rho;
    let u = m / rho;
    [m * scale, dm * scale + u * dlift, u]
}

/// Limited-memory BFGS with a backtracking line search, minimizing `f` (which writes
/// its gradient) from `x`.
fn lbfgs(x: &mut [f64], iterations: usize, mut f: impl FnMut(&[f64], &mut [f64]) -> f64) {
    const MEMORY: usize = 8;
    let n = x.len();
    if n == 0 {
        return;
    }
    let mut g = vec![0.0; n];
    let mut fx = f(x, &mut g);
    let mut s_mem: Vec<Vec<f64>> = Vec::new();
    let mut y_mem: Vec<Vec<f64>> = Vec::new();
    let mut x_new = vec![0.0; n];
    let mut g_new = vec![0.0; n];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    for _ in 0..iterations {
        // The two-loop recursion: d = −H g.
        let mut d: Vec<f64> = g.iter().map(|x| -x).collect();
        let mut alphas = Vec::with_capacity(s_mem.len());
        for (s, y) in s_mem.iter().zip(&y_mem).rev() {
            let a = dot(s, &d) / dot(y, s);
            d.iter_mut().zip(y).for_each(|(di, yi)| *di -= a * yi);
            alphas.push(a);
        }
        let scale = match (s_mem.last(), y_mem.last()) {
            (Some(s), Some(y)) => dot(s, y) / dot(y, y),
            _ => 1.0 / g.iter().fold(0.0_f64, |m, x| m.max(x.abs())).max(1e-12),
        };
        d.iter_mut().for_each(|di| *di *= scale);
        for ((s, y), a) in s_mem.iter().zip(&y_mem).zip(alphas.iter().rev()) {
            let b = dot(y, &d) / dot(y, s);
            d.iter_mut().zip(s).for_each(|(di, si)| *di += (a - b) * si);
        }
        let mut slope = dot(&g, &d);
        if slope >= 0.0 || slope.is_nan() {
            // Not a descent direction: start the memory again from steepest descent.
            s_mem.clear();
            y_mem.clear();
            let m = g.iter().fold(0.0_f64, |m, x| m.max(x.abs())).max(1e-12);
            d = g.iter().map(|x| -x / m).collect();
            slope = dot(&g, &d);
            if slope >= 0.0 || slope.is_nan() {
                return;
            }
        }
        let mut step = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            x_new
                .iter_mut()
                .zip(x.iter())
                .zip(&d)
                .for_each(|((xn, xi), di)| *xn = xi + step * di);
            let f_new = f(&x_new, &mut g_new);
            if f_new <= fx + 1e-4 * step * slope {
                accepted = Some(f_new);
                break;
            }
            step *= 0.5;
        }
        let Some(f_new) = accepted else { return };
        let s: Vec<f64> = x_new.iter().zip(x.iter()).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = g_new.iter().zip(&g).map(|(a, b)| a - b).collect();
        x.copy_from_slice(&x_new);
        g.copy_from_slice(&g_new);
        let done = fx - f_new <= 1e-12 * fx.abs().max(1.0);
        fx = f_new;
        if dot(&s, &y) > 1e-12 {
            if s_mem.len() == MEMORY {
                s_mem.remove(0);
                y_mem.remove(0);
            }
            s_mem.push(s);
            y_mem.push(y);
        }
        if done {
            return;
        }
    }
}

/// The turns `turns` (degrees, one per node) of a shutting eye's control nodes changed
/// as little as they must be, and the nodes off the eyeball standing off it as little
/// as they must, so that no triangle of `faces` turns its normal past
/// `settings.min_cos` or shrinks below `settings.min_area` of its area. Only the nodes
/// with a positive `weights` entry change, each at that cost per squared degree.
///
/// # Errors
/// [`RigError`] when the arrays differ in length, a triangle names a missing node or a
/// value is not finite.
pub fn untangle_lids(
    nodes: &LidNodes<'_>,
    faces: &[[u32; 3]],
    turns: &[f64],
    weights: &[f64],
    settings: &Untangling,
) -> Result<Untangled, RigError> {
    let n = nodes.rel.len();
    for (what, len) in [
        ("cross", nodes.cross.len()),
        ("along", nodes.along.len()),
        ("on_ball", nodes.on_ball.len()),
        ("turns", turns.len()),
        ("weights", weights.len()),
    ] {
        if len != n {
            return Err(RigError::LengthMismatch {
                what,
                expected: n,
                actual: len,
            });
        }
    }
    facesdk_mesh::check_triangles(faces, n)?;

    let finite = |i: usize| {
        nodes.rel[i]
            .iter()
            .chain(&nodes.cross[i])
            .chain(&nodes.along[i])
            .all(|x| x.is_finite())
            && turns[i].is_finite()
            && weights[i].is_finite()
    };
    if let Some(node) = (0..n).find(|&i| !finite(i)) {
        return Err(RigError::NonFiniteNode { node });
    }
    let rel: Vec<DVec3> = nodes.rel.iter().map(v).collect();
    let cross: Vec<DVec3> = nodes.cross.iter().map(v).collect();
    let along: Vec<DVec3> = nodes.along.iter().map(v).collect();
    let rho: Vec<f64> = rel.iter().map(|r| r.length().max(1e-9)).collect();
    // Each triangle's first normal and area; a degenerate one has nothing to keep.
    let mut tris = Vec::with_capacity(faces.len());
    for f in faces {
        let [a, b, c] = f.map(|i| rel[i as usize]);
        let nrm = (b - a).cross(c - a);
        let area = nrm.length();
        if area > 1e-12 {
            tris.push((f.map(|i| i as usize), nrm / area, area));
        }
    }
    // The variables: a turn for every free node, a lift for every free node off the
    // eyeball, each scaled by the square root of its cost, so that the changes' cost is
    // the plain sum of squares and no variable is much stiffer than another.
    let free: Vec<usize> = (0..n).filter(|&i| weights[i] > 0.0).collect();
    let lifted: Vec<usize> = free
        .iter()
        .copied()
        .filter(|&i| !nodes.on_ball[i])
        .collect();
    let k = free.len();
    let turn_scale: Vec<f64> = free.iter().map(|&i| weights[i].sqrt()).collect();
    let lift_scale: Vec<f64> = lifted
        .iter()
        .map(|&i| (settings.lift_cost * weights[i]).sqrt())
        .collect();
    let mut x = vec![0.0; k + lifted.len()];
    let s = *settings;
    let mut turn = turns.to_vec();
    let mut lift = vec![0.0; n];
    let mut p = vec![DVec3::ZERO; n];
    let mut dp = vec![DVec3::ZERO; n];
    let mut u = vec![DVec3::ZERO; n];
    let node_at = |i: usize, turn: f64, lift: f64| {
        placed(
            rel[i],
            cross[i],
            along[i],
            rho[i],
            nodes.on_ball[i],
            turn,
            lift,
        )
    };
    for i in 0..n {
        [p[i], dp[i], u[i]] = node_at(i, turn[i], 0.0);
    }
    let mut g_turn = vec![0.0; n];
    let mut g_lift = vec![0.0; n];
    let cost = |x: &[f64], grad: &mut [f64]| -> f64 {
        for (j, &i) in free.iter().enumerate() {
            turn[i] = turns[i] + x[j] / turn_scale[j];
        }
        for (j, &i) in lifted.iter().enumerate() {
            lift[i] = x[k + j] / lift_scale[j];
        }
        for &i in &free {
            [p[i], dp[i], u[i]] = node_at(i, turn[i], lift[i]);
        }
        for &i in &free {
            g_turn[i] = 0.0;
            g_lift[i] = 0.0;
        }
        let mut value: f64 = x.iter().map(|y| y * y).sum();
        for (f, n0, a0) in &tris {
            let [i, j, l] = *f;
            let (a, b) = (p[j] - p[i], p[l] - p[i]);
            let nrm = a.cross(b);
            let on = n0.dot(nrm);
            let short_area = (s.min_area * a0 - on).max(0.0) / a0;
            let len = nrm.length().max(1e-12);
            let short_turn = (s.min_cos * len - on).max(0.0) / a0;
            if short_area <= 0.0 && short_turn <= 0.0 {
                continue;
            }
            let stiffness = s.stiffness;
            value += stiffness * (short_area * short_area + short_turn * short_turn);
            // The gradient by the triangle's normal vector, then by its corners.
            let w_area = -2.0 * stiffness * short_area / a0;
            let w_turn = -2.0 * stiffness * short_turn / a0;
            let by_normal = *n0 * (w_area + w_turn) - nrm * (w_turn * s.min_cos / len);
            let gj = b.cross(by_normal);
            let gl = by_normal.cross(a);
            let gi = -gj - gl;
            for (node, gv) in [(i, gi), (j, gj), (l, gl)] {
                g_turn[node] += gv.dot(dp[node]);
                g_lift[node] += gv.dot(u[node]);
            }
        }
        for (j, &i) in free.iter().enumerate() {
            grad[j] = 2.0 * x[j] + g_turn[i] / turn_scale[j];
        }
        for (j, &i) in lifted.iter().enumerate() {
            let l = lift[i];
            let over = l.min(0.0) + (l - s.max_lift).max(0.0);
            value += BOUND_STIFFNESS * over * over;
            grad[k + j] =
                2.0 * x[k + j] + (2.0 * BOUND_STIFFNESS * over + g_lift[i]) / lift_scale[j];
        }
        value
    };
    lbfgs(&mut x, s.iterations, cost);
    let mut turn = turns.to_vec();
    let mut lift = vec![0.0; n];
    for (j, &i) in free.iter().enumerate() {
        turn[i] = turns[i] + x[j] / turn_scale[j];
    }
    for (j, &i) in lifted.iter().enumerate() {
        lift[i] = (x[k + j] / lift_scale[j]).clamp(0.0, s.max_lift);
    }
    let (mut short, mut folded) = (0, 0);
    let at: Vec<DVec3> = (0..n).map(|i| node_at(i, turn[i], lift[i])[0]).collect();
    for (f, n0, a0) in &tris {
        let [i, j, l] = *f;
        let nrm = (at[j] - at[i]).cross(at[l] - at[i]);
        let on = n0.dot(nrm);
        if on < 0.0 {
            folded += 1;
        }
        if on < s.min_cos * nrm.length() || on < s.min_area * a0 {
            short += 1;
        }
    }
    Ok(Untangled {
        turns: turn,
        lifts: lift,
        short,
        folded,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Positions, cross and along vectors, triangles and turns of a test strip.
    type Strip = (
        Vec<[f64; 3]>,
        Vec<[f64; 3]>,
        Vec<[f64; 3]>,
        Vec<[u32; 3]>,
        Vec<f64>,
    );

    /// A strip of nodes on a 12 mm eyeball in front of it, turned about the x axis.
    fn strip(turns: impl Fn(f64, f64) -> f64) -> Strip {
        let (mut rel, mut cross, mut along, mut turn) = (vec![], vec![], vec![], vec![]);
        let k = DVec3::X;
        for row in 0..6 {
            for col in 0..6 {
                let (az, el) = (
                    (col as f64 - 2.5) * 4.0 * RAD,
                    (row as f64 - 2.5) * 4.0 * RAD,
                );
                let r = 13.0 * DVec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
                rel.push(r.to_array());
                cross.push(k.cross(r).to_array());
                along.push((k * k.dot(r)).to_array());
                turn.push(turns(row as f64, col as f64));
            }
        }
        let mut faces = vec![];
        for row in 0..5u32 {
            for col in 0..5u32 {
                let a = row * 6 + col;
                faces.push([a, a + 1, a + 7]);
                faces.push([a, a + 7, a + 6]);
            }
        }
        (rel, cross, along, faces, turn)
    }

    const SETTINGS: Untangling = Untangling {
        min_area: 0.05,
        min_cos: 0.26,
        stiffness: 1e5,
        lift_cost: 25.0,
        max_lift: 1.5,
        iterations: 2000,
    };

    fn count_folds(
        rel: &[[f64; 3]],
        cross: &[[f64; 3]],
        along: &[[f64; 3]],
        faces: &[[u32; 3]],
        turns: &[f64],
        lifts: &[f64],
    ) -> usize {
        let at: Vec<DVec3> = (0..rel.len())
            .map(|i| {
                let r = v(&rel[i]);
                placed(
                    r,
                    v(&cross[i]),
                    v(&along[i]),
                    r.length(),
                    false,
                    turns[i],
                    lifts[i],
                )[0]
            })
            .collect();
        faces
            .iter()
            .filter(|f| {
                let [a, b, c] = f.map(|i| v(&rel[i as usize]));
                let [p, q, s] = f.map(|i| at[i as usize]);
                (b - a).cross(c - a).dot((q - p).cross(s - p)) < 0.0
            })
            .count()
    }

    #[test]
    fn a_row_that_overtakes_the_one_below_is_untangled() {
        // Row 3 turns down 14 degrees, the rows beside it 2: it passes row 2 (4 degrees
        // below it) and folds both strips of triangles between them over.
        let (rel, cross, along, faces, turns) = strip(|row, _| if row == 3.0 { 14.0 } else { 2.0 });
        let ball = vec![false; rel.len()];
        let lifts = vec![0.0; rel.len()];
        assert!(count_folds(&rel, &cross, &along, &faces, &turns, &lifts) >= 10);
        let nodes = LidNodes {
            rel: &rel,
            cross: &cross,
            along: &along,
            on_ball: &ball,
        };
        let weights = vec![1.0; rel.len()];
        let out = untangle_lids(&nodes, &faces, &turns, &weights, &SETTINGS).unwrap();
        assert_eq!(out.folded, 0);
        assert_eq!(
            count_folds(&rel, &cross, &along, &faces, &out.turns, &out.lifts),
            0
        );
        // Row 3 still turns farther than its neighbours: the change is no more than
        // the fold needs.
        let mean = |row: usize| (0..6).map(|c| out.turns[row * 6 + c]).sum::<f64>() / 6.0;
        assert!(mean(3) > mean(1) && mean(3) > mean(5), "{:?}", out.turns);
        assert!(out
            .lifts
            .iter()
            .all(|&l| (0.0..=SETTINGS.max_lift).contains(&l)));
    }

    #[test]
    fn turns_that_fold_nothing_are_left_as_they_are() {
        let (rel, cross, along, faces, turns) = strip(|row, col| 10.0 + row + 0.5 * col);
        let ball = vec![false; rel.len()];
        let nodes = LidNodes {
            rel: &rel,
            cross: &cross,
            along: &along,
            on_ball: &ball,
        };
        let out = untangle_lids(&nodes, &faces, &turns, &vec![1.0; rel.len()], &SETTINGS).unwrap();
        assert_eq!((out.folded, out.short), (0, 0));
        assert!(out
            .turns
            .iter()
            .zip(&turns)
            .all(|(a, b)| (a - b).abs() < 1e-9));
        assert!(out.lifts.iter().all(|&l| l.abs() < 1e-9));
    }

    #[test]
    fn fixed_nodes_keep_their_turn_and_bad_input_is_an_error() {
        let (rel, cross, along, faces, turns) = strip(|row, _| if row == 3.0 { 14.0 } else { 2.0 });
        let ball = vec![false; rel.len()];
        let nodes = LidNodes {
            rel: &rel,
            cross: &cross,
            along: &along,
            on_ball: &ball,
        };
        let mut weights = vec![1.0; rel.len()];
        weights[..12].iter_mut().for_each(|w| *w = 0.0);
        let out = untangle_lids(&nodes, &faces, &turns, &weights, &SETTINGS).unwrap();
        assert!(out.turns[..12].iter().zip(&turns).all(|(a, b)| a == b));
        assert!(matches!(
            untangle_lids(&nodes, &faces, &turns[1..], &weights, &SETTINGS),
            Err(RigError::LengthMismatch { what: "turns", .. })
        ));
        let mut bad = faces.clone();
        bad[0][0] = 99;
        assert!(matches!(
            untangle_lids(&nodes, &bad, &turns, &weights, &SETTINGS),
            Err(RigError::TriangleIndex(_))
        ));
        let mut nan = turns.clone();
        nan[5] = f64::NAN;
        assert!(matches!(
            untangle_lids(&nodes, &faces, &nan, &weights, &SETTINGS),
            Err(RigError::NonFiniteNode { node: 5 })
        ));
    }
}
