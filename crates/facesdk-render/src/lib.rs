//! Software rasterizer of facesdk: textured, lit renders with antialiasing, and
//! per-pixel visibility buffers (triangle id, barycentrics, depth).
//!
//! # Conventions
//! The camera is the one of `reconstruction.json`: `X_cam = R X + t`, camera frame x
//! right, y down, z forward; pixel `u = f x / z + width / 2`, `v = f y / z + height / 2`,
//! the centre of the top-left pixel at (0.5, 0.5). Texture coordinates follow glTF: u to
//! the right, v down, (0, 0) at the top-left corner of the image. Triangles facing away
//! from the camera (clockwise on screen) are culled when `cull_back_faces` is set.
//! Triangles that reach behind the near plane are skipped whole (no clipping): a face
//! model is always in front of its cameras.

mod blend;
mod raster;
mod sample;

pub use blend::{blend_two_band, ViewColours};
pub use raster::{
    render, Camera, Light, Material, RenderError, RenderMesh, RenderOptions, Rendered, Texture,
};
pub use sample::{sample_texels, DepthMap, Photo, SampleOptions, Samples, Texels};
