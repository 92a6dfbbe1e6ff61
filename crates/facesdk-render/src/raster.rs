use glam::{Mat3, Vec2, Vec3};
use rayon::prelude::*;

/// Everything that can go wrong when rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// Arrays that must have one entry per vertex differ in length.
    #[error("{what}: expected {expected} entries, got {actual}")]
    LengthMismatch {
        /// Which array.
        what: &'static str,
        /// Vertices of the mesh.
        expected: usize,
        /// Entries of the array.
        actual: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index}, the mesh has {count}")]
    IndexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The vertex index.
        index: u32,
        /// Vertices of the mesh.
        count: usize,
    },
    /// The image size, focal length, supersampling or texture is unusable.
    #[error("{0}")]
    BadSettings(String),
}

/// A pinhole camera in facesdk's conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// `R` of `X_cam = R X + t`.
    pub rotation: Mat3,
    /// `t` of `X_cam = R X + t`.
    pub translation: Vec3,
    /// Focal length in pixels of the output image.
    pub focal_px: f32,
    /// Output width, pixels.
    pub width: u32,
    /// Output height, pixels.
    pub height: u32,
}

/// A directional light: `direction` points from the light toward the scene, in the
/// camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction of travel of the light (camera frame), need not be unit.
    pub direction: Vec3,
    /// Intensity multiplier (white).
    pub intensity: f32,
}

/// An RGB(A) texture, row-major, 8 bits per channel, sRGB.
#[derive(Debug, Clone, Copy)]
pub struct Texture<'a> {
    /// `height * width * channels` bytes.
    pub pixels: &'a [u8],
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// 3 (RGB) or 4 (RGBA).
    pub channels: u32,
}

/// Surface appearance.
#[derive(Debug, Clone, Copy)]
pub struct Material<'a> {
    /// Base colour (sRGB, 0..1) where there is no texture.
    pub color: Vec3,
    /// The texture, sampled bilinearly at the interpolated UVs.
    pub texture: Option<Texture<'a>>,
    /// Strength of the Blinn–Phong highlight.
    pub specular: f32,
    /// Blinn–Phong exponent.
    pub shininess: f32,
}

/// A triangle mesh to draw.
#[derive(Debug, Clone, Copy)]
pub struct RenderMesh<'a> {
    /// Vertex positions (model frame).
    pub positions: &'a [[f32; 3]],
    /// Vertex normals (model frame), smooth shading; face normals when absent.
    pub normals: Option<&'a [[f32; 3]]>,
    /// Texture coordinates, needed with a texture.
    pub uvs: Option<&'a [[f32; 2]]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: &'a [[u32; 3]],
    /// Appearance.
    pub material: Material<'a>,
}

/// Render settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Samples per pixel along each axis (1 = none, 2 = 4×, 3 = 9×, ...).
    pub supersample: u32,
    /// Directional lights.
    pub lights: Vec<Light>,
    /// Ambient light.
    pub ambient: f32,
    /// Skip triangles facing away from the camera.
    pub cull_back_faces: bool,
    /// Nearest depth drawn (camera units).
    pub near: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            supersample: 2,
            lights: vec![
                Light {
                    direction: Vec3::new(0.3, 0.5, 1.0),
                    intensity: 0.75,
                },
                Light {
                    direction: Vec3::new(-0.6, -0.1, 0.8),
                    intensity: 0.25,
                },
            ],
            ambient: 0.2,
            cull_back_faces: true,
            near: 1e-3,
        }
    }
}

/// The outputs of [`render`], row-major, `height` rows of `width` pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// RGBA, 8 bits, sRGB; alpha is the covered fraction of the pixel.
    pub rgba: Vec<u8>,
    /// Triangle seen at each pixel centre, or -1.
    pub triangle: Vec<i32>,
    /// Barycentric weights (of the triangle's 2nd and 3rd corner) at each pixel centre.
    pub barycentric: Vec<[f32; 2]>,
    /// Camera-frame depth z at each pixel centre, or +inf.
    pub depth: Vec<f32>,
    /// Output width.
    pub width: u32,
    /// Output height.
    pub height: u32,
}

/// A band of rows: its first row and its slices of depth, triangle and barycentrics.
type Band<'a> = (usize, &'a mut [f32], &'a mut [i32], &'a mut [[f32; 2]]);

struct Screen {
    /// Per vertex: pixel position (of the sample grid), 1/z, camera-frame normal.
    xy: Vec<Vec2>,
    inv_z: Vec<f32>,
    normal: Vec<Vec3>,
    cam: Vec<Vec3>,
}

