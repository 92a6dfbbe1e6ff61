//! A bounding-volume hierarchy over the control triangles, for the triangles nearest to
//! a geometry node.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::DVec3;

/// Triangles per leaf.
const LEAF_SIZE: usize = 4;

/// One node of the hierarchy: the box around its triangles and either a leaf range of
/// `order` (`count > 0`) or two children, the left one right after it in `nodes` and the
/// right one at `right`.
#[derive(Debug, Clone, Copy)]
struct Node {
    min: DVec3,
    max: DVec3,
    start: u32,
    count: u32,
    right: u32,
}

/// A static hierarchy of axis-aligned boxes, split at the median centroid along the
/// longest axis.
#[derive(Debug, Clone)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    /// Each triangle's own box, to skip it without looking at its corners.
    boxes: Vec<(DVec3, DVec3)>,
}

impl Bvh {
    /// The hierarchy over triangles given by their corners.
    pub fn new(triangles: &[[DVec3; 3]]) -> Self {
        let boxes: Vec<(DVec3, DVec3)> = triangles
            .iter()
            .map(|[a, b, c]| (a.min(*b).min(*c), a.max(*b).max(*c)))
            .collect();
        let centroids: Vec<DVec3> = triangles
            .iter()
            .map(|[a, b, c]| (*a + *b + *c) / 3.0)
            .collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len() / LEAF_SIZE + 1);
        if !order.is_empty() {
            build(&boxes, &centroids, &mut order, 0, &mut nodes);
        }
        Self {
            nodes,
            order,
            boxes,
        }
    }

    /// Visits the triangles nearer than `limit` to `q`, leaves in order of their
    /// boxes' distance (best first). `visit` gets each triangle and may shrink `limit`;
    /// the search ends once the nearest box left is farther than the limit, so a
    /// visitor that lowers it as it finds better candidates sees only the few triangles
    /// around `q`. With an infinite limit that never shrinks, every triangle is
    /// visited. `queue` is scratch space, reused between calls.
    pub fn search(
        &self,
        q: DVec3,
        limit: &mut f64,
        queue: &mut BinaryHeap<Reverse<(u64, u32)>>,
        mut visit: impl FnMut(u32, &mut f64),
    ) {
        queue.clear();
        let Some(root) = self.nodes.first() else {
            return;
        };
        // Squared distances are non-negative, so their bit patterns order as they do.
        queue.push(Reverse((box_distance2(q, root).to_bits(), 0)));
        while let Some(Reverse((bits, index))) = queue.pop() {
            if f64::from_bits(bits) > *limit * *limit {
                break;
            }
            let node = &self.nodes[index as usize];
            if node.count > 0 {
                let range = node.start as usize..(node.start + node.count) as usize;
                for &t in &self.order[range] {
                    let (lo, hi) = self.boxes[t as usize];
                    let gap = (lo - q).max(q - hi).max(DVec3::ZERO);
                    if gap.length_squared() <= *limit * *limit {
                        visit(t, limit);
                    }
                }
                continue;
            }
            for child in [index + 1, node.right] {
                let d2 = box_distance2(q, &self.nodes[child as usize]);
                if d2 <= *limit * *limit {
                    queue.push(Reverse((d2.to_bits(), child)));
                }
            }
        }
    }
}

fn box_distance2(q: DVec3, node: &Node) -> f64 {
    (node.min - q)
        .max(q - node.max)
        .max(DVec3::ZERO)
        .length_squared()
}

fn build(
    boxes: &[(DVec3, DVec3)],
    centroids: &[DVec3],
    order: &mut [u32],
    start: usize,
    nodes: &mut Vec<Node>,
) -> u32 {
    let (mut min, mut max) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    let (mut cmin, mut cmax) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for &t in order.iter() {
        let (lo, hi) = boxes[t as usize];
        min = min.min(lo);
        max = max.max(hi);
        cmin = cmin.min(centroids[t as usize]);
        cmax = cmax.max(centroids[t as usize]);
    }
    let index = nodes.len() as u32;
    nodes.push(Node {
        min,
        max,
        start: start as u32,
        count: order.len() as u32,
        right: 0,
    });
    if order.len() <= LEAF_SIZE {
        return index;
    }
    let extent = cmax - cmin;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
    });
    let (left, right) = order.split_at_mut(mid);
    build(boxes, centroids, left, start, nodes);
    let right_index = build(boxes, centroids, right, start + mid, nodes);
    let node = &mut nodes[index as usize];
    node.count = 0;
    node.right = right_index;
    index
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point_triangle_distance(q: DVec3, [a, b, c]: [DVec3; 3]) -> f64 {
        // Dense sampling of the triangle: enough to check the search order and pruning.
        let mut best = f64::INFINITY;
        let n = 40;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (f64::from(i) / f64::from(n), f64::from(j) / f64::from(n));
                let p = a + (b - a) * u + (c - a) * v;
                best = best.min((p - q).length());
            }
        }
        best
    }

    #[test]
    fn search_prunes_but_never_misses_the_nearest() {
        let mut seed = 9u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let triangles: Vec<[DVec3; 3]> = (0..300)
            .map(|_| {
                let c = DVec3::new(rnd(), rnd(), rnd());
                let mut corner = || c + DVec3::new(rnd(), rnd(), rnd()) * 0.05;
                [corner(), corner(), corner()]
            })
            .collect();
        let bvh = Bvh::new(&triangles);
        let mut all = 0;
        let mut queue = BinaryHeap::new();
        bvh.search(DVec3::ZERO, &mut { f64::INFINITY }, &mut queue, |_, _| {
            all += 1
        });
        assert_eq!(all, triangles.len());
        for _ in 0..30 {
            let q = DVec3::new(rnd(), rnd(), rnd());
            let want = (0..triangles.len())
                .map(|t| (point_triangle_distance(q, triangles[t]), t as u32))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|e| e.1);
            let mut best = None;
            let mut visited = 0;
            bvh.search(q, &mut { f64::INFINITY }, &mut queue, |t, limit| {
                visited += 1;
                let d = point_triangle_distance(q, triangles[t as usize]);
                if d < *limit {
                    *limit = d;
                    best = Some(t);
                }
            });
            assert_eq!(best, want);
            assert!(visited < triangles.len() / 10, "visited {visited}");
        }
    }
}
