//! Accessor data in the component types glTF stores (float, or the integers of
//! `KHR_mesh_quantization`), and the one quantization grid of a scene.
//!
//! Encoding follows the extension's equations: a normalized signed value f is stored
//! as round(f · 127) (BYTE) or round(f · 32767) (SHORT), an unsigned one as
//! round(f · 65535) (UNSIGNED_SHORT). Positions are not normalized: they are whole
//! steps of the scene's grid from its centre, which the node's scale and translation
//! undo (the extension's recommendation for positions, since signed normalized
//! integers decode differently on some platforms).

use gltf_json::accessor::ComponentType;
use rayon::prelude::*;
use serde_json::Value;

use crate::Scene;

/// One component type's values.
pub(crate) trait Component: Copy + PartialEq + PartialOrd + Default {
    /// Appends its little-endian bytes.
    fn put(self, out: &mut Vec<u8>);
    /// As a JSON number (integers as integers, for min/max).
    fn json(self) -> Value;
}

macro_rules! integer_component {
    ($t:ty) => {
        impl Component for $t {
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn json(self) -> Value {
                Value::from(self)
            }
        }
    };
}
integer_component!(i8);
integer_component!(u8);
integer_component!(i16);
integer_component!(u16);

impl Component for f32 {
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn json(self) -> Value {
        Value::from(f64::from(self))
    }
}

/// The values of one accessor, flat (rows × components).
#[derive(Debug, Clone)]
pub(crate) enum Values {
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    F32(Vec<f32>),
}

macro_rules! each {
    ($values:expr, $v:ident => $body:expr) => {
        match $values {
            Values::I8($v) => $body,
            Values::U8($v) => $body,
            Values::I16($v) => $body,
            Values::U16($v) => $body,
            Values::F32($v) => $body,
        }
    };
}

/// An accessor's data: its values, how many per row, and whether integers are
/// normalized.
#[derive(Debug, Clone)]
pub(crate) struct Column {
    pub(crate) values: Values,
    pub(crate) components: usize,
    pub(crate) normalized: bool,
}

fn rows_of<T: Component>(v: &[T], components: usize, rows: &[u32], out: &mut Vec<u8>) {
    for &r in rows {
        let start = r as usize * components;
        for &x in &v[start..start + components] {
            x.put(out);
        }
    }
}

fn dense_of<T: Component>(v: &[T], components: usize, stride: usize, out: &mut Vec<u8>) {
    let element = components * std::mem::size_of::<T>();
    for row in v.chunks_exact(components) {
        for &x in row {
            x.put(out);
        }
        out.resize(out.len() + (stride - element), 0);
    }
}

fn bounds_of<T: Component>(v: &[T], components: usize) -> (Vec<Value>, Vec<Value>) {
    let mut lo: Vec<T> = v[..components].to_vec();
    let mut hi = lo.clone();
    for row in v.chunks_exact(components) {
        for k in 0..components {
            if row[k] < lo[k] {
                lo[k] = row[k];
            }
            if row[k] > hi[k] {
                hi[k] = row[k];
            }
        }
    }
    (
        lo.into_iter().map(T::json).collect(),
        hi.into_iter().map(T::json).collect(),
    )
}

fn moving_of<T: Component>(v: &[T], components: usize) -> Vec<u32> {
    let zero = T::default();
    v.chunks_exact(components)
        .enumerate()
        .filter(|(_, row)| row.iter().any(|&x| x != zero))
        .map(|(i, _)| i as u32)
        .collect()
}

impl Column {
    pub(crate) fn floats<const N: usize>(rows: &[[f32; N]]) -> Self {
        Self {
            values: Values::F32(rows.iter().flatten().copied().collect()),
            components: N,
            normalized: false,
        }
    }

    pub(crate) fn rows(&self) -> usize {
        each!(&self.values, v => v.len()) / self.components
    }

    pub(crate) fn component_type(&self) -> ComponentType {
        match self.values {
            Values::I8(_) => ComponentType::I8,
            Values::U8(_) => ComponentType::U8,
            Values::I16(_) => ComponentType::I16,
            Values::U16(_) => ComponentType::U16,
            Values::F32(_) => ComponentType::F32,
        }
    }

    fn component_size(&self) -> usize {
        match self.values {
            Values::I8(_) | Values::U8(_) => 1,
            Values::I16(_) | Values::U16(_) => 2,
            Values::F32(_) => 4,
        }
    }

    /// Bytes of one row, tightly packed.
    pub(crate) fn element_size(&self) -> usize {
        self.component_size() * self.components
    }

