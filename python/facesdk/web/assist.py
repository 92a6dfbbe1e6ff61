"""The marking tool's live help: each mark's residual, the suspect marks, and where each
landmark not yet marked should be in each photo.

:func:`advise` takes the marks as the user has them so far (a ``marks.json`` document,
complete or not) and answers in one JSON-ready dict:

- once the marks are complete (every landmark in two photos, four marks per photo), the
  reconstruction (:func:`facesdk.reconstruct`) gives the residuals, the suspect marks as
  it names them and the reprojection of every unmarked landmark;
- before that, a rough guide: each photo with four marks or more is posed against the
  mean head (perspective PnP), the landmarks marked in two posed photos are
  triangulated, the others taken from the mean head fitted to them, and everything is
  projected into every posed photo. Residuals are shown, no mark is called suspect.

A suggestion is given only where the landmark faces the photo's camera (an ear is not
suggested on the far side of a profile), and inside the photo.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._mesh import similarity
from ..anthropometry import mean_head_points
from ..errors import FaceSdkError
from ..landmarks import LANDMARK_INDEX, LANDMARKS
from ..marks import MIN_MARKS_PER_VIEW, Subject, load_marks
from ..photos import typical_focal_px
from ..reconstruction import head_frame

__all__ = ["advise"]

Array = NDArray[np.float64]

_MEAN_IPD_M = float(
    np.linalg.norm(
        mean_head_points()[LANDMARK_INDEX["left_pupil"]]
        - mean_head_points()[LANDMARK_INDEX["right_pupil"]]
    )
)
#: A landmark is suggested in a photo when the cosine between its outward direction and
#: the direction to the camera is above this (about 105 degrees).
_FACING_COS = -0.25


def _outward(points: Array) -> Array:
    """(14, 3) unit directions in which each landmark faces, from the head frame: the
    ears sideways, the paired face points forward and a little to their side, the nose
    tip and lip centre forward."""
    h = head_frame(points)
    out = np.empty((len(LANDMARKS), 3))
    for i, name in enumerate(LANDMARKS):
        side = (
            -h[0] if name.startswith("right_") else h[0] if name.startswith("left_") else 0 * h[0]
        )
        d = side if "_ear_" in name else h[2] + 0.6 * side
        out[i] = d / np.linalg.norm(d)
    return out


def _suggestions(
    subject: Subject, points: Array, poses: dict[int, tuple[Array, Array, float]]
) -> dict[str, dict[str, list[float]]]:
    outward = _outward(points)
    out: dict[str, dict[str, list[float]]] = {}
    for f, (R, t, focal) in poses.items():
        view = subject.views[f]
        centre = -R.T @ t
        cam = points @ R.T + t
        here: dict[str, list[float]] = {}
        for i, name in enumerate(LANDMARKS):
            if name in view.marks or name in view.hidden or cam[i, 2] <= 0:
                continue
            to_camera = centre - points[i]
            if outward[i] @ to_camera / np.linalg.norm(to_camera) < _FACING_COS:
                continue
            u = focal * cam[i, 0] / cam[i, 2] + view.width / 2.0
            v = focal * cam[i, 1] / cam[i, 2] + view.height / 2.0
            if 0.0 <= u <= view.width and 0.0 <= v <= view.height:
                here[name] = [round(float(u), 2), round(float(v), 2)]
        if here:
            out[str(f)] = here
    return out


def _solved(subject: Subject, complete: Subject, keep: list[int]) -> dict[str, Any]:
    """The help from the reconstruction of ``complete``, the photos ``keep`` of
    ``subject`` (those with four marks or more); the others are posed by direction."""
    from ..reconstruct import reconstruct  # noqa: PLC0415

    rec = reconstruct(complete)
    points = np.asarray(rec.points)
    poses = {
        keep[k]: (np.asarray(p.rotation), np.asarray(p.translation), float(p.focal_px))
        for k, p in enumerate(rec.views)
    }
    poses.update(_posed_by_direction(subject, points, set(poses)))
    suspects = [
        {
            "image": keep[next(k for k, v in enumerate(complete.views) if v.view == s["view"])],
            "view": s["view"],
            "landmark": s["landmark"],
            "residual_px": round(float(s["residual_px"]), 2),
        }
        for s in rec.suspect_marks
    ]
    note = f"solved: {rec.rms_px:.2f} px RMS over the marks it uses"
    if not rec.converged:
        note = "the reconstruction did not converge: check the suspect marks"
    return {
        "state": "solved" if rec.converged else "failed",
        "message": note,
        "rms_px": round(float(rec.rms_px), 3),
        "residuals": {
            str(keep[k]): {n: round(float(r), 2) for n, r in p.residuals_px.items()}
            for k, p in enumerate(rec.views)
        },
        "suspects": suspects,
        "suggestions": _suggestions(subject, points, poses),
    }


#: Where each photo of the guide is taken from, (yaw, pitch) degrees seen from the head
#: (yaw toward the person's left), for photos with too few marks to be posed by them.
_DIRECTIONS = {
    "front": (0.0, 0.0),
    "forehead": (0.0, 32.0),
    "chin": (0.0, -32.0),
    "right": (-75.0, 0.0),
    "left": (75.0, 0.0),
}


def _view_rotation(yaw: float, pitch: float) -> Array:
    """Rows: the camera's x (image right), y (image down), z (forward) in the head
    frame, for a camera at (yaw, pitch) looking at the head."""
    a, b = math.radians(yaw), math.radians(pitch)
    d = np.array([math.sin(a) * math.cos(b), math.sin(b), math.cos(a) * math.cos(b)])
    z = -d
    x = np.cross(np.array([0.0, -1.0, 0.0]), z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def _translation(R: Array, pts: Array, obs: Array, focal: float, size: tuple[int, int]) -> Array:
    """The translation that best projects ``pts`` onto ``obs`` with rotation R: linear,
    (u - cx)(r3·X + tz) = f (r1·X + tx) and likewise for v."""
    cam = pts @ R.T
    du = obs[:, 0] - size[0] / 2.0
    dv = obs[:, 1] - size[1] / 2.0
    A = np.zeros((2 * len(pts), 3))
    b = np.zeros(2 * len(pts))
    A[0::2, 0], A[0::2, 2], b[0::2] = focal, -du, du * cam[:, 2] - focal * cam[:, 0]
    A[1::2, 1], A[1::2, 2], b[1::2] = focal, -dv, dv * cam[:, 2] - focal * cam[:, 1]
    t: Array = np.asarray(np.linalg.lstsq(A, b, rcond=None)[0], np.float64)
    return t


def _posed_by_direction(
    subject: Subject, points: Array, posed: set[int]
) -> dict[int, tuple[Array, Array, float]]:
    """Poses of the photos with two or three marks: the direction the photo's view is
    taken from (searched about it with three marks), the distance from the marks."""
    H = head_frame(points)
    centre = points.mean(axis=0)
    out: dict[int, tuple[Array, Array, float]] = {}
    for f, view in enumerate(subject.views):
        if f in posed or view.view not in _DIRECTIONS or not 2 <= len(view.marks) < 4:
            continue
        idx = [LANDMARK_INDEX[n] for n in view.marks]
        obs = np.array([view.marks[n] for n in view.marks])
        pts = points[idx] - centre
        focal = _focal(view)
        yaw0, pitch0 = _DIRECTIONS[view.view]
        grid = [(0.0, 0.0)]
        if len(idx) == 3:
            grid = [(dy, dp) for dy in range(-30, 31, 5) for dp in range(-20, 21, 5)]
        best: tuple[float, Array, Array] | None = None
        for dy, dp in grid:
            R = _view_rotation(yaw0 + dy, pitch0 + dp) @ H
            t = _translation(R, pts, obs, focal, (view.width, view.height))
            cam = pts @ R.T + t
            if np.any(cam[:, 2] <= 0):
                continue
            uv = focal * cam[:, :2] / cam[:, 2:3] + np.array([view.width, view.height]) / 2.0
            err = float(np.sum((uv - obs) ** 2))
            if best is None or err < best[0]:
                best = (err, R, t - R @ centre)
        if best is not None:
            out[f] = (best[1], best[2], focal)
    return out


def _focal(view: Any) -> float:
    """The photo's focal length, or a phone's, as the reconstruction starts from."""
    if view.focal_px is not None:
        return float(view.focal_px)
    return typical_focal_px(view.width, view.height)


def _pnp(model: Array, obs: Array, focal: float, size: tuple[int, int]) -> tuple[Array, Array]:
    import cv2  # noqa: PLC0415

    K = np.array([[focal, 0, size[0] / 2.0], [0, focal, size[1] / 2.0], [0, 0, 1]])
    ok, rvec, tvec = cv2.solvePnP(
        model.reshape(-1, 1, 3), obs.reshape(-1, 1, 2), K, None, flags=cv2.SOLVEPNP_SQPNP
    )
    if not ok:
        raise FaceSdkError("no pose")
    R: Array = np.asarray(cv2.Rodrigues(rvec)[0], np.float64)
    return R, np.asarray(tvec, np.float64).reshape(3)


def _triangulate(rays: list[tuple[Array, Array]]) -> Array:
    """The point nearest (least squares) to camera rays given as (centre, direction)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for c, d in rays:
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    out: Array = np.asarray(np.linalg.solve(A, b), np.float64)
    return out