/// One sample buffer (the supersampled grid, or the output grid for visibility).
struct Buffers {
    width: usize,
    height: usize,
    depth: Vec<f32>,
    triangle: Vec<i32>,
    bary: Vec<[f32; 2]>,
}

fn validate(mesh: &RenderMesh<'_>, cam: &Camera, o: &RenderOptions) -> Result<(), RenderError> {
    let n = mesh.positions.len();
    for (what, len) in [
        ("normals", mesh.normals.map(<[_]>::len)),
        ("uvs", mesh.uvs.map(<[_]>::len)),
    ] {
        if let Some(len) = len {
            if len != n {
                return Err(RenderError::LengthMismatch {
                    what,
                    expected: n,
                    actual: len,
                });
            }
        }
    }
    for (triangle, t) in mesh.triangles.iter().enumerate() {
        if let Some(&index) = t.iter().find(|&&i| i as usize >= n) {
            return Err(RenderError::IndexOutOfRange {
                triangle,
                index,
                count: n,
            });
        }
    }
    if cam.width == 0 || cam.height == 0 || cam.width > 16384 || cam.height > 16384 {
        return Err(RenderError::BadSettings(format!(
            "image size {}x{} is not in 1..=16384",
            cam.width, cam.height
        )));
    }
    if !(cam.focal_px.is_finite() && cam.focal_px > 0.0) {
        return Err(RenderError::BadSettings("focal_px must be positive".into()));
    }
    if !(1..=8).contains(&o.supersample) {
        return Err(RenderError::BadSettings(
            "supersample must be 1 to 8".into(),
        ));
    }
    if let Some(t) = mesh.material.texture {
        if !(t.channels == 3 || t.channels == 4) || t.width == 0 || t.height == 0 {
            return Err(RenderError::BadSettings(
                "texture must be RGB or RGBA and not empty".into(),
            ));
        }
        if t.pixels.len() != (t.width * t.height * t.channels) as usize {
            return Err(RenderError::BadSettings(
                "texture size does not match its pixels".into(),
            ));
        }
        if mesh.uvs.is_none() {
            return Err(RenderError::BadSettings("a texture needs uvs".into()));
        }
    }
    Ok(())
}

fn project(mesh: &RenderMesh<'_>, cam: &Camera, scale: f32) -> Screen {
    let f = cam.focal_px * scale;
    let (cx, cy) = (
        cam.width as f32 * scale / 2.0,
        cam.height as f32 * scale / 2.0,
    );
    let cam_pos: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| cam.rotation * Vec3::from_array(*p) + cam.translation)
        .collect();
    let normal = match mesh.normals {
        Some(ns) => ns
            .iter()
            .map(|n| (cam.rotation * Vec3::from_array(*n)).normalize_or_zero())
            .collect(),
        None => vec![Vec3::ZERO; cam_pos.len()],
    };
    Screen {
        xy: cam_pos
            .iter()
            .map(|p| Vec2::new(f * p.x / p.z + cx, f * p.y / p.z + cy))
            .collect(),
        inv_z: cam_pos.iter().map(|p| 1.0 / p.z).collect(),
        normal,
        cam: cam_pos,
    }
}

