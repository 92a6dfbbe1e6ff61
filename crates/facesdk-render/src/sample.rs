//! Texels seen by a photo: the per-texel work of the texture step (paper §2.5).
//!
//! Each texel is a point of the skin given by a triangle's corners and barycentric
//! weights. For one photo, [`sample_texels`] finds whether the photo sees the point (it
//! faces the camera, lies inside the frame, is not inside an eyeball and passes a depth
//! test against a depth map of what the camera saw), how squarely (a weight from the
//! viewing angle) and its colour there (bilinear, in linear light).

use glam::Vec3;
use rayon::prelude::*;

use crate::colour;
use crate::{Camera, RenderError};

/// A depth map of what a camera saw, at a smaller scale of its image.
#[derive(Debug, Clone, Copy)]
pub struct DepthMap<'a> {
    /// Camera-frame depth per pixel, row-major, +inf where nothing was drawn.
    pub depth: &'a [f32],
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Its pixels per pixel of the camera's image.
    pub scale: f32,
}

/// An RGB photo, 8 bits per channel, sRGB, row-major: the whole photo, or a crop of it
/// that holds every pixel the texels read (the rest of the photo need not be in memory).
#[derive(Debug, Clone, Copy)]
pub struct Photo<'a> {
    /// Pixel bytes, 3 per pixel.
    pub pixels: &'a [u8],
    /// Width in pixels (of the crop).
    pub width: u32,
    /// Height in pixels (of the crop).
    pub height: u32,
    /// The crop's top-left pixel in the whole photo ([0, 0] for the whole photo).
    pub origin: [u32; 2],
    /// The whole photo's width and height: its scale to the camera's image, and where
    /// bilinear reads are clamped.
    pub full_size: [u32; 2],
}

impl<'a> Photo<'a> {
    /// A whole photo.
    pub fn whole(pixels: &'a [u8], width: u32, height: u32) -> Self {
        Photo {
            pixels,
            width,
            height,
            origin: [0, 0],
            full_size: [width, height],
        }
    }
}

/// How [`sample_texels`] weighs and tests each texel.
#[derive(Debug, Clone, Copy)]
pub struct SampleOptions {
    /// Cosine of the viewing angle at and below which a photo gets no weight.
    pub grazing_cos: f32,
    /// Cosine above which a photo gets its full weight (smoothstep in between).
    pub full_cos: f32,
    /// Whether the weight follows the viewing angle (else 1 for every facing texel).
    pub view_angle: bool,
    /// Depth tolerance in camera units, to which two depth-map pixels' footprint at
    /// the surface's slope is added.
    pub tolerance: f32,
}

/// The surface points of the texels: corners and barycentric weights into a mesh.
#[derive(Debug, Clone, Copy)]
pub struct Texels<'a> {
    /// Mesh vertex positions.
    pub positions: &'a [[f32; 3]],
    /// Mesh vertex normals.
    pub normals: &'a [[f32; 3]],
    /// The three corners of each texel's triangle.
    pub corners: &'a [[u32; 3]],
    /// Weights of the second and third corner at each texel.
    pub barycentric: &'a [[f32; 2]],
    /// Spheres (centre, radius) whose inside no photo sees: the eyeballs.
    pub hidden_spheres: &'a [[f32; 4]],
    /// Per texel, an offset in the camera's pixels of where its colour is read (the
    /// texture's registration of one photo to another); empty for none. Whether the
    /// photo sees the texel, and how squarely, is that of the texel's own point.
    pub shifts: &'a [[f32; 2]],
}

/// What one photo says about every texel.
#[derive(Debug, Clone, PartialEq)]
pub struct Samples {
    /// Linear RGB per texel (zero where not seen).
    pub colour: Vec<[f32; 3]>,
    /// Weight per texel from the viewing angle; zero where the photo does not see it.
    pub weight: Vec<f32>,
}

fn smoothstep(x: f32, lo: f32, hi: f32) -> f32 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Bilinear sample at pixel position (x, y) of the whole photo (pixel centres at
/// half-integers), linear light, the whole photo's edge pixels repeated; read from the
/// crop that `photo` holds (a read outside it takes the crop's nearest pixel).
fn bilinear(photo: &Photo<'_>, table: &[f32; 256], x: f32, y: f32) -> [f32; 3] {
    let (w, h) = (i64::from(photo.full_size[0]), i64::from(photo.full_size[1]));
    let (ox, oy) = (i64::from(photo.origin[0]), i64::from(photo.origin[1]));
    let (cw, ch) = (i64::from(photo.width), i64::from(photo.height));
    let fx = x - 0.5;
    let fy = y - 0.5;
    let x0 = fx.floor();
    let y0 = fy.floor();
    let (tx, ty) = (fx - x0, fy - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let mut out = [0.0f32; 3];
    for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
        let yy = ((y0 + dy).clamp(0, h - 1) - oy).clamp(0, ch - 1) as usize;
        for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
            let xx = ((x0 + dx).clamp(0, w - 1) - ox).clamp(0, cw - 1) as usize;
            let at = (yy * photo.width as usize + xx) * 3;
            let wgt = wx * wy;
            for (c, o) in out.iter_mut().enumerate() {
                *o += wgt * table[photo.pixels[at + c] as usize];
            }
        }
    }
    out
}

