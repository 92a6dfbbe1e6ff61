//! A triangle and vertex order for a primitive that draws fast and compresses small.

/// A new order of a primitive's triangles and vertices.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Order {
    /// The triangles, reordered for the GPU's vertex cache (meshoptimizer's
    /// `optimizeVertexCache`) and renumbered for the new vertex order.
    pub triangles: Vec<[u32; 3]>,
    /// For each vertex of the new order, the old vertex it is: vertices in the order
    /// the triangles first use them (as meshoptimizer's `optimizeVertexFetchRemap`
    /// does), unused ones dropped.
    pub vertices: Vec<u32>,
    /// For each triangle of the new order, the old triangle it is.
    pub triangle_order: Vec<u32>,
}

/// The order of [`Order`] for `triangles` over `vertex_count` vertices.
///
/// Neighbouring triangles and vertices come next to each other, so the index codec of
/// `EXT_meshopt_compression` spends a byte or two per triangle, and its vertex codec
/// sees small differences between consecutive vertices (in morph targets too).
///
/// # Errors
/// [`facesdk_mesh::TriangleIndexError`] when a triangle names a missing vertex.
pub fn optimize_order(
    triangles: &[[u32; 3]],
    vertex_count: usize,
) -> Result<Order, facesdk_mesh::TriangleIndexError> {
    facesdk_mesh::check_triangles(triangles, vertex_count)?;
    let flat: Vec<u32> = triangles.iter().flatten().copied().collect();
    let cached = meshopt::optimize_vertex_cache(&flat, vertex_count);
    // The same triangles come back (corners in the same cyclic order); find each one's
    // old index by its corners, rotated to start at the smallest.
    let key = |t: [u32; 3]| {
        let k = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
        [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
    };
    let mut old_of: std::collections::HashMap<[u32; 3], Vec<u32>> =
        std::collections::HashMap::with_capacity(triangles.len());
    for (i, &t) in triangles.iter().enumerate().rev() {
        old_of.entry(key(t)).or_default().push(i as u32);
    }
    let mut triangle_order = Vec::with_capacity(triangles.len());
    for t in cached.chunks_exact(3) {
        match old_of.get_mut(&key([t[0], t[1], t[2]])).and_then(Vec::pop) {
            Some(index) => triangle_order.push(index),
            // meshoptimizer returned a triangle it was not given: keep the given order.
            None => {
                return Ok(renumbered(
                    triangles,
                    (0..triangles.len() as u32).collect(),
                    vertex_count,
                ))
            }
        }
    }
    if triangle_order.len() != triangles.len() {
        return Ok(renumbered(
            triangles,
            (0..triangles.len() as u32).collect(),
            vertex_count,
        ));
    }
    Ok(renumbered(triangles, triangle_order, vertex_count))
}

/// The triangles in `triangle_order`, vertices renumbered in order of first use.
fn renumbered(triangles: &[[u32; 3]], triangle_order: Vec<u32>, vertex_count: usize) -> Order {
    let mut new_of = vec![u32::MAX; vertex_count];
    let mut vertices = Vec::with_capacity(vertex_count);
    let mut out = Vec::with_capacity(triangle_order.len());
    for &i in &triangle_order {
        out.push(triangles[i as usize].map(|v| {
            if new_of[v as usize] == u32::MAX {
                new_of[v as usize] = vertices.len() as u32;
                vertices.push(v);
            }
            new_of[v as usize]
        }));
    }
    Order {
        triangles: out,
        vertices,
        triangle_order,
    }
}

/// Rows that do not fit what [`gather_rows`] or [`moving_vertices`] was asked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RowsError {
    /// A kept vertex that the rows do not have.
    #[error("vertex {index} does not exist (the rows have {count} vertices)")]
    Index {
        /// The index.
        index: u32,
        /// Vertices per set.
        count: usize,
    },
    /// The rows (or the output) are not a whole number of sets of the given length.
    #[error("{actual} rows do not make {sets} sets of {per_set}")]
    Length {
        /// Sets asked for.
        sets: usize,
        /// Rows per set.
        per_set: usize,
        /// Rows given.
        actual: usize,
    },
}

fn check_sets(len: usize, sets: usize, per_set: usize) -> Result<(), RowsError> {
    if len != sets * per_set {
        return Err(RowsError::Length {
            sets,
            per_set,
            actual: len,
        });
    }
    Ok(())
}

/// The vertices `keep` (in that order) of every one of `sets` sets of per-vertex rows
/// (`rows` holds the sets one after another, `rows.len() / sets` vertices each), written
/// into `out` (`sets × keep.len()` long) in parallel over the sets: what a primitive's
/// morph targets hold once its vertices are reordered ([`Order::vertices`]).
///
/// # Errors
/// [`RowsError`] when a kept vertex does not exist or the lengths do not fit.
pub fn gather_rows<T: Copy + Send + Sync>(
    rows: &[T],
    sets: usize,
    keep: &[u32],
    out: &mut [T],
) -> Result<(), RowsError> {
    use rayon::prelude::*;

    if sets == 0 {
        return check_sets(rows.len() + out.len(), 0, 0);
    }
    let n = rows.len() / sets;
    check_sets(rows.len(), sets, n)?;
    check_sets(out.len(), sets, keep.len())?;
    if let Some(&index) = keep.iter().find(|&&i| i as usize >= n) {
        return Err(RowsError::Index { index, count: n });
    }
    if keep.is_empty() {
        return Ok(());
    }
    out.par_chunks_mut(keep.len())
        .zip(rows.par_chunks(n.max(1)))
        .for_each(|(o, set)| {
            for (slot, &i) in o.iter_mut().zip(keep) {
                *slot = set[i as usize];
            }
        });
    Ok(())
}

