//! Two-band blending of the photos' colours over the texels (the texture step).
//!
//! Fine detail takes each texel's own weights; the low band (what a Gaussian of
//! `sigma` cells on a coarse grid keeps) takes the weights low-passed alike, so steps
//! in exposure and shading between photos spread over a wide band while detail stays
//! sharp (Burt & Adelson's multi-band blend with two bands).

use rayon::prelude::*;

use crate::RenderError;

/// One photo's share of the texels.
#[derive(Debug, Clone, Copy)]
pub struct ViewColours<'a> {
    /// Linear colour per texel (anything where the photo does not see it).
    pub colour: &'a [[f32; 3]],
    /// Blend weight per texel (the weights of all photos sum to 1 where any sees it).
    pub weight: &'a [f32],
    /// Whether the photo sees each texel.
    pub seen: &'a [bool],
}

/// Separable Gaussian blur of a `size`×`size` grid, edges repeated: a pass along the
/// rows, then one along the columns.
fn blur(grid: &mut [f64], size: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let mut tmp = vec![0.0; grid.len()];
    blur_pass(grid, &mut tmp, size, &kernel, (size, 1));
    blur_pass(&tmp, grid, size, &kernel, (1, size));
}

/// One 1-D pass of [`blur`]: sample i of line l is at `l * strides.0 + i * strides.1`.
fn blur_pass(src: &[f64], dst: &mut [f64], size: usize, kernel: &[f64], strides: (usize, usize)) {
    let radius = (kernel.len() / 2) as i64;
    let last = size as i64 - 1;
    for line in 0..size {
        for i in 0..size {
            let mut acc = 0.0;
            for (j, k) in kernel.iter().enumerate() {
                let ii = (i as i64 + j as i64 - radius).clamp(0, last) as usize;
                acc += k * src[line * strides.0 + ii * strides.1];
            }
            dst[line * strides.0 + i * strides.1] = acc;
        }
    }
}

/// The two-band blend of `views` at every texel; `cells[i]` is texel i's cell of the
/// `size`×`size` coarse grid.
///
/// # Errors
/// [`RenderError`] when the arrays disagree in length or a cell is out of range.
pub fn blend_two_band(
    views: &[ViewColours<'_>],
    cells: &[u32],
    size: usize,
    sigma: f64,
) -> Result<Vec<[f32; 3]>, RenderError> {
    let n = cells.len();
    for v in views {
        for (what, len) in [
            ("colour", v.colour.len()),
            ("weight", v.weight.len()),
            ("seen", v.seen.len()),
        ] {
            if len != n {
                return Err(RenderError::LengthMismatch {
                    what,
                    expected: n,
                    actual: len,
                });
            }
        }
    }
    let count = size * size;
    if let Some(&bad) = cells.iter().find(|&&c| c as usize >= count) {
        return Err(RenderError::BadSettings(format!(
            "cell {bad} is outside the {size}x{size} grid"
        )));
    }
    let mut coverage = vec![0.0f64; count];
    for &c in cells {
        coverage[c as usize] += 1.0;
    }
    blur(&mut coverage, size, sigma);
    // Per photo, on the coarse grid: its low band (colour where it sees, blurred) and
    // its low-passed weight.
    let lows: Vec<(Vec<[f32; 3]>, Vec<f64>)> = views
        .par_iter()
        .map(|v| {
            let mut sums = [vec![0.0f64; count], vec![0.0; count], vec![0.0; count]];
            let mut seen = vec![0.0f64; count];
            let mut weight = vec![0.0f64; count];
            for (i, &cell) in cells.iter().enumerate() {
                let c = cell as usize;
                weight[c] += f64::from(v.weight[i]);
                if v.seen[i] {
                    seen[c] += 1.0;
                    for (s, x) in sums.iter_mut().zip(v.colour[i]) {
                        s[c] += f64::from(x);
                    }
                }
            }
            for grid in sums.iter_mut().chain([&mut seen, &mut weight]) {
                blur(grid, size, sigma);
            }
            let low: Vec<[f32; 3]> = (0..count)
                .map(|c| {
                    let m = seen[c].max(1e-9);
                    [
                        (sums[0][c] / m) as f32,
                        (sums[1][c] / m) as f32,
                        (sums[2][c] / m) as f32,
                    ]
                })
                .collect();
            let w: Vec<f64> = (0..count)
                .map(|c| weight[c] / coverage[c].max(1e-9))
                .collect();
            (low, w)
        })
        .collect();
    let blended: Vec<[f32; 3]> = (0..count)
        .map(|c| {
            let mut acc = [0.0f64; 3];
            let mut norm = 0.0;
            for (low, w) in &lows {
                norm += w[c];
                for (a, x) in acc.iter_mut().zip(low[c]) {
                    *a += w[c] * f64::from(x);
                }
            }
            let norm = norm.max(1e-9);
            acc.map(|a| (a / norm) as f32)
        })
        .collect();
    let mut out = vec![[0.0f32; 3]; n];
    out.par_chunks_mut(4096)
        .enumerate()
        .for_each(|(chunk, texels)| {
            for (j, o) in texels.iter_mut().enumerate() {
                let i = chunk * 4096 + j;
                let c = cells[i] as usize;
                let mut value = blended[c];
                for (v, (low, _)) in views.iter().zip(&lows) {
                    let w = v.weight[i];
                    if w != 0.0 {
                        for k in 0..3 {
                            value[k] += w * (v.colour[i][k] - low[c][k]);
                        }
                    }
                }
                *o = value;
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_photo_keeps_its_colours() {
        let colour: Vec<[f32; 3]> = (0..64).map(|i| [i as f32 / 64.0, 0.5, 0.2]).collect();
        let weight = vec![1.0f32; 64];
        let seen = vec![true; 64];
        let cells: Vec<u32> = (0..64).map(|i| i / 4).collect();
        let view = ViewColours {
            colour: &colour,
            weight: &weight,
            seen: &seen,
        };
        let out = blend_two_band(&[view], &cells, 4, 1.0).unwrap();
        for (o, c) in out.iter().zip(&colour) {
            for k in 0..3 {
                assert!((o[k] - c[k]).abs() < 1e-5, "{o:?} {c:?}");
            }
        }
    }

    #[test]
    fn an_exposure_step_between_two_photos_is_spread_out() {
        // Texels 0..32 from photo A (grey 0.4), 32..64 from photo B (grey 0.6): the
        // blend crosses over gradually instead of in one step.
        let n = 64;
        let a = vec![[0.4f32; 3]; n];
        let b = vec![[0.6f32; 3]; n];
        let wa: Vec<f32> = (0..n).map(|i| if i < 32 { 1.0 } else { 0.0 }).collect();
        let wb: Vec<f32> = wa.iter().map(|w| 1.0 - w).collect();
        let seen = vec![true; n];
        let cells: Vec<u32> = (0..n as u32).map(|i| i / 8).collect();
        let views = [
            ViewColours {
                colour: &a,
                weight: &wa,
                seen: &seen,
            },
            ViewColours {
                colour: &b,
                weight: &wb,
                seen: &seen,
            },
        ];
        let out = blend_two_band(&views, &cells, 8, 1.0).unwrap();
        let step = (out[32][0] - out[31][0]).abs();
        assert!(step < 0.08, "step {step}");
        assert!(out[0][0] < out[31][0] && out[32][0] < out[63][0]);
        let bad = blend_two_band(&views, &cells[..10], 8, 1.0);
        assert!(bad.is_err());
    }
}
