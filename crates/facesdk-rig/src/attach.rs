//! Attachment of geometry nodes to control triangles (paper §2.3, steps 2 and 3).

use std::collections::BinaryHeap;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::mesh::control_normals_welded;
use crate::spatial::Bvh;
use crate::RigError;

/// How every geometry node rides on the control mesh.
///
/// Node k sits at `P + d n_P` where `P = α A + β B + γ C` is a point of control
/// triangle `triangle[k]` = (A, B, C), `weights[k]` = (α, β, γ) with α + β + γ = 1 and
/// each in [0, 1], `n_P = α n_A + β n_B + γ n_C` the interpolated control normal (not
/// normalized, exactly as the deformation uses it) and `d = distance[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Attachment {
    /// Control triangle of each node.
    pub triangle: Vec<u32>,
    /// Barycentric weights (α, β, γ) of each node's attachment point.
    pub weights: Vec<[f32; 3]>,
    /// Signed distance d along the interpolated normal.
    pub distance: Vec<f32>,
    /// Whether the node had no exact solution and got the fallback.
    pub fallback: Vec<bool>,
    /// Number of control nodes the attachment was made for.
    pub control_nodes: usize,
    /// Pairs of control nodes that are one node of the uncut surface (see
    /// [`crate::control_normals_welded`]); deformation welds their normals the same way.
    pub welds: Vec<[u32; 2]>,
}

impl Attachment {
    /// Nodes that no control triangle's normal field reaches exactly.
    #[must_use]
    pub fn fallback_count(&self) -> usize {
        self.fallback.iter().filter(|&&f| f).count()
    }

    /// A borrowed view, as [`crate::deform`] takes it.
    #[must_use]
    pub fn view(&self) -> AttachmentRef<'_> {
        AttachmentRef {
            triangle: &self.triangle,
            weights: &self.weights,
            distance: &self.distance,
            control_nodes: self.control_nodes,
            welds: &self.welds,
        }
    }
}

/// An attachment held elsewhere (numpy arrays, a store): what deformation needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttachmentRef<'a> {
    /// Control triangle of each node.
    pub triangle: &'a [u32],
    /// Barycentric weights (α, β, γ) of each node.
    pub weights: &'a [[f32; 3]],
    /// Signed distance along the interpolated normal.
    pub distance: &'a [f32],
    /// Number of control nodes the attachment was made for.
    pub control_nodes: usize,
    /// Pairs of control nodes whose normals are welded (see [`Attachment::welds`]).
    pub welds: &'a [[u32; 2]],
}

/// An exact attachment whose |d| exceeds this many times the distance to the nearest
/// triangle is rejected for the fallback (see [`attach`]).
const FAR_FACTOR: f64 = 4.0;

/// An exact attachment within this fraction of the nearest triangle's size of the
/// surface is never rejected as far (see `FAR_FACTOR`).
const TOUCH: f64 = 1e-3;

/// Slack on the barycentric weights when accepting a solution, before clamping.
const WEIGHT_SLACK: f64 = 1e-6;

/// A node that no triangle holds within [`WEIGHT_SLACK`] but one does within this much
/// (a node at the mouth's cut just beyond the edge of its side's triangles, up to 0.8 %
/// of their weights in a built model and a grid step more once its position is
/// quantized: 1.5 % at the 1.8 mm control spacing there) attaches there exactly, its
/// weights as solved (down to −`NEAR_SLACK`), rather than falling back.
const NEAR_SLACK: f64 = 3e-2;

/// Whether an exact solution at distance `d` along its normal is the node's own surface,
/// the nearest triangle (`size` its longest edge) being `nearest` away: not beyond
/// `FAR_FACTOR` times that, or within `TOUCH` of the triangle's size.
fn near_enough(d: f64, nearest: f64, size: f64) -> bool {
    d.abs() <= FAR_FACTOR * nearest + TOUCH * size + f64::EPSILON
}

/// One attachment candidate.
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    triangle: u32,
    weights: [f64; 3],
    d: f64,
}