/// Per vertex, whether any of `sets` sets of deltas (one after another in `rows`)
/// moves it: a component other than zero (`-0.0` is zero).
///
/// # Errors
/// [`RowsError::Length`] when `rows` is not `sets` sets of one length.
pub fn moving_vertices(rows: &[[f32; 3]], sets: usize) -> Result<Vec<bool>, RowsError> {
    use rayon::prelude::*;

    if sets == 0 {
        check_sets(rows.len(), 0, 0)?;
        return Ok(Vec::new());
    }
    let n = rows.len() / sets;
    check_sets(rows.len(), sets, n)?;
    const CHUNK: usize = 4096;
    let mut out = vec![false; n];
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| {
        let start = c * CHUNK;
        for set in 0..sets {
            let part = &rows[set * n + start..set * n + start + o.len()];
            for (m, r) in o.iter_mut().zip(part) {
                *m |= r.iter().any(|&x| x != 0.0);
            }
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gathered_rows_follow_the_kept_vertices_in_every_set() {
        let rows: Vec<u32> = (0..12).collect(); // 3 sets of 4
        let mut out = vec![0; 6];
        gather_rows(&rows, 3, &[3, 0], &mut out).unwrap();
        assert_eq!(out, [3, 0, 7, 4, 11, 8]);
        assert_eq!(
            gather_rows(&rows, 3, &[4, 0], &mut out),
            Err(RowsError::Index { index: 4, count: 4 })
        );
        assert!(gather_rows(&rows, 5, &[0], &mut out[..5]).is_err());
        assert!(gather_rows(&rows, 3, &[0], &mut out).is_err());
        gather_rows::<u32>(&[], 0, &[1], &mut []).unwrap();
    }

    #[test]
    fn a_vertex_moves_when_any_set_moves_it() {
        let z = [0.0f32; 3];
        let rows = [
            z,
            [0.0, -0.0, 0.0],
            [0.0, 1e-30, 0.0],
            z,
            z,
            z,
            z,
            [-1.0, 0.0, 0.0],
        ];
        assert_eq!(
            moving_vertices(&rows, 2).unwrap(),
            [false, false, true, true]
        );
        assert!(moving_vertices(&rows[..7], 2).is_err());
        assert!(moving_vertices(&[], 0).unwrap().is_empty());
    }

    #[test]
    fn the_new_order_keeps_every_triangle_and_drops_unused_vertices() {
        // A 4x4 grid of vertices (two triangles per cell) and one unused vertex.
        let mut tris = Vec::new();
        for j in 0..3u32 {
            for i in 0..3u32 {
                let a = j * 4 + i;
                tris.push([a, a + 1, a + 4]);
                tris.push([a + 1, a + 5, a + 4]);
            }
        }
        let order = optimize_order(&tris, 17).unwrap();
        assert_eq!(order.vertices.len(), 16);
        assert_eq!(order.triangles.len(), tris.len());
        // The same triangles (as old vertex ids, up to rotation of their corners).
        let canon = |t: [u32; 3]| {
            let k = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
            [t[k], t[(k + 1) % 3], t[(k + 2) % 3]]
        };
        let mut got: Vec<[u32; 3]> = order
            .triangles
            .iter()
            .map(|t| canon(t.map(|v| order.vertices[v as usize])))
            .collect();
        let mut want: Vec<[u32; 3]> = tris.iter().map(|&t| canon(t)).collect();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
        // Vertices come in the order of first use.
        let mut seen = 0;
        for t in &order.triangles {
            for &v in t {
                assert!(v <= seen);
                seen = seen.max(v + 1);
            }
        }
        // Each new triangle is the old one its triangle_order names, and that is a
        // permutation.
        let mut used = vec![false; tris.len()];
        for (t, &old) in order.triangles.iter().zip(&order.triangle_order) {
            assert_eq!(
                canon(t.map(|v| order.vertices[v as usize])),
                canon(tris[old as usize])
            );
            assert!(!used[old as usize]);
            used[old as usize] = true;
        }
        // A triangle given twice keeps both copies.
        let twice = optimize_order(&[[0, 1, 2], [1, 2, 0], [2, 3, 0]], 4).unwrap();
        let mut perm = twice.triangle_order.clone();
        perm.sort_unstable();
        assert_eq!(perm, vec![0, 1, 2]);
        assert!(optimize_order(&[[0, 1, 9]], 3).is_err());
    }
}
