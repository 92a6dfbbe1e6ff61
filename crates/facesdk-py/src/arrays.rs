//! Numpy arrays as slices of fixed-size rows, borrowed without copying.
//!
//! The Python package hands every array over through one helper
//! (`facesdk._arrays.require`: C-contiguous, aligned, the right dtype), so a failure
//! here means a caller of the private module passed something else; the message names
//! the argument and the caller's domain picks the exception class.

use numpy::{PyReadonlyArray, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::errors::{Domain, Failure};

/// An (n, K) array as `&[[T; K]]`.
pub(crate) fn rows<'a, T: numpy::Element + bytemuck::Pod, const K: usize>(
    array: &'a PyReadonlyArray2<'_, T>,
    name: &str,
    domain: Domain,
) -> PyResult<&'a [[T; K]]>
where
    [T; K]: bytemuck::Pod,
{
    let shape = array.shape();
    if shape[1] != K {
        return Err(Failure::new(
            domain,
            format!("{name}: expected shape (n, {K}), got {shape:?}"),
        )
        .into());
    }
    Ok(bytemuck::cast_slice(elements(array, name, domain)?))
}

/// An (n, R, C) array as `&[[[T; C]; R]]`.
pub(crate) fn mats<'a, const R: usize, const C: usize>(
    array: &'a PyReadonlyArray3<'_, f64>,
    name: &str,
    domain: Domain,
) -> PyResult<&'a [[[f64; C]; R]]>
where
    [[f64; C]; R]: bytemuck::Pod,
{
    let shape = array.shape();
    if shape[1] != R || shape[2] != C {
        return Err(Failure::new(
            domain,
            format!("{name}: expected shape (n, {R}, {C}), got {shape:?}"),
        )
        .into());
    }
    Ok(bytemuck::cast_slice(elements(array, name, domain)?))
}

/// A (T, n, 3) array as its shape and its rows (T · n of them).
pub(crate) fn row_sets<'a>(
    array: &'a PyReadonlyArray3<'_, f32>,
    name: &str,
    domain: Domain,
) -> PyResult<(&'a [usize], &'a [[f32; 3]])> {
    let shape = array.shape();
    if shape[2] != 3 {
        return Err(Failure::new(
            domain,
            format!("{name}: expected shape (T, n, 3), got {shape:?}"),
        )
        .into());
    }
    Ok((shape, bytemuck::cast_slice(elements(array, name, domain)?)))
}

/// An array's elements in row-major order.
pub(crate) fn elements<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    array: &'a PyReadonlyArray<'_, T, D>,
    name: &str,
    domain: Domain,
) -> PyResult<&'a [T]> {
    Ok(array
        .as_slice()
        .map_err(|_| Failure::new(domain, format!("{name}: must be C-contiguous")))?)
}

/// A (3, 3) rotation as glam's column-major matrix.
pub(crate) fn rotation(
    array: &PyReadonlyArray2<'_, f32>,
    name: &str,
    domain: Domain,
) -> PyResult<glam::Mat3> {
    let r = array.as_array();
    if r.shape() != [3, 3] {
        return Err(Failure::new(
            domain,
            format!("{name}: expected shape (3, 3), got {:?}", r.shape()),
        )
        .into());
    }
    Ok(glam::Mat3::from_cols_array_2d(&[
        [r[[0, 0]], r[[1, 0]], r[[2, 0]]],
        [r[[0, 1]], r[[1, 1]], r[[2, 1]]],
        [r[[0, 2]], r[[1, 2]], r[[2, 2]]],
    ]))
}