#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// Rasterizes every triangle into `buf` (depth test, nearest wins), rows split into
/// bands processed in parallel.
fn rasterize(mesh: &RenderMesh<'_>, s: &Screen, o: &RenderOptions, buf: &mut Buffers) {
    let (w, h) = (buf.width, buf.height);
    // Triangles that survive culling, with their pixel bounding boxes.
    let tris: Vec<(usize, [usize; 3], f32, f32, f32, f32)> = mesh
        .triangles
        .iter()
        .enumerate()
        .filter_map(|(i, t)| {
            let [a, b, c] = t.map(|k| k as usize);
            if s.cam[a].z <= o.near || s.cam[b].z <= o.near || s.cam[c].z <= o.near {
                return None;
            }
            let area = edge(s.xy[a], s.xy[b], s.xy[c]);
            // Counter-clockwise in the model is clockwise... on a y-down screen a front
            // face has negative signed area in this edge function.
            if area == 0.0 || !area.is_finite() || (o.cull_back_faces && area > 0.0) {
                return None;
            }
            let (p, q, r) = (s.xy[a], s.xy[b], s.xy[c]);
            let x0 = p.x.min(q.x).min(r.x).floor().max(0.0);
            let x1 = p.x.max(q.x).max(r.x).ceil().min(w as f32);
            let y0 = p.y.min(q.y).min(r.y).floor().max(0.0);
            let y1 = p.y.max(q.y).max(r.y).ceil().min(h as f32);
            (x0 < x1 && y0 < y1).then_some((i, [a, b, c], x0, x1, y0, y1))
        })
        .collect();
    let band = 16usize;
    // Each band's triangles, so a band looks only at what reaches it.
    let n_bands = h.div_ceil(band);
    let mut per_band: Vec<Vec<u32>> = vec![Vec::new(); n_bands];
    for (k, t) in tris.iter().enumerate() {
        let first = (t.4 as usize) / band;
        let last = ((t.5 as usize).saturating_sub(1) / band).min(n_bands - 1);
        for list in &mut per_band[first..=last] {
            list.push(k as u32);
        }
    }
    let bands: Vec<(Band<'_>, &Vec<u32>)> = buf
        .depth
        .chunks_mut(band * w)
        .zip(buf.triangle.chunks_mut(band * w))
        .zip(buf.bary.chunks_mut(band * w))
        .enumerate()
        .map(|(k, ((d, t), b))| (k * band, d, t, b))
        .zip(per_band.iter())
        .collect();
    bands
        .into_par_iter()
        .for_each(|((row0, depth, tri_buf, bary), mine)| {
            let rows = depth.len() / w;
            let (band_y0, band_y1) = (row0 as f32, (row0 + rows) as f32);
            for &k in mine {
                let (i, [a, b, c], x0, x1, y0, y1) = tris[k as usize];
                if y1 <= band_y0 || y0 >= band_y1 {
                    continue;
                }
                let (p, q, r) = (s.xy[a], s.xy[b], s.xy[c]);
                let area = edge(p, q, r);
                let inv_area = 1.0 / area;
                let ys = y0.max(band_y0) as usize;
                let ye = y1.min(band_y1) as usize;
                for y in ys..ye {
                    let py = y as f32 + 0.5;
                    for x in x0 as usize..x1 as usize {
                        let pt = Vec2::new(x as f32 + 0.5, py);
                        // Barycentric weights of a, b, c (same sign as area inside).
                        let wa = edge(q, r, pt) * inv_area;
                        let wb = edge(r, p, pt) * inv_area;
                        let wc = edge(p, q, pt) * inv_area;
                        if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                            continue;
                        }
                        let iz = wa * s.inv_z[a] + wb * s.inv_z[b] + wc * s.inv_z[c];
                        let z = 1.0 / iz;
                        let k = (y - row0) * w + x;
                        if z < depth[k] {
                            depth[k] = z;
                            tri_buf[k] = i as i32;
                            // Perspective-correct weights of b and c.
                            let pb = wb * s.inv_z[b] * z;
                            let pc = wc * s.inv_z[c] * z;
                            bary[k] = [pb, pc];
                        }
                    }
                }
            }
        });
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// sRGB byte to linear light.
pub(crate) fn srgb_table() -> [f32; 256] {
    let mut t = [0.0f32; 256];
    for (i, v) in t.iter_mut().enumerate() {
        *v = srgb_to_linear(i as f32 / 255.0);
    }
    t
}

fn sample(t: &Texture<'_>, table: &[f32; 256], uv: Vec2) -> Vec3 {
    let (w, h) = (t.width as f32, t.height as f32);
    let x = (uv.x * w - 0.5).clamp(0.0, w - 1.0);
    let y = (uv.y * h - 0.5).clamp(0.0, h - 1.0);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(t.width - 1), (y0 + 1).min(t.height - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let texel = |xx: u32, yy: u32| {
        let o = ((yy * t.width + xx) * t.channels) as usize;
        Vec3::new(
            table[t.pixels[o] as usize],
            table[t.pixels[o + 1] as usize],
            table[t.pixels[o + 2] as usize],
        )
    };
    let top = texel(x0, y0).lerp(texel(x1, y0), fx);
    let bottom = texel(x0, y1).lerp(texel(x1, y1), fx);
    top.lerp(bottom, fy)
}

/// Draws a mesh seen by a camera: an antialiased RGBA image (transparent background),
/// and, at the output resolution, the triangle, barycentrics and depth at each pixel
/// centre.
///
/// Shading: Lambert from each light plus ambient, and a Blinn–Phong highlight, in linear
/// light; base colour from the texture (bilinear, sRGB decoded) or the material colour.
///
/// # Errors
/// [`RenderError`] for mismatched arrays, indices out of range or unusable settings.
pub fn render(
    mesh: &RenderMesh<'_>,
    cam: &Camera,
    o: &RenderOptions,
) -> Result<Rendered, RenderError> {
    validate(mesh, cam, o)?;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let ss = o.supersample as usize;
    let lights: Vec<(Vec3, f32)> = o
        .lights
        .iter()
        .map(|l| (-l.direction.normalize_or_zero(), l.intensity))
        .collect();
    let base = Vec3::new(
        srgb_to_linear(mesh.material.color.x),
        srgb_to_linear(mesh.material.color.y),
        srgb_to_linear(mesh.material.color.z),
    );
    let table = srgb_table();
    let shade = |s: &Screen, t: usize, pb: f32, pc: f32| -> Vec3 {
        let [a, b, c] = mesh.triangles[t].map(|k| k as usize);
        let pa = 1.0 - pb - pc;
        let mut n = s.normal[a] * pa + s.normal[b] * pb + s.normal[c] * pc;
        if n.length_squared() < 1e-12 {
            n = (s.cam[b] - s.cam[a]).cross(s.cam[c] - s.cam[a]);
        }
        let n = n.normalize_or_zero();
        let p = s.cam[a] * pa + s.cam[b] * pb + s.cam[c] * pc;
        let view = (-p).normalize_or_zero();
        let n = if n.dot(view) < 0.0 { -n } else { n };
        let albedo = match (mesh.material.texture, mesh.uvs) {
            (Some(tex), Some(uvs)) => {
                let uv = Vec2::from_array(uvs[a]) * pa
                    + Vec2::from_array(uvs[b]) * pb
                    + Vec2::from_array(uvs[c]) * pc;
                sample(&tex, &table, uv)
            }
            _ => base,
        };
        let mut light = o.ambient;
        let mut highlight = 0.0;
        for &(l, intensity) in &lights {
            let d = n.dot(l).max(0.0);
            light += intensity * d;
            if d > 0.0 {
                let half = (l + view).normalize_or_zero();
                highlight += intensity * n.dot(half).max(0.0).powf(mesh.material.shininess);
            }
        }
        albedo * light + Vec3::splat(mesh.material.specular * highlight)
    };
    // The colour image, from the supersampled grid.
    let hi = project(mesh, cam, ss as f32);
    let mut fine = Buffers {
        width: w * ss,
        height: h * ss,
        depth: vec![f32::INFINITY; w * ss * h * ss],
        triangle: vec![-1; w * ss * h * ss],
        bary: vec![[0.0; 2]; w * ss * h * ss],
    };
    rasterize(mesh, &hi, o, &mut fine);
    let mut rgba = vec![0u8; w * h * 4];
    rgba.par_chunks_mut(w * 4).enumerate().for_each(|(y, row)| {
        // Reused for every pixel of the row: only its first `n_groups` entries are read.
        let mut groups: [(i32, u32, f32, f32); 64] = [(-1, 0, 0.0, 0.0); 64];
        for x in 0..w {
            // Samples of one triangle are shaded once, at their mean barycentrics: the
            // edges stay antialiased, and inner pixels cost one shading, not ss².
            let mut n_groups = 0usize;
            let mut covered = 0usize;
            for sy in 0..ss {
                for sx in 0..ss {
                    let k = (y * ss + sy) * fine.width + x * ss + sx;
                    let t = fine.triangle[k];
                    if t < 0 {
                        continue;
                    }
                    covered += 1;
                    let [pb, pc] = fine.bary[k];
                    match groups[..n_groups].iter_mut().find(|g| g.0 == t) {
                        Some(g) => {
                            g.1 += 1;
                            g.2 += pb;
                            g.3 += pc;
                        }
                        None => {
                            groups[n_groups] = (t, 1, pb, pc);
                            n_groups += 1;
                        }
                    }
                }
            }
            let mut sum = Vec3::ZERO;
            for &(t, count, pb, pc) in &groups[..n_groups] {
                let c = count as f32;
                sum += shade(&hi, t as usize, pb / c, pc / c) * c;
            }
            if covered > 0 {
                let c = sum / covered as f32;
                let alpha = covered as f32 / (ss * ss) as f32;
                row[4 * x] = (linear_to_srgb(c.x) * 255.0).round() as u8;
                row[4 * x + 1] = (linear_to_srgb(c.y) * 255.0).round() as u8;
                row[4 * x + 2] = (linear_to_srgb(c.z) * 255.0).round() as u8;
                row[4 * x + 3] = (alpha * 255.0).round() as u8;
            }
        }
    });
    // Visibility at the output pixel centres.
    let (triangle, barycentric, depth) = if ss == 1 {
        (fine.triangle, fine.bary, fine.depth)
    } else {
        let lo = project(mesh, cam, 1.0);
        let mut out = Buffers {
            width: w,
            height: h,
            depth: vec![f32::INFINITY; w * h],
            triangle: vec![-1; w * h],
            bary: vec![[0.0; 2]; w * h],
        };
        rasterize(mesh, &lo, o, &mut out);
        (out.triangle, out.bary, out.depth)
    };
    Ok(Rendered {
        rgba,
        triangle,
        barycentric,
        depth,
        width: cam.width,
        height: cam.height,
    })
}
