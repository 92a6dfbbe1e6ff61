//! Software rasterizer of facesdk: textured, lit renders with antialiasing, and
//! per-pixel visibility buffers (triangle id, barycentrics, depth), for previews and
//! sticker frames.
//!
//! It also holds the per-texel kernels of the texture step (paper §2.5), because they
//! are the same machine run the other way: [`sample_texels`] projects surface points
//! through the same [`Camera`], tests them against the depth buffer a [`render`] made,
//! and reads the photo with the same bilinear sRGB decoding the renderer uses for
//! textures (the Python package blends the samples). One crate keeps the camera
//! model, the depth convention and the colour handling ([`colour`]) identical between
//! drawing a model and texturing it from the photos that saw it.
//!
//! # Conventions
//! The camera is the one of `reconstruction.json`: `X_cam = R X + t`, camera frame x
//! right, y down, z forward; pixel `u = f x / z + width / 2`, `v = f y / z + height / 2`,
//! the centre of the top-left pixel at (0.5, 0.5). Texture coordinates follow glTF: u to
//! the right, v down, (0, 0) at the top-left corner of the image. Triangles facing away
//! from the camera (clockwise on screen) are culled when `cull_back_faces` is set.
//! Triangles that reach behind the near plane are skipped whole (no clipping): a face
//! model is always in front of its cameras.

pub mod colour;
mod raster;
mod sample;

pub use raster::{
    render, Camera, Light, Material, RenderError, RenderMesh, RenderOptions, Rendered, Texture,
};
pub use sample::{sample_texels, DepthMap, Photo, SampleOptions, Samples, Texels};