def _rough(subject: Subject) -> dict[str, Any]:
    obs = subject.observations()
    marked = ~np.isnan(obs[..., 0])
    posable = [f for f in range(len(subject.views)) if marked[f].sum() >= MIN_MARKS_PER_VIEW]
    if not posable:
        return {
            "state": "waiting",
            "message": f"mark {MIN_MARKS_PER_VIEW} landmarks on a photo to get suggestions",
            "residuals": {},
            "suspects": [],
            "suggestions": {},
        }
    points = mean_head_points() * (subject.ipd_mm / 1000.0 / _MEAN_IPD_M)
    poses: dict[int, tuple[Array, Array, float]] = {}
    for _round in range(3):
        poses = {}
        for f in posable:
            view = subject.views[f]
            focal = _focal(view)
            try:
                R, t = _pnp(points[marked[f]], obs[f][marked[f]], focal, (view.width, view.height))
            except Exception:
                continue
            poses[f] = (R, t, focal)
        tri = np.full((len(LANDMARKS), 3), np.nan)
        for n in range(len(LANDMARKS)):
            rays = []
            for f, (R, t, focal) in poses.items():
                if marked[f, n]:
                    v = subject.views[f]
                    x = np.array(
                        [
                            (obs[f, n, 0] - v.width / 2) / focal,
                            (obs[f, n, 1] - v.height / 2) / focal,
                            1.0,
                        ]
                    )
                    d = R.T @ x
                    rays.append((-R.T @ t, d / np.linalg.norm(d)))
            if len(rays) >= 2:
                tri[n] = _triangulate(rays)
        known = ~np.isnan(tri[:, 0])
        if known.sum() < 4:
            break
        s, R_, t_ = similarity(points[known], tri[known])
        points = np.asarray(np.where(known[:, None], tri, s * points @ R_.T + t_), np.float64)
    residuals: dict[str, dict[str, float]] = {}
    for f, (R, t, focal) in poses.items():
        v = subject.views[f]
        cam = points @ R.T + t
        uv = focal * cam[:, :2] / cam[:, 2:3] + np.array([v.width / 2.0, v.height / 2.0])
        residuals[str(f)] = {
            name: round(float(np.linalg.norm(uv[i] - obs[f, i])), 2)
            for i, name in enumerate(LANDMARKS)
            if marked[f, i]
        }
    poses.update(_posed_by_direction(subject, points, set(poses)))
    short = [n for i, n in enumerate(LANDMARKS) if marked[:, i].sum() < 2]
    needs = f"{len(short)} landmark(s) need a second photo" if short else "every landmark has 2"
    return {
        "state": "partial",
        "message": f"rough guide from the mean head: {needs}",
        "residuals": residuals,
        "suspects": [],
        "suggestions": _suggestions(subject, points, poses),
    }


def advise(doc: dict[str, Any], base_dir: str | Path) -> dict[str, Any]:
    """The live help for a marks document as the user has it so far.

    Returns a dict with ``state`` (``"waiting"``, ``"partial"``, ``"solved"`` or
    ``"failed"``), ``message``, ``residuals`` (image index → landmark → pixels),
    ``suspects`` (``{"image", "view", "landmark", "residual_px"}``) and ``suggestions``
    (image index → landmark → ``[x, y]``).

    Raises
    ------
    MarksError
        The document is malformed (a field, not its incompleteness).
    """
    subject = load_marks(doc, base_dir=base_dir, complete=False)
    keep = [f for f, v in enumerate(subject.views) if len(v.marks) >= MIN_MARKS_PER_VIEW]
    images = doc["images"]
    try:
        complete = load_marks({**doc, "images": [images[f] for f in keep]}, base_dir=base_dir)
    except FaceSdkError:
        return _rough(subject)
    try:
        return _solved(subject, complete, keep)
    except FaceSdkError as exc:
        out = _rough(subject)
        out["state"] = "failed"
        out["message"] = str(exc).removeprefix("<dict>: ")
        return out
