//! A k-d tree over points, for the nearest control triangles of a geometry node.

use glam::DVec3;

/// A static k-d tree: `order` holds point indices arranged so that each subtree is a
/// contiguous range split at its middle element.
#[derive(Debug, Clone)]
pub(crate) struct KdTree {
    points: Vec<DVec3>,
    order: Vec<u32>,
}

impl KdTree {
    pub fn new(points: Vec<DVec3>) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        build(&points, &mut order, 0);
        Self { points, order }
    }

    /// The `k` points nearest to `q`, as (squared distance, index), nearest first.
    pub fn nearest(&self, q: DVec3, k: usize, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 || self.order.is_empty() {
            return;
        }
        self.search(q, k, 0, self.order.len(), 0, out);
    }

    fn search(
        &self,
        q: DVec3,
        k: usize,
        lo: usize,
        hi: usize,
        depth: usize,
        out: &mut Vec<(f64, u32)>,
    ) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let index = self.order[mid];
        let p = self.points[index as usize];
        let d2 = (p - q).length_squared();
        if out.len() < k || d2 < out[out.len() - 1].0 {
            let at = out.partition_point(|&(e, _)| e <= d2);
            out.insert(at, (d2, index));
            out.truncate(k);
        }
        let axis = depth % 3;
        let delta = q[axis] - p[axis];
        let (near, far) = if delta < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, k, near.0, near.1, depth + 1, out);
        if out.len() < k || delta * delta < out[out.len() - 1].0 {
            self.search(q, k, far.0, far.1, depth + 1, out);
        }
    }
}

fn build(points: &[DVec3], order: &mut [u32], depth: usize) {
    if order.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis].total_cmp(&points[b as usize][axis])
    });
    let (left, right) = order.split_at_mut(mid);
    build(points, left, depth + 1);
    build(points, &mut right[1..], depth + 1);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_matches_brute_force() {
        let mut seed = 9u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let pts: Vec<DVec3> = (0..500).map(|_| DVec3::new(rnd(), rnd(), rnd())).collect();
        let tree = KdTree::new(pts.clone());
        let mut out = Vec::new();
        for _ in 0..50 {
            let q = DVec3::new(rnd(), rnd(), rnd());
            tree.nearest(q, 7, &mut out);
            let mut brute: Vec<(f64, u32)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| ((*p - q).length_squared(), i as u32))
                .collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0));
            let want: Vec<u32> = brute[..7].iter().map(|e| e.1).collect();
            let got: Vec<u32> = out.iter().map(|e| e.1).collect();
            assert_eq!(got, want);
        }
    }
}