/// Real roots of c3 d³ + c2 d² + c1 d + c0, polished by Newton steps.
fn cubic_roots(c: [f64; 4]) -> ([f64; 3], usize) {
    let [c0, c1, c2, c3] = c;
    let scale = c0.abs().max(c1.abs()).max(c2.abs()).max(c3.abs());
    let mut roots = [0.0; 3];
    let mut n = 0;
    if scale == 0.0 || !scale.is_finite() {
        return (roots, 0);
    }
    let (c0, c1, c2, c3) = (c0 / scale, c1 / scale, c2 / scale, c3 / scale);
    if c3.abs() < 1e-12 {
        if c2.abs() < 1e-12 {
            if c1.abs() > 1e-14 {
                roots[0] = -c0 / c1;
                n = 1;
            }
        } else {
            let disc = c1 * c1 - 4.0 * c2 * c0;
            if disc >= 0.0 {
                // The numerically stable pair of quadratic roots.
                let s = disc.sqrt();
                let sign = if c1 >= 0.0 { 1.0 } else { -1.0 };
                let q = -0.5 * (c1 + sign * s);
                if q != 0.0 {
                    roots[0] = q / c2;
                    roots[1] = c0 / q;
                    n = 2;
                } else {
                    roots[0] = 0.0;
                    n = 1;
                }
            }
        }
    } else {
        let (a, b, cc) = (c2 / c3, c1 / c3, c0 / c3);
        let p = b - a * a / 3.0;
        let q = 2.0 * a * a * a / 27.0 - a * b / 3.0 + cc;
        let disc = 0.25 * q * q + p * p * p / 27.0;
        let shift = -a / 3.0;
        if disc > 0.0 {
            let s = disc.sqrt();
            roots[0] = (-0.5 * q + s).cbrt() + (-0.5 * q - s).cbrt() + shift;
            n = 1;
        } else {
            let r = (-p / 3.0).max(0.0).sqrt();
            let arg = if r > 0.0 {
                (-0.5 * q / (r * r * r)).clamp(-1.0, 1.0)
            } else {
                0.0
            };
            // cos(φ/3 − 2πk/3) for k = 0, 1, 2 from one sine and cosine of φ/3.
            let (s3, c3) = (arg.acos() / 3.0).sin_cos();
            let half_root3 = 0.5 * 3f64.sqrt();
            roots = [c3, -0.5 * c3 + half_root3 * s3, -0.5 * c3 - half_root3 * s3]
                .map(|c| 2.0 * r * c + shift);
            n = 3;
        }
    }
    for root in roots.iter_mut().take(n) {
        for _ in 0..2 {
            let x = *root;
            let f = ((c3 * x + c2) * x + c1) * x + c0;
            let df = (3.0 * c3 * x + 2.0 * c2) * x + c1;
            if df == 0.0 {
                break;
            }
            *root = x - f / df;
        }
    }
    (roots, n)
}

fn det(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    a.dot(b.cross(c))
}

