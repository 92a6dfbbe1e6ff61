//! Global adaptation of the generic head to a person's feature points (paper §2.2).

use glam::{DMat3, DVec3};

use crate::RigError;

/// The five feature points the global adaptation uses, in the head frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FivePoints {
    /// r1: top of the right ear.
    pub right_ear_top: DVec3,
    /// r2: top of the left ear.
    pub left_ear_top: DVec3,
    /// f1: inner end of the right eyebrow.
    pub right_eyebrow_inner: DVec3,
    /// f2: inner end of the left eyebrow.
    pub left_eyebrow_inner: DVec3,
    /// b: centre of the lips.
    pub lip_center: DVec3,
}

/// The affine map `X' = linear · (X − source_anchor) + target_anchor` of §2.2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalFit {
    /// Rotation and per-axis scale together: `target_frameᵀ · diag(scale) · source_frame`.
    pub linear: DMat3,
    /// The generic head's eyebrow mid-point.
    pub source_anchor: DVec3,
    /// The person's eyebrow mid-point.
    pub target_anchor: DVec3,
    /// Scale factors along the target frame's axes: ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio.
    pub scale: DVec3,
    /// The rotation that aligns V with v and U's plane with u's.
    pub rotation: DMat3,
}

impl GlobalFit {
    /// Maps one point.
    #[must_use]
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.linear * (p - self.source_anchor) + self.target_anchor
    }
}

struct Frame {
    /// Rows: x (right ear to left ear, made orthogonal to y), y (lip centre to eyebrow
    /// mid-point), z = x × y out of the face; as matrix columns, so `axes.transpose() * p`
    /// expresses p in the frame.
    axes: DMat3,
    u: DVec3,
    v: DVec3,
    w: DVec3,
    anchor: DVec3,
}

fn frame(p: &FivePoints, which: &'static str) -> Result<Frame, RigError> {
    let brow = 0.5 * (p.right_eyebrow_inner + p.left_eyebrow_inner);
    let ears = 0.5 * (p.right_ear_top + p.left_ear_top);
    let u = p.left_ear_top - p.right_ear_top;
    let v = brow - p.lip_center;
    let w = brow - ears;
    let y = v.try_normalize().ok_or(RigError::DegenerateLandmarks {
        which,
        why: "the lip centre and the eyebrows coincide",
    })?;
    let x = (u - y * u.dot(y))
        .try_normalize()
        .ok_or(RigError::DegenerateLandmarks {
            which,
            why: "the ear tops are aligned with the lip-to-eyebrow direction",
        })?;
    let z = x.cross(y);
    if !(u.is_finite() && v.is_finite() && w.is_finite()) {
        return Err(RigError::DegenerateLandmarks {
            which,
            why: "a point is not finite",
        });
    }
    Ok(Frame {
        axes: DMat3::from_cols(x, y, z),
        u,
        v,
        w,
        anchor: brow,
    })
}