    /// The stride of a vertex attribute: a row rounded up to 4 bytes, as glTF wants.
    pub(crate) fn vertex_stride(&self) -> usize {
        self.element_size().div_ceil(4) * 4
    }

    /// Every row, each padded to `stride` bytes.
    pub(crate) fn dense_bytes(&self, stride: usize) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.rows() * stride);
        each!(&self.values, v => dense_of(v, self.components, stride, &mut out));
        out
    }

    /// The rows `rows`, tightly packed (sparse values).
    pub(crate) fn rows_bytes(&self, rows: &[u32]) -> Vec<u8> {
        let mut out = Vec::with_capacity(rows.len() * self.element_size());
        each!(&self.values, v => rows_of(v, self.components, rows, &mut out));
        out
    }

    /// Per-component minimum and maximum as JSON numbers.
    pub(crate) fn bounds(&self) -> (Value, Value) {
        let (lo, hi) = each!(&self.values, v => bounds_of(v, self.components));
        (Value::Array(lo), Value::Array(hi))
    }

    /// The rows with a non-zero component (the vertices a target moves).
    pub(crate) fn moving_rows(&self) -> Vec<u32> {
        each!(&self.values, v => moving_of(v, self.components))
    }
}

/// The scene's quantization grid: a position p is stored as round((p − centre) / step)
/// in SHORT integers, and the node's translation (centre) and uniform scale (step)
/// bring it back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Grid {
    pub(crate) centre: [f32; 3],
    pub(crate) step: f32,
}

/// `x` rounded half away from zero, like `f64::round`, and clamped to ±`limit`; by a
/// truncating conversion, as `round` is a library call on baseline x86-64.
fn round_clamped(x: f64, limit: f64) -> i32 {
    let x = x.clamp(-limit, limit);
    (x + 0.5f64.copysign(x)) as i32
}

fn to_short(x: f64) -> i16 {
    round_clamped(x, 32767.0) as i16
}