/// Every exact attachment of `q` to triangle (a, b, c) with node normals (na, nb, nc):
/// the roots d of det[A_d − C_d, B_d − C_d, Q − C_d] = 0 (a cubic, since each column
/// is linear in d) whose barycentric weights lie in [0, 1]; the smallest |d| wins. Also
/// whether they do only within [`NEAR_SLACK`] (the weights are then as solved).
fn solve_triangle(
    q: DVec3,
    corners: [DVec3; 3],
    normals: [DVec3; 3],
) -> Option<([f64; 3], f64, bool)> {
    let [a, b, c] = corners;
    let [na, nb, nc] = normals;
    let (u0, u1) = (a - c, na - nc);
    let (v0, v1) = (b - c, nb - nc);
    let (w0, w1) = (q - c, -nc);
    let coeffs = [
        det(u0, v0, w0),
        det(u1, v0, w0) + det(u0, v1, w0) + det(u0, v0, w1),
        det(u1, v1, w0) + det(u1, v0, w1) + det(u0, v1, w1),
        det(u1, v1, w1),
    ];
    let (roots, n) = cubic_roots(coeffs);
    let mut best: Option<([f64; 3], f64, bool)> = None;
    for &d in roots.iter().take(n) {
        let e1 = u0 + u1 * d;
        let e2 = v0 + v1 * d;
        let w = w0 + w1 * d;
        let (g11, g12, g22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let det2 = g11 * g22 - g12 * g12;
        if det2 <= 1e-24 * g11.max(g22).powi(2) {
            continue;
        }
        let (r1, r2) = (e1.dot(w), e2.dot(w));
        let alpha = (g22 * r1 - g12 * r2) / det2;
        let beta = (g11 * r2 - g12 * r1) / det2;
        let gamma = 1.0 - alpha - beta;
        let within = |slack: f64| {
            let ok = |x: f64| (-slack..=1.0 + slack).contains(&x);
            ok(alpha) && ok(beta) && ok(gamma)
        };
        if !within(NEAR_SLACK) {
            continue;
        }
        let near = !within(WEIGHT_SLACK);
        // A root inside the triangle beats one just beyond it; then the smallest |d|.
        if best.is_none_or(|(_, bd, bn)| (near, d.abs()) < (bn, bd.abs())) {
            best = Some(if near {
                ([alpha, beta, gamma], d, true)
            } else {
                let (alpha, beta) = (alpha.clamp(0.0, 1.0), beta.clamp(0.0, 1.0));
                let gamma = (1.0 - alpha - beta).max(0.0);
                let sum = alpha + beta + gamma;
                ([alpha / sum, beta / sum, gamma / sum], d, false)
            });
        }
    }
    best
}

/// The fallback for a node no triangle's normal field reaches: the closest point P of
/// the closest triangle and d = (Q − P)·n_P / |n_P|², so that `P + d n_P` is the
/// projection of Q on the normal line at P.
fn closest_point_fallback(
    q: DVec3,
    corners: [DVec3; 3],
    normals: [DVec3; 3],
) -> ([f64; 3], f64, f64) {
    let [a, b, c] = corners;
    let (ab, ac, ap) = (b - a, c - a, q - a);
    // Closest point on a triangle (Ericson, Real-Time Collision Detection, 5.1.5).
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    let w = if d1 <= 0.0 && d2 <= 0.0 {
        [1.0, 0.0, 0.0]
    } else {
        let bp = q - b;
        let (d3, d4) = (ab.dot(bp), ac.dot(bp));
        let cp = q - c;
        let (d5, d6) = (ab.dot(cp), ac.dot(cp));
        let vc = d1 * d4 - d3 * d2;
        let vb = d5 * d2 - d1 * d6;
        let va = d3 * d6 - d5 * d4;
        if d3 >= 0.0 && d4 <= d3 {
            [0.0, 1.0, 0.0]
        } else if d6 >= 0.0 && d5 <= d6 {
            [0.0, 0.0, 1.0]
        } else if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            let v = d1 / (d1 - d3);
            [1.0 - v, v, 0.0]
        } else if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            let v = d2 / (d2 - d6);
            [1.0 - v, 0.0, v]
        } else if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let v = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            [0.0, 1.0 - v, v]
        } else {
            let denom = 1.0 / (va + vb + vc);
            let (v, wgt) = (vb * denom, vc * denom);
            [1.0 - v - wgt, v, wgt]
        }
    };
    let p = a * w[0] + b * w[1] + c * w[2];
    let n = normals[0] * w[0] + normals[1] * w[1] + normals[2] * w[2];
    let n2 = n.length_squared().max(1e-300);
    let d = (q - p).dot(n) / n2;
    (w, d, (q - p).length())
}

