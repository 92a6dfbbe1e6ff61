//! Bindings of the texture step's kernels (in `facesdk-render`, which shares its camera,
//! depth and colour handling with the rasterizer); their errors are `TextureError`s.

use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::arrays::{elements, rows};
use crate::errors::{guarded, Domain, Failure, Raise};

const DOMAIN: Domain = Domain::Texture;

/// What one photo says about every texel.
#[pyclass(frozen, module = "facesdk._core")]
pub(crate) struct TexelSamples {
    /// (n, 3) linear RGB per texel, zero where the photo does not see it.
    #[pyo3(get)]
    colour: Py<PyArray2<f32>>,
    /// (n,) viewing-angle weight per texel, zero where the photo does not see it.
    #[pyo3(get)]
    weight: Py<PyArray1<f32>>,
}

fn size(n: usize, what: &str) -> PyResult<u32> {
    Ok(u32::try_from(n).map_err(|_| Failure::new(DOMAIN, format!("{what}: too large")))?)
}

/// Visibility, viewing-angle weight and linear colour of every texel in one photo.
#[pyfunction]
#[pyo3(signature = (
    positions, normals, corners, barycentric, hidden_spheres, rotation, translation,
    focal_px, width, height, depth, depth_scale, photo, *, grazing_cos, full_cos,
    view_angle, tolerance, photo_origin = (0, 0), photo_size = None, shifts = None
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn sample_texels(
    py: Python<'_>,
    positions: PyReadonlyArray2<'_, f32>,
    normals: PyReadonlyArray2<'_, f32>,
    corners: PyReadonlyArray2<'_, u32>,
    barycentric: PyReadonlyArray2<'_, f32>,
    hidden_spheres: PyReadonlyArray2<'_, f32>,
    rotation: PyReadonlyArray2<'_, f32>,
    translation: [f32; 3],
    focal_px: f32,
    width: u32,
    height: u32,
    depth: PyReadonlyArray2<'_, f32>,
    depth_scale: f32,
    photo: PyReadonlyArray3<'_, u8>,
    grazing_cos: f32,
    full_cos: f32,
    view_angle: bool,
    tolerance: f32,
    photo_origin: (u32, u32),
    photo_size: Option<(u32, u32)>,
    shifts: Option<PyReadonlyArray2<'_, f32>>,
) -> PyResult<TexelSamples> {
    guarded("sample_texels", || {
        let rot = crate::arrays::rotation(&rotation, "rotation", DOMAIN)?;
        let pshape = photo.shape();
        if pshape[2] != 3 {
            return Err(
                Failure::new(DOMAIN, format!("photo: expected (h, w, 3), got {pshape:?}")).into(),
            );
        }
        let pixels = photo
            .as_slice()
            .map_err(|_| Failure::new(DOMAIN, "photo: must be C-contiguous"))?;
        let dshape = depth.shape();
        let texels = facesdk_render::Texels {
            positions: rows::<f32, 3>(&positions, "positions", DOMAIN)?,
            normals: rows::<f32, 3>(&normals, "normals", DOMAIN)?,
            corners: rows::<u32, 3>(&corners, "corners", DOMAIN)?,
            barycentric: rows::<f32, 2>(&barycentric, "barycentric", DOMAIN)?,
            hidden_spheres: rows::<f32, 4>(&hidden_spheres, "hidden_spheres", DOMAIN)?,
            shifts: match &shifts {
                Some(s) => rows::<f32, 2>(s, "shifts", DOMAIN)?,
                None => &[],
            },
        };
        let camera = facesdk_render::Camera {
            rotation: rot,
            translation: glam::Vec3::from_array(translation),
            focal_px,
            width,
            height,
        };
        let depth_map = facesdk_render::DepthMap {
            depth: elements(&depth, "depth", DOMAIN)?,
            width: size(dshape[1], "depth")?,
            height: size(dshape[0], "depth")?,
            scale: depth_scale,
        };
        let (crop_w, crop_h) = (size(pshape[1], "photo")?, size(pshape[0], "photo")?);
        let (full_w, full_h) = photo_size.unwrap_or((crop_w, crop_h));
        let image = facesdk_render::Photo {
            pixels,
            width: crop_w,
            height: crop_h,
            origin: [photo_origin.0, photo_origin.1],
            full_size: [full_w, full_h],
        };
        let options = facesdk_render::SampleOptions {
            grazing_cos,
            full_cos,
            view_angle,
            tolerance,
        };
        let out = py
            .detach(|| {
                facesdk_render::sample_texels(&texels, &camera, &depth_map, &image, &options)
            })
            .raise_as(DOMAIN)?;
        let n = out.weight.len();
        let colour: Vec<f32> = out.colour.into_flattened();
        Ok(TexelSamples {
            colour: Array2::from_shape_vec((n, 3), colour)
                .map_err(|e| Failure::new(DOMAIN, e))?
                .into_pyarray(py)
                .unbind(),
            weight: Array1::from_vec(out.weight).into_pyarray(py).unbind(),
        })
    })
}