/// The global adaptation of §2.2: rotate so V aligns with v (and U's plane with u's),
/// scale along the person's axes by ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio, and translate
/// so the eyebrow mid-points coincide.
///
/// The printed depth factor (‖w‖² − ‖v‖²)^½ / ‖W‖ is imaginary for human proportions;
/// facesdk reads it as the ratio of the depth extents: the component of w orthogonal
/// to the u–v plane over the same component of W.
///
/// # Errors
/// [`RigError::DegenerateLandmarks`] when either set of points spans no frame or has
/// no depth.
pub fn global_fit(generic: &FivePoints, person: &FivePoints) -> Result<GlobalFit, RigError> {
    let g = frame(generic, "generic head")?;
    let t = frame(person, "reconstruction")?;
    let depth_g = g.w.dot(g.axes.z_axis).abs();
    let depth_t = t.w.dot(t.axes.z_axis).abs();
    if depth_g <= 1e-9 * g.v.length() {
        return Err(RigError::DegenerateLandmarks {
            which: "generic head",
            why: "the ears and eyebrows have no depth",
        });
    }
    if depth_t <= 1e-9 * t.v.length() {
        return Err(RigError::DegenerateLandmarks {
            which: "reconstruction",
            why: "the ears and eyebrows have no depth",
        });
    }
    let scale = DVec3::new(
        t.u.length() / g.u.length(),
        t.v.length() / g.v.length(),
        depth_t / depth_g,
    );
    let rotation = t.axes * g.axes.transpose();
    let linear = t.axes * DMat3::from_diagonal(scale) * g.axes.transpose();
    Ok(GlobalFit {
        linear,
        source_anchor: g.anchor,
        target_anchor: t.anchor,
        scale,
        rotation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn mean_head() -> FivePoints {
        FivePoints {
            right_ear_top: DVec3::new(-72.0, 8.0, -88.0),
            left_ear_top: DVec3::new(72.0, 8.0, -88.0),
            right_eyebrow_inner: DVec3::new(-12.0, 22.0, 7.0),
            left_eyebrow_inner: DVec3::new(12.0, 22.0, 7.0),
            lip_center: DVec3::new(0.0, -71.0, 8.0),
        }
    }

    fn map(p: &FivePoints, f: impl Fn(DVec3) -> DVec3) -> FivePoints {
        FivePoints {
            right_ear_top: f(p.right_ear_top),
            left_ear_top: f(p.left_ear_top),
            right_eyebrow_inner: f(p.right_eyebrow_inner),
            left_eyebrow_inner: f(p.left_eyebrow_inner),
            lip_center: f(p.lip_center),
        }
    }

    #[test]
    fn recovers_a_rotated_stretched_moved_head() {
        let g = mean_head();
        let gf = frame(&g, "g").unwrap();
        let rot = DQuat::from_euler(glam::EulerRot::YXZ, 0.4, -0.2, 0.1);
        let s = DVec3::new(1.1, 0.9, 1.25);
        let shift = DVec3::new(3.0, -2.0, 40.0);
        // Stretch along the generic head's own axes, then rotate and move.
        let truth = |p: DVec3| {
            rot * (gf.axes * (s * (gf.axes.transpose() * (p - gf.anchor)))) + gf.anchor + shift
        };
        let t = map(&g, truth);
        let fit = global_fit(&g, &t).unwrap();
        assert!((fit.scale - s).length() < 1e-12, "{}", fit.scale);
        for p in [DVec3::ZERO, DVec3::new(10.0, -30.0, 25.0), g.lip_center] {
            assert!((fit.apply(p) - truth(p)).length() < 1e-9);
        }
        // The properties the paper names: V along v, eyebrow mid-points together.
        let v_mapped =
            fit.rotation * (0.5 * (g.right_eyebrow_inner + g.left_eyebrow_inner) - g.lip_center);
        let v_target = 0.5 * (t.right_eyebrow_inner + t.left_eyebrow_inner) - t.lip_center;
        assert!(v_mapped.normalize().dot(v_target.normalize()) > 1.0 - 1e-12);
        let brow = 0.5 * (g.right_eyebrow_inner + g.left_eyebrow_inner);
        assert!(
            (fit.apply(brow) - 0.5 * (t.right_eyebrow_inner + t.left_eyebrow_inner)).length()
                < 1e-9
        );
        assert!((fit.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_points_are_errors() {
        let g = mean_head();
        let mut flat = g;
        flat.lip_center = 0.5 * (g.right_eyebrow_inner + g.left_eyebrow_inner);
        assert!(matches!(
            global_fit(&g, &flat),
            Err(RigError::DegenerateLandmarks {
                which: "reconstruction",
                ..
            })
        ));
        let mut no_depth = g;
        for p in [&mut no_depth.right_ear_top, &mut no_depth.left_ear_top] {
            p.z = 7.0;
            p.y = 22.0;
        }
        no_depth.lip_center.z = 7.0;
        assert!(matches!(
            global_fit(&no_depth, &g),
            Err(RigError::DegenerateLandmarks {
                which: "generic head",
                ..
            })
        ));
    }
}