/// Indices of `points` sorted along a Z-order (Morton) curve over their bounding box.
fn morton_order(points: &[Vec3]) -> Vec<u32> {
    let (lo, hi) = points.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let extent = (hi - lo).max(Vec3::splat(1e-12));
    let spread = |v: u32| {
        // Spread the low 10 bits so there are two zero bits between each.
        let mut x = u64::from(v & 0x3ff);
        x = (x | (x << 16)) & 0x0300_00ff;
        x = (x | (x << 8)) & 0x0300_f00f;
        x = (x | (x << 4)) & 0x030c_30c3;
        (x | (x << 2)) & 0x0924_9249
    };
    let mut keyed: Vec<(u64, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = ((*p - lo) / extent * 1023.0).clamp(Vec3::ZERO, Vec3::splat(1023.0));
            let key = spread(q.x as u32) | (spread(q.y as u32) << 1) | (spread(q.z as u32) << 2);
            (key, i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Attaches every geometry node to a triangle of the control mesh (paper §2.3).
///
/// For node Q it finds a control triangle ABC and weights α, β, γ ∈ [0, 1] summing to
/// 1 such that Q − P is parallel to `n_P = α n_A + β n_B + γ n_C` at
/// `P = α A + β B + γ C`, solving the cubic in d exactly per candidate triangle. When
/// several triangles qualify, the one with the smallest |d| wins. Candidates come from
/// a bounding-volume hierarchy over the triangles, nearer boxes first, starting from
/// the triangle of the previous node; boxes and triangles farther than the best |d| so
/// far are skipped, since no triangle there can hold a smaller one (|Q − P| ≤ |d|
/// because |n_P| ≤ 1), so attaching costs about L·log K.
///
/// A node that no triangle holds but one holds within 3 % of its weights (see
/// `NEAR_SLACK`) attaches to that one exactly. A node that no triangle's normal field
/// reaches gets the closest point of the closest triangle and the projection on that
/// point's normal (see `fallback`).
///
/// # Errors
/// [`RigError`] for an invalid control mesh or a non-finite geometry node.
pub fn attach(
    geometry: &[Vec3],
    control: &[Vec3],
    faces: &[[u32; 3]],
) -> Result<Attachment, RigError> {
    attach_sided(geometry, control, faces, None, &[])
}

/// Which side of a cut in the control mesh each geometry node and control triangle is
/// on (the mouth: 1 the upper lip, 2 the lower lip, 0 neither): a node of side s ≠ 0
/// attaches only to triangles of side 0 or s, so the two lips ride on their own
/// triangles and part when those move apart.
#[derive(Debug, Clone, Copy)]
pub struct Sides<'a> {
    /// Side of every geometry node.
    pub nodes: &'a [u8],
    /// Side of every control triangle.
    pub triangles: &'a [u8],
}

/// [`attach`] to a control mesh cut along some edges: each node restricted to the
/// triangles of its side (see [`Sides`]), and the normals of the cut's node pairs
/// `welds` welded (see [`crate::control_normals_welded`]).
///
/// # Errors
/// As [`attach`], and [`RigError::LengthMismatch`] when the sides do not have one
/// entry per node and per triangle.
pub fn attach_sided(
    geometry: &[Vec3],
    control: &[Vec3],
    faces: &[[u32; 3]],
    sides: Option<Sides<'_>>,
    welds: &[[u32; 2]],
) -> Result<Attachment, RigError> {
    if let Some(s) = sides {
        for (what, expected, actual) in [
            ("node sides", geometry.len(), s.nodes.len()),
            ("triangle sides", faces.len(), s.triangles.len()),
        ] {
            if expected != actual {
                return Err(RigError::LengthMismatch {
                    what,
                    expected,
                    actual,
                });
            }
        }
    }
    let side_of_node = |i: u32| sides.map_or(0, |s| s.nodes[i as usize]);
    let allowed = |node_side: u8, t: u32| {
        node_side == 0
            || sides.is_none_or(|s| {
                let ts = s.triangles[t as usize];
                ts == 0 || ts == node_side
            })
    };
    let normals = control_normals_welded(control, faces, welds)?;
    if let Some(node) = geometry.iter().position(|v| !v.is_finite()) {
        return Err(RigError::NonFiniteNode { node });
    }
    let corners: Vec<[DVec3; 3]> = faces
        .iter()
        .map(|f| f.map(|i| control[i as usize].as_dvec3()))
        .collect();
    let corner_normals: Vec<[DVec3; 3]> = faces
        .iter()
        .map(|f| f.map(|i| normals[i as usize].as_dvec3()))
        .collect();
    let bvh = Bvh::new(&corners);
    // Nodes in Morton order, so that each worker takes nodes that lie together: the
    // previous node's triangle is then a good first guess, and the memory it reads is
    // warm.
    let order = morton_order(geometry);
    let solved_in_order: Vec<(Candidate, bool)> = order
        .par_iter()
        .map(|&i| (geometry[i as usize], side_of_node(i)))
        .map_init(
            || (None::<u32>, BinaryHeap::new()),
            |(previous, queue), (node, side)| {
                let q = node.as_dvec3();
                let mut best: Option<Candidate> = None;
                // The best solution just beyond a triangle's edges (see `NEAR_SLACK`),
                // taken only when no triangle holds the node.
                let mut near_best: Option<Candidate> = None;
                let mut limit = f64::INFINITY;
                // Neighbouring nodes mostly ride on the same triangle: trying the last
                // node's first gives a tight bound on |d| before the search starts.
                if let Some(t) = previous.filter(|&t| allowed(side, t)) {
                    let t_us = t as usize;
                    if let Some((weights, d, false)) =
                        solve_triangle(q, corners[t_us], corner_normals[t_us])
                    {
                        best = Some(Candidate {
                            triangle: t,
                            weights,
                            d,
                        });
                        limit = d.abs();
                    }
                }
                // Without an exact solution the search visits every triangle and keeps
                // the closest point for the fallback.
                let mut closest = (f64::INFINITY, Candidate::default());
                bvh.search(q, &mut limit, queue, |t, limit| {
                    if !allowed(side, t) {
                        return;
                    }
                    let t_us = t as usize;
                    let (weights, d, dist) =
                        closest_point_fallback(q, corners[t_us], corner_normals[t_us]);
                    if dist < closest.0 {
                        closest = (
                            dist,
                            Candidate {
                                triangle: t,
                                weights,
                                d,
                            },
                        );
                    }
                    // |d| ≥ |Q − P| ≥ the distance to the triangle, as |n_P| ≤ 1.
                    if best.is_some() && (dist > *limit || Some(t) == best.map(|b| b.triangle)) {
                        return;
                    }
                    match solve_triangle(q, corners[t_us], corner_normals[t_us]) {
                        Some((weights, d, false)) if best.is_none_or(|b| d.abs() < b.d.abs()) => {
                            best = Some(Candidate {
                                triangle: t,
                                weights,
                                d,
                            });
                            *limit = d.abs();
                        }
                        Some((weights, d, true))
                            if near_best.is_none_or(|b| d.abs() < b.d.abs()) =>
                        {
                            near_best = Some(Candidate {
                                triangle: t,
                                weights,
                                d,
                            });
                        }
                        _ => {}
                    }
                });
                // An exact solution far beyond the nearest triangle is the normal line of
                // some distant part of the mesh passing through the node (the back of
                // the head seen through the lips): the nearest triangle's closest point
                // is the attachment that follows the node's own surface.
                // A node on the control surface itself (a control node's own skin vertex,
                // a few ULPs or a quantization step off) may get an exact solution a
                // little off the surface where the normal field tilts: anything within
                // `TOUCH` of the nearest triangle's size is its own surface too.
                let size = corners
                    .get(closest.1.triangle as usize)
                    .map_or(0.0, |&[a, b, c]| {
                        (b - a).length().max((c - b).length()).max((a - c).length())
                    });
                let close = |cand: &Candidate| near_enough(cand.d, closest.0, size);
                match best.filter(close).or(near_best.filter(close)) {
                    Some(c) => {
                        *previous = Some(c.triangle);
                        (c, false)
                    }
                    None => (closest.1, true),
                }
            },
        )
        .collect();
    let mut solved = vec![(Candidate::default(), false); geometry.len()];
    for (&i, s) in order.iter().zip(solved_in_order) {
        solved[i as usize] = s;
    }
    Ok(Attachment {
        triangle: solved.iter().map(|(c, _)| c.triangle).collect(),
        weights: solved
            .iter()
            .map(|(c, _)| c.weights.map(|w| w as f32))
            .collect(),
        distance: solved.iter().map(|(c, _)| c.d as f32).collect(),
        fallback: solved.iter().map(|&(_, f)| f).collect(),
        control_nodes: control.len(),
        welds: welds.to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots_are_found() {
        // (d - 1)(d + 2)(d - 0.5) = d³ + 0.5 d² - 2.5 d + 1
        let (r, n) = cubic_roots([1.0, -2.5, 0.5, 1.0]);
        assert_eq!(n, 3);
        let mut got: Vec<f64> = r[..n].to_vec();
        got.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip([-2.0, 0.5, 1.0]) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        // Linear and quadratic degenerate cases.
        let (r, n) = cubic_roots([2.0, -4.0, 0.0, 0.0]);
        assert_eq!((n, r[0]), (1, 0.5));
        let (r, n) = cubic_roots([-4.0, 0.0, 1.0, 0.0]);
        assert_eq!(n, 2);
        assert!((r[0].abs() - 2.0).abs() < 1e-12 && (r[1].abs() - 2.0).abs() < 1e-12);
        // One real root.
        let (r, n) = cubic_roots([-1.0, 0.0, 0.0, 1.0]);
        assert_eq!(n, 1);
        assert!((r[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_node_on_the_surface_is_never_too_far_from_it() {
        // A control node's own skin vertex a quantization step off the surface, its
        // exact solution 0.1 µm out where the normal field tilts: its own surface.
        assert!(near_enough(1e-7, 1e-9, 1e-3));
        assert!(!near_enough(1e-7, 1e-9, 1e-5));
        // The normal line of a distant part of the mesh through the node: far.
        assert!(!near_enough(0.05, 1e-3, 2e-3));
        assert!(near_enough(3e-3, 1e-3, 2e-3));
    }

    #[test]
    fn a_node_above_a_flat_triangle_attaches_straight_down() {
        let control = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let faces = [[0, 1, 2]];
        let q = Vec3::new(0.25, 0.25, 0.3);
        let att = attach(&[q], &control, &faces).unwrap();
        assert_eq!(att.fallback_count(), 0);
        let w = att.weights[0];
        assert!(
            (w[1] - 0.25).abs() < 1e-6 && (w[2] - 0.25).abs() < 1e-6,
            "{w:?}"
        );
        assert!((att.distance[0] - 0.3).abs() < 1e-6);
    }

    #[test]
    fn a_node_outside_every_prism_falls_back() {
        let control = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let faces = [[0, 1, 2]];
        let att = attach(&[Vec3::new(3.0, 3.0, 0.1)], &control, &faces).unwrap();
        assert_eq!(att.fallback_count(), 1);
        let w = att.weights[0];
        assert!(
            (w[1] - 0.5).abs() < 1e-6 && (w[2] - 0.5).abs() < 1e-6,
            "{w:?}"
        );
    }

    #[test]
    fn a_node_of_one_side_skips_the_other_sides_triangles() {
        // Two stacked triangles; the node is nearer the upper one but belongs below.
        let control = [
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(0.0, 1.0, 1.0),
        ];
        let faces = [[0, 1, 2], [3, 4, 5]];
        let q = Vec3::new(0.25, 0.25, 0.8);
        let free = attach(&[q], &control, &faces).unwrap();
        assert_eq!(free.triangle[0], 1);
        let sides = Sides {
            nodes: &[2],
            triangles: &[2, 1],
        };
        let held = attach_sided(&[q], &control, &faces, Some(sides), &[]).unwrap();
        assert_eq!(held.triangle[0], 0);
        assert!((held.distance[0] - 0.8).abs() < 1e-6);
        let bad = Sides {
            nodes: &[2, 2],
            triangles: &[2, 1],
        };
        assert!(matches!(
            attach_sided(&[q], &control, &faces, Some(bad), &[]),
            Err(RigError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn a_node_a_hair_beyond_its_sides_edge_attaches_exactly() {
        // Two triangles side by side across the edge x = 0, one per side of a cut.
        let control = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(-1.0, 0.5, 0.0),
            Vec3::new(1.0, 0.5, 0.0),
        ];
        let faces = [[0, 1, 2], [1, 0, 3]];
        let sides = Sides {
            nodes: &[1, 1, 1],
            triangles: &[1, 2],
        };
        // Side 1's nodes: 0.4 % and 2.5 % of its triangle's width beyond the edge, and 5 %.
        let nodes = [
            Vec3::new(0.004, 0.5, 0.2),
            Vec3::new(0.025, 0.5, 0.2),
            Vec3::new(0.05, 0.5, 0.2),
        ];
        let att = attach_sided(&nodes, &control, &faces, Some(sides), &[]).unwrap();
        assert_eq!(att.triangle, vec![0, 0, 0]);
        assert_eq!(att.fallback, vec![false, false, true]);
        for (k, low) in [(0, -0.01), (1, -0.03)] {
            let w = att.weights[k];
            assert!(w[2] < 0.0 && w[2] > low, "{w:?}");
        }
        let back = crate::deform(&att.view(), &control, &faces, None).unwrap();
        for k in 0..2 {
            assert!((back[k] - nodes[k]).length() < 1e-6, "{:?}", back[k]);
        }
    }

    #[test]
    fn bad_nodes_are_errors() {
        let control = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let err = attach(&[Vec3::new(f32::NAN, 0.0, 0.0)], &control, &[[0, 1, 2]]).unwrap_err();
        assert_eq!(err, RigError::NonFiniteNode { node: 0 });
    }
}