/// An image's buffer holds `width`×`height`×`channels` values, and is not empty.
fn check_image(
    what: &str,
    len: usize,
    width: u32,
    height: u32,
    channels: usize,
) -> Result<(), RenderError> {
    if width == 0 || height == 0 || len != width as usize * height as usize * channels {
        return Err(RenderError::BadSettings(format!(
            "{what}: {len} values for {width}x{height} pixels of {channels} channel(s)"
        )));
    }
    Ok(())
}

/// Visibility, viewing-angle weight and colour of every texel in one photo.
///
/// # Errors
/// [`RenderError`] when an index is out of range or the arrays or images disagree in
/// size.
pub fn sample_texels(
    texels: &Texels<'_>,
    camera: &Camera,
    depth: &DepthMap<'_>,
    photo: &Photo<'_>,
    options: &SampleOptions,
) -> Result<Samples, RenderError> {
    let n = texels.corners.len();
    if texels.barycentric.len() != n {
        return Err(RenderError::LengthMismatch {
            what: "barycentric",
            expected: n,
            actual: texels.barycentric.len(),
        });
    }
    if texels.normals.len() != texels.positions.len() {
        return Err(RenderError::LengthMismatch {
            what: "normals",
            expected: texels.positions.len(),
            actual: texels.normals.len(),
        });
    }
    if !texels.shifts.is_empty() && texels.shifts.len() != n {
        return Err(RenderError::LengthMismatch {
            what: "shifts",
            expected: n,
            actual: texels.shifts.len(),
        });
    }
    facesdk_mesh::check_triangles(texels.corners, texels.positions.len())?;
    check_image("depth map", depth.depth.len(), depth.width, depth.height, 1)?;
    check_image("photo", photo.pixels.len(), photo.width, photo.height, 3)?;
    let [full_w, full_h] = photo.full_size;
    if photo.origin[0].saturating_add(photo.width) > full_w
        || photo.origin[1].saturating_add(photo.height) > full_h
    {
        return Err(RenderError::BadSettings(format!(
            "photo: a {}x{} crop at {:?} does not fit in the {full_w}x{full_h} photo",
            photo.width, photo.height, photo.origin
        )));
    }
    let table = colour::decode_table();
    let centre = -(camera.rotation.transpose() * camera.translation);
    let (cw, ch) = (camera.width as f32, camera.height as f32);
    let (sx, sy) = (full_w as f32 / cw, full_h as f32 / ch);
    let footprint = 2.0 / (camera.focal_px * depth.scale);
    let spheres: Vec<(Vec3, f32)> = texels
        .hidden_spheres
        .iter()
        .map(|s| (Vec3::new(s[0], s[1], s[2]), s[3] * s[3]))
        .collect();
    let mut colour = vec![[0.0f32; 3]; n];
    let mut weight = vec![0.0f32; n];
    colour
        .par_chunks_mut(4096)
        .zip(weight.par_chunks_mut(4096))
        .enumerate()
        .for_each(|(chunk, (colours, weights))| {
            for (i, (col, wgt)) in colours.iter_mut().zip(weights.iter_mut()).enumerate() {
                let k = chunk * 4096 + i;
                let [a, b, c] = texels.corners[k].map(|v| v as usize);
                let [b1, b2] = texels.barycentric[k];
                let b0 = 1.0 - b1 - b2;
                let p = Vec3::from(texels.positions[a]) * b0
                    + Vec3::from(texels.positions[b]) * b1
                    + Vec3::from(texels.positions[c]) * b2;
                let nrm = (Vec3::from(texels.normals[a]) * b0
                    + Vec3::from(texels.normals[b]) * b1
                    + Vec3::from(texels.normals[c]) * b2)
                    .normalize_or_zero();
                let to_cam = centre - p;
                let cos = nrm.dot(to_cam) / to_cam.length().max(1e-12);
                let floor = if options.view_angle {
                    options.grazing_cos
                } else {
                    0.0
                };
                if cos <= floor
                    || spheres
                        .iter()
                        .any(|(s, r2)| (p - *s).length_squared() < *r2)
                {
                    continue;
                }
                let q = camera.rotation * p + camera.translation;
                if q.z <= 1e-4 {
                    continue;
                }
                let u = camera.focal_px * q.x / q.z + cw / 2.0;
                let v = camera.focal_px * q.y / q.z + ch / 2.0;
                if !(0.0..cw).contains(&u) || !(0.0..ch).contains(&v) {
                    continue;
                }
                // The depth map's own centre is its principal point.
                let dx = ((u - cw / 2.0) * depth.scale + depth.width as f32 / 2.0) as i64;
                let dy = ((v - ch / 2.0) * depth.scale + depth.height as f32 / 2.0) as i64;
                let dx = dx.clamp(0, i64::from(depth.width) - 1) as usize;
                let dy = dy.clamp(0, i64::from(depth.height) - 1) as usize;
                let seen = depth.depth[dy * depth.width as usize + dx];
                let tolerance = options.tolerance + footprint * q.z / cos.max(0.2);
                if q.z > seen + tolerance {
                    continue;
                }
                *wgt = if options.view_angle {
                    smoothstep(cos, options.grazing_cos, options.full_cos).max(1e-6)
                } else {
                    1.0
                };
                let [du, dv] = texels.shifts.get(k).copied().unwrap_or([0.0, 0.0]);
                *col = bilinear(photo, table, (u + du) * sx, (v + dv) * sy);
            }
        });
    Ok(Samples { colour, weight })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat3;

    const OPTIONS: SampleOptions = SampleOptions {
        grazing_cos: 0.1,
        full_cos: 0.5,
        view_angle: true,
        tolerance: 1e-3,
    };

    /// A camera at the origin looking down +z, 200 px square.
    fn camera_at_origin() -> Camera {
        Camera {
            rotation: Mat3::IDENTITY,
            translation: Vec3::ZERO,
            focal_px: 100.0,
            width: 200,
            height: 200,
        }
    }

    /// A 40 px depth map of `camera_at_origin` (a fifth of its size) holding `depth`.
    fn open_depth(depth: &[f32]) -> DepthMap<'_> {
        DepthMap {
            depth,
            width: 40,
            height: 40,
            scale: 0.2,
        }
    }

    #[test]
    fn a_texel_facing_the_camera_takes_the_photo_colour() {
        // One triangle at z = 1 facing a camera at the origin looking down +z.
        let positions = [[-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [0.0, 1.0, 1.0]];
        let normals = [[0.0, 0.0, -1.0]; 3];
        let texels = Texels {
            positions: &positions,
            normals: &normals,
            corners: &[[0, 1, 2], [0, 1, 2]],
            barycentric: &[[0.3, 0.3], [0.3, 0.3]],
            hidden_spheres: &[],
            shifts: &[],
        };
        let camera = camera_at_origin();
        let far = vec![f32::INFINITY; 40 * 40];
        let depth = open_depth(&far);
        let pixels = vec![188u8; 20 * 20 * 3];
        let photo = Photo::whole(&pixels, 20, 20);
        let options = OPTIONS;
        let s = sample_texels(&texels, &camera, &depth, &photo, &options).unwrap();
        let want = ((188.0 / 255.0 + 0.055f32) / 1.055).powf(2.4);
        assert!((s.colour[0][0] - want).abs() < 1e-5);
        assert!(s.weight[0] > 0.9);
        // Something nearer hides it.
        let near = vec![0.5f32; 40 * 40];
        let depth = DepthMap {
            depth: &near,
            ..depth
        };
        let s = sample_texels(&texels, &camera, &depth, &photo, &options).unwrap();
        assert_eq!(s.weight, vec![0.0, 0.0]);
        // So does an eyeball around it.
        let texels = Texels {
            hidden_spheres: &[[0.0, -0.2, 1.0, 0.5]],
            ..texels
        };
        let depth = DepthMap {
            depth: &far,
            ..depth
        };
        let s = sample_texels(&texels, &camera, &depth, &photo, &options).unwrap();
        assert_eq!(s.weight, vec![0.0, 0.0]);
    }

    #[test]
    fn a_crop_that_holds_the_texels_reads_like_the_whole_photo() {
        // A grid of texels over a triangle facing the camera, and a photo of varied
        // pixels: the crop around what they read gives the same colours, bit for bit.
        let positions = [[-0.5, -0.5, 1.0], [0.4, -0.5, 1.0], [0.0, 0.3, 1.0]];
        let normals = [[0.0, 0.0, -1.0]; 3];
        let mut barycentric = Vec::new();
        for i in 0..20 {
            for j in 0..(20 - i) {
                barycentric.push([i as f32 / 21.0, j as f32 / 21.0]);
            }
        }
        let corners = vec![[0u32, 1, 2]; barycentric.len()];
        let texels = Texels {
            positions: &positions,
            normals: &normals,
            corners: &corners,
            barycentric: &barycentric,
            hidden_spheres: &[],
            shifts: &[],
        };
        let camera = camera_at_origin();
        let far = vec![f32::INFINITY; 40 * 40];
        let depth = open_depth(&far);
        let (w, h) = (300u32, 300u32);
        let pixels: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let options = OPTIONS;
        let whole = Photo::whole(&pixels, w, h);
        let want = sample_texels(&texels, &camera, &depth, &whole, &options).unwrap();
        // The triangle spans u, v in [50, 140] of the 200 px image: 75..210 of the photo.
        let (x0, y0, cw, ch) = (70u32, 72u32, 150u32, 146u32);
        let mut crop = Vec::new();
        for y in y0..y0 + ch {
            let row = ((y * w + x0) * 3) as usize;
            crop.extend_from_slice(&pixels[row..row + (cw * 3) as usize]);
        }
        let part = Photo {
            pixels: &crop,
            width: cw,
            height: ch,
            origin: [x0, y0],
            full_size: [w, h],
        };
        let got = sample_texels(&texels, &camera, &depth, &part, &options).unwrap();
        assert!(want.weight.iter().all(|&x| x > 0.0));
        assert_eq!(got, want);
        // A crop that does not fit in the photo is an error.
        let bad = Photo {
            origin: [200, 0],
            ..part
        };
        assert!(sample_texels(&texels, &camera, &depth, &bad, &options).is_err());
    }

    #[test]
    fn bad_sizes_are_errors() {
        let positions = [[0.0, 0.0, 1.0]; 3];
        let texels = Texels {
            positions: &positions,
            normals: &positions,
            corners: &[[0, 1, 5]],
            barycentric: &[[0.3, 0.3]],
            hidden_spheres: &[],
            shifts: &[],
        };
        let camera = Camera {
            rotation: Mat3::IDENTITY,
            translation: Vec3::ZERO,
            focal_px: 10.0,
            width: 20,
            height: 20,
        };
        let d = [1.0f32; 4];
        let depth = DepthMap {
            depth: &d,
            width: 2,
            height: 2,
            scale: 0.1,
        };
        let px = [0u8; 12];
        let photo = Photo::whole(&px, 2, 2);
        let options = OPTIONS;
        assert!(matches!(
            sample_texels(&texels, &camera, &depth, &photo, &options),
            Err(RenderError::TriangleIndex(_))
        ));
        let texels = Texels {
            corners: &[[0, 1, 2]],
            shifts: &[[1.0, 0.0], [1.0, 0.0]],
            ..texels
        };
        assert!(matches!(
            sample_texels(&texels, &camera, &depth, &photo, &options),
            Err(RenderError::LengthMismatch { what: "shifts", .. })
        ));
    }

    #[test]
    fn a_shift_reads_the_colour_there_and_keeps_the_texels_visibility() {
        // A photo whose pixels brighten along x; a texel read 10 px to the right takes
        // the colour of a texel 0.1 to the right (100 px per unit at z = 1), and keeps
        // its own weight.
        let positions = [[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.0, 0.5, 1.0]];
        let normals = [[0.0, 0.0, -1.0]; 3];
        let texels = Texels {
            positions: &positions,
            normals: &normals,
            corners: &[[0, 1, 2]],
            barycentric: &[[0.25, 0.25]],
            hidden_spheres: &[],
            shifts: &[[10.0, 0.0]],
        };
        let camera = camera_at_origin();
        let far = vec![f32::INFINITY; 40 * 40];
        let depth = open_depth(&far);
        let pixels: Vec<u8> = (0..200u32 * 200)
            .flat_map(|i| [(i % 200) as u8; 3])
            .collect();
        let photo = Photo::whole(&pixels, 200, 200);
        let shifted = sample_texels(&texels, &camera, &depth, &photo, &OPTIONS).unwrap();
        let moved = [[-0.4, -0.5, 1.0], [0.6, -0.5, 1.0], [0.1, 0.5, 1.0]];
        let there = Texels {
            positions: &moved,
            shifts: &[],
            ..texels
        };
        let want = sample_texels(&there, &camera, &depth, &photo, &OPTIONS).unwrap();
        let plain = sample_texels(
            &Texels {
                shifts: &[],
                ..texels
            },
            &camera,
            &depth,
            &photo,
            &OPTIONS,
        )
        .unwrap();
        assert!((shifted.colour[0][0] - want.colour[0][0]).abs() < 1e-6);
        assert!(shifted.colour[0][0] > plain.colour[0][0] + 0.01);
        assert_eq!(shifted.weight, plain.weight);
    }
}