impl Grid {
    /// One grid for every position and position delta of the scene: centred on their
    /// bounding box, with a step that fits its half extent and the largest delta in
    /// 2^(bits − 1) − 1 steps (32767 for 16 bits).
    pub(crate) fn of(scene: &Scene<'_>, bits: u8) -> Self {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut largest_delta = 0.0f32;
        for p in scene.meshes.iter().flat_map(|m| &m.primitives) {
            for v in p.positions {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            let largest = p
                .targets
                .par_iter()
                .map(|t| {
                    t.positions
                        .iter()
                        .flatten()
                        .fold(0.0f32, |m, d| m.max(d.abs()))
                })
                .reduce(|| 0.0, f32::max);
            largest_delta = largest_delta.max(largest);
        }
        let centre: [f32; 3] =
            std::array::from_fn(|k| ((f64::from(lo[k]) + f64::from(hi[k])) / 2.0) as f32);
        let half = (0..3)
            .map(|k| {
                (f64::from(hi[k]) - f64::from(centre[k]))
                    .max(f64::from(centre[k]) - f64::from(lo[k]))
            })
            .fold(f64::from(largest_delta), f64::max);
        let steps = f64::from((1u32 << (bits.clamp(2, 16) - 1)) - 1);
        let step = if half > 0.0 && half.is_finite() {
            (half / steps) as f32
        } else {
            1.0
        };
        Self { centre, step }
    }

    pub(crate) fn positions(&self, rows: &[[f32; 3]]) -> Column {
        let per_step = 1.0 / f64::from(self.step);
        let c = self.centre.map(f64::from);
        Column {
            values: Values::I16(
                rows.iter()
                    .flat_map(|v| {
                        (0..3).map(move |k| to_short((f64::from(v[k]) - c[k]) * per_step))
                    })
                    .collect(),
            ),
            components: 3,
            normalized: false,
        }
    }

    pub(crate) fn deltas(&self, rows: &[[f32; 3]]) -> Column {
        let per_step = 1.0 / f64::from(self.step);
        Column {
            values: Values::I16(
                rows.as_flattened()
                    .iter()
                    .map(|&d| to_short(f64::from(d) * per_step))
                    .collect(),
            ),
            components: 3,
            normalized: false,
        }
    }
}

/// The quantizer that takes `x` to `x` · `scale` rounded to a whole multiple of
/// 2^(`full` − `bits`) (a value of `bits` bits kept in a wider integer, so the codec
/// sees zero low bits), then clamped to ±`scale`, so the ends stay within half a step
/// too.
fn coarse(scale: f64, full: u8, bits: u8) -> impl Fn(f32) -> i32 {
    let m = 1i32 << (full - bits.clamp(2, full));
    // `scale / m` is exact (m is a power of two), so `x · per_step` rounds as
    // `x · scale / m` does.
    let per_step = scale / f64::from(m);
    let limit = scale as i32;
    move |x| (round_clamped(f64::from(x) * per_step, scale) * m).clamp(-limit, limit)
}

/// Unit vectors (or deltas of them within [-1, 1]) as normalized BYTE, on a grid of
/// `bits` bits (8: every BYTE value); `None` when a component leaves [-1, 1].
pub(crate) fn normalized_bytes(rows: &[[f32; 3]], bits: u8) -> Option<Column> {
    if rows.as_flattened().iter().any(|x| x.abs() > 1.0) {
        return None;
    }
    let q = coarse(127.0, 8, bits);
    Some(Column {
        values: Values::I8(rows.as_flattened().iter().map(|&x| q(x) as i8).collect()),
        components: 3,
        normalized: true,
    })
}

/// Texture coordinates in [0, 1] as normalized UNSIGNED_SHORT on a grid of `bits`
/// bits (16: every value); `None` when one is outside (it then stays FLOAT: a wider
/// range would need `KHR_texture_transform`).
pub(crate) fn normalized_uvs(rows: &[[f32; 2]], bits: u8) -> Option<Column> {
    if rows.iter().flatten().any(|x| !(0.0..=1.0).contains(x)) {
        return None;
    }
    let q = coarse(65535.0, 16, bits);
    Some(Column {
        values: Values::U16(rows.as_flattened().iter().map(|&x| q(x) as u16).collect()),
        components: 2,
        normalized: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quantizer_rounds_as_scaling_then_dividing_by_the_step_does() {
        // x · scale / m, rounded, for every grid coarseness: the quantizer multiplies by
        // scale / m instead, which must give the same integers (m is a power of two).
        let mut x = -1.0f32;
        let mut values = Vec::new();
        while x <= 1.0 {
            values.extend([x, x.next_up(), x.next_down()]);
            x += 1.0 / 4096.0;
        }
        for (scale, full) in [(127.0, 8u8), (65535.0, 16)] {
            for bits in 2..=full {
                let q = coarse(scale, full, bits);
                let m = 1i32 << (full - bits);
                for &x in &values {
                    let reference = (round_clamped(f64::from(x) * scale / f64::from(m), scale) * m)
                        .clamp(-(scale as i32), scale as i32);
                    assert_eq!(q(x), reference, "x {x}, {bits} of {full} bits");
                }
            }
        }
    }

    #[test]
    fn bytes_follow_the_extension_equations() {
        let c = normalized_bytes(&[[1.0, -1.0, 0.5]], 8).unwrap();
        assert!(matches!(&c.values, Values::I8(v) if v == &[127, -127, 64]));
        assert_eq!((c.element_size(), c.vertex_stride()), (3, 4));
        assert_eq!(c.dense_bytes(4), vec![127, 129, 64, 0]);
        assert!(normalized_bytes(&[[1.5, 0.0, 0.0]], 8).is_none());
        let uv = normalized_uvs(&[[0.0, 1.0]], 16).unwrap();
        assert!(matches!(&uv.values, Values::U16(v) if v == &[0, 65535]));
        assert!(normalized_uvs(&[[-0.1, 0.5]], 16).is_none());
        // Fewer bits: whole multiples of the coarser step, the ends clamped inside.
        let c = normalized_bytes(&[[1.0, -1.0, 0.5]], 6).unwrap();
        assert!(matches!(&c.values, Values::I8(v) if v == &[127, -127, 64]));
        let c = normalized_bytes(&[[0.3, -0.2, 0.0]], 6).unwrap();
        assert!(matches!(&c.values, Values::I8(v) if v == &[40, -24, 0]));
        let uv = normalized_uvs(&[[0.0, 1.0], [0.5, 0.25]], 12).unwrap();
        assert!(matches!(&uv.values, Values::U16(v) if v == &[0, 65535, 32768, 16384]));
    }

    #[test]
    fn moving_rows_and_bounds() {
        let c = Column::floats(&[[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-1.0, 0.0, 0.0]]);
        assert_eq!(c.moving_rows(), vec![1, 2]);
        let (lo, hi) = c.bounds();
        assert_eq!(lo, serde_json::json!([-1.0, 0.0, 0.0]));
        assert_eq!(hi, serde_json::json!([0.0, 2.0, 0.0]));
        assert_eq!(c.rows_bytes(&[2]).len(), 12);
    }
}
