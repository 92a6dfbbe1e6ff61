"""Adaptation of the generic head to a person (Erdem, §2.2 and §2.4).

:func:`local_adaptation` is §2.4 used for personalization: the control nodes move so
that the geometry mesh's landmarks land on the person's, and the geometry follows
through the attachment.

:func:`global_adaptation` is §2.2: from the ear tops r1, r2, the inner eyebrow ends f1,
f2 and the lip centre b of both heads it rotates the generic head so that V aligns with
v (and U's plane with u's), scales it along the person's axes by ‖u‖/‖U‖, ‖v‖/‖V‖ and
the depth ratio, and moves it so that the eyebrow mid-points coincide.

The depth factor prints in the paper as (‖w‖² − ‖v‖²)^½ / ‖W‖, which is imaginary for
human proportions (‖w‖ < ‖v‖); facesdk reads it as the ratio of the depth extents: the
component of w orthogonal to the u–v plane over the same component of W.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._arrays import check_int, check_number, numbers, points, triangles, vector
from .errors import AdaptationError
from .head import SurfaceMesh, generic_head
from .head.mesh import MM, vertex_normals
from .head.shape import EYE_RADIUS
from .landmarks import LANDMARK_INDEX, LANDMARKS
from .model import FaceModel
from .rig import Attachment, attach, deform

__all__ = ["GlobalFit", "LocalFit", "adapt", "global_adaptation", "local_adaptation"]

Array = NDArray[np.float64]
_FIVE = ("right_ear_top", "left_ear_top", "right_eyebrow_inner", "left_eyebrow_inner", "lip_center")


@dataclass(frozen=True)
class GlobalFit:
    """``X' = linear @ (X − source_anchor) + target_anchor`` (§2.2).

    Attributes
    ----------
    linear : (3, 3) float64
        Rotation and per-axis scale together.
    rotation : (3, 3) float64
        The rotation alone (V onto v, U's plane onto u's).
    scale : (3,) float64
        ‖u‖/‖U‖, ‖v‖/‖V‖ and the depth ratio, along the person's axes.
    source_anchor, target_anchor : (3,) float64
        The eyebrow mid-points of the generic head and of the person.
    """

    linear: Array
    rotation: Array
    scale: Array
    source_anchor: Array
    target_anchor: Array

    def apply(self, points: ArrayLike) -> Array:
        """Map (n, 3) points of the generic head."""
        p = np.asarray(points, dtype=np.float64)
        out: Array = (p - self.source_anchor) @ self.linear.T + self.target_anchor
        return out


def _five(points: ArrayLike | Mapping[str, ArrayLike], name: str) -> Array:
    if isinstance(points, Mapping):
        missing = [n for n in _FIVE if n not in points]
        if missing:
            raise AdaptationError(f"{name}: missing {', '.join(missing)}")
        arr = np.array([vector(points[n], f"{name}[{n!r}]", AdaptationError) for n in _FIVE])
    else:
        full = numbers(points, name, AdaptationError)
        if full.shape != (len(LANDMARKS), 3):
            raise AdaptationError(
                f"{name}: expected the 14 landmarks as shape (14, 3), got {full.shape}"
            )
        arr = full[[LANDMARK_INDEX[n] for n in _FIVE]]
    if arr.shape != (5, 3) or not np.isfinite(arr).all():
        raise AdaptationError(f"{name}: the five points must be finite 3-vectors")
    return np.ascontiguousarray(arr)


def global_adaptation(
    generic: ArrayLike | Mapping[str, ArrayLike], person: ArrayLike | Mapping[str, ArrayLike]
) -> GlobalFit:
    """The §2.2 transform taking the generic head's feature points to the person's.

    Parameters
    ----------
    generic, person
        (14, 3) arrays in :data:`facesdk.LANDMARKS` order, or mappings from landmark
        name to point (only the ear tops, inner eyebrow ends and lip centre are used).

    Raises
    ------
    AdaptationError
        When either set of points is degenerate (coincident, aligned, or flat).
    """
    fit = _core.global_fit(_five(generic, "generic"), _five(person, "person"))
    return GlobalFit(
        linear=fit.linear,
        rotation=fit.rotation,
        scale=fit.scale,
        source_anchor=fit.source_anchor,
        target_anchor=fit.target_anchor,
    )


@dataclass(frozen=True)
class LocalFit:
    """The result of :func:`local_adaptation`.

    Attributes
    ----------
    control_vertices : (K, 3) float64
        The moved control nodes.
    geometry_vertices : (L, 3) float32
        The geometry mesh they produce (§2.4).
    landmark_error : (n, 3) float64
        Where each landmark ends up minus its target.
    iterations : int
    """

    control_vertices: Array
    geometry_vertices: NDArray[np.float32]
    landmark_error: Array
    iterations: int

    @property
    def rms_error(self) -> float:
        """RMS distance of the landmarks from their targets."""
        return float(np.sqrt(np.mean(np.sum(self.landmark_error**2, axis=1))))


def _spline(centres: Array, values: Array, ridge: float) -> tuple[Array, Array]:
    """The 3-D biharmonic spline through ``values`` at ``centres``:
    ``f(x) = Σ_l w_l |x − c_l| + a₀ + A x``, the interpolant of least bending energy
    ``∫ |∇²f|²`` over space (Duchon 1977; used for surfaces by Carr et al. 2001).
    ``ridge`` (in metres) relaxes interpolation to smoothing. Returns the weights
    (n, 3) and the affine part (4, 3)."""
    n = len(centres)
    phi = np.linalg.norm(centres[:, None] - centres[None], axis=2) + ridge * np.eye(n)
    poly = np.hstack([np.ones((n, 1)), centres])
    system = np.block([[phi, poly], [poly.T, np.zeros((4, 4))]])
    rhs = np.vstack([values, np.zeros((4, 3))])
    solution = np.linalg.lstsq(system, rhs, rcond=None)[0]
    return solution[:n], solution[n:]


def _spline_at(points: Array, *, centres: Array, weights: Array, affine: Array) -> Array:
    distance = np.linalg.norm(points[:, None] - centres[None], axis=2)
    out: Array = distance @ weights + affine[0] + points @ affine[1:]
    return out


def local_adaptation(
    attachment: Attachment,
    control_vertices: ArrayLike,
    landmark_nodes: ArrayLike,
    landmark_weights: ArrayLike,
    targets: ArrayLike,
    *,
    smoothness: float = 1e-3,
    tolerance_m: float = 1e-5,
    max_iterations: int = 12,
) -> LocalFit:
    """Move the control nodes so the mesh's landmarks land on their targets (§2.4).

    Each landmark is a point of the geometry mesh, ``Σ_j landmark_weights[l, j] ·
    Q[landmark_nodes[l, j]]`` (a vertex, or a triangle with barycentric weights). The
    control nodes move by a smooth field of space: the 3-D biharmonic spline that takes
    each landmark from where it is to its target (the field of least bending energy,
    an affine part plus ``Σ w_l |x − x_l|``). A field of position, not of the control
    mesh's graph, bends as little across a small control triangle as across a large
    one, so no triangle is squeezed over. The geometry follows through the
    attachment; since a landmark moves with the control corners around it, not exactly
    with the field at its own point, the step repeats on the actual deformation until
    every landmark is within ``tolerance_m``.

    Parameters
    ----------
    attachment
        From :func:`facesdk.attach` of the geometry mesh to this control mesh.
    control_vertices : (K, 3)
    landmark_nodes : (n, 3) int
    landmark_weights : (n, 3) float
    targets : (n, 3) float
        Where the landmarks must go, in the mesh's frame.
    smoothness
        Relaxation of each step's spline, relative to the landmarks' mean spacing
        (≥ 0; larger values take smaller, smoother steps and more of them).

    Raises
    ------
    AdaptationError
        Bad arrays, or targets the control mesh cannot reach.
    """
    if not isinstance(attachment, Attachment):
        raise AdaptationError(
            f"attachment: expected an Attachment, got {type(attachment).__name__}"
        )
    control = points(control_vertices, "control_vertices", AdaptationError, dtype=np.float64)
    if control.shape[0] != attachment.control_nodes:
        raise AdaptationError(
            f"control_vertices: expected shape ({attachment.control_nodes}, 3), got {control.shape}"
        )
    goal = points(targets, "targets", AdaptationError, dtype=np.float64)
    n = goal.shape[0]
    weights = points(landmark_weights, "landmark_weights", AdaptationError, dtype=np.float64)
    nodes = triangles(landmark_nodes, len(attachment), "landmark_nodes", AdaptationError)
    if nodes.shape != (n, 3) or weights.shape != (n, 3):
        raise AdaptationError(
            "landmark_nodes, landmark_weights and targets must all have shape (n, 3); got "
            f"{nodes.shape}, {weights.shape}, {goal.shape}"
        )
    check_number(smoothness, "smoothness", AdaptationError, low=0.0)
    check_number(tolerance_m, "tolerance_m", AdaptationError, low=0.0, low_open=True)
    check_int(max_iterations, "max_iterations", AdaptationError, low=1, high=1000)
    current = control.copy()

    def landmarks() -> Array:
        at: Array = np.einsum(
            "lj,ljk->lk", weights, deform(attachment, current)[nodes].astype(np.float64)
        )
        return at

    def move(field: Callable[[Array], Array]) -> None:
        nonlocal current
        current = current + field(current)

    iterations = _follow_spline(
        goal,
        landmarks,
        move,
        smoothness=smoothness,
        tolerance_m=tolerance_m,
        max_iterations=max_iterations,
    )
    geometry = deform(attachment, current)
    at = np.einsum("lj,ljk->lk", weights, geometry[nodes].astype(np.float64))
    return LocalFit(current, geometry, at - goal, iterations)


def _follow_spline(
    targets: Array,
    landmarks: Callable[[], Array],
    move: Callable[[Callable[[Array], Array]], None],
    *,
    smoothness: float,
    tolerance_m: float,
    max_iterations: int,
) -> int:
    """Repeat: find the landmarks (``landmarks()``), fit the biharmonic spline field
    taking them to ``targets`` (relaxed by ``smoothness`` times their mean spacing) and
    ``move`` the meshes by it, until every landmark is within ``tolerance_m``. A
    landmark moves with its triangle's corners (or control triangle), not with the
    field at its own point, hence the repetition. Returns the passes made."""
    n = len(targets)
    for iteration in range(1, max_iterations + 1):
        at = landmarks()
        residual = targets - at
        if np.abs(residual).max() <= tolerance_m:
            return iteration
        spacing = np.linalg.norm(at[:, None] - at[None], axis=2).sum() / max(n * (n - 1), 1)
        w, affine = _spline(at, residual, smoothness * spacing)
        move(functools.partial(_spline_at, centres=at, weights=w, affine=affine))
    return max_iterations


def _spline_adaptation(
    geometry: Array,
    others: list[Array],
    nodes: NDArray[np.int64],
    weights: Array,
    targets: Array,
    *,
    tolerance_m: float = 1e-6,
    max_iterations: int = 8,
) -> tuple[Array, list[Array]]:
    """Moves the skin, and with it ``others`` (control mesh, mouth), by the biharmonic
    spline field that takes the skin's landmarks onto ``targets``."""
    geometry = geometry.copy()
    others = [o.copy() for o in others]

    def move(field: Callable[[Array], Array]) -> None:
        for part in (geometry, *others):
            np.add(part, field(part), out=part)

    _follow_spline(
        targets,
        lambda: np.einsum("lj,ljk->lk", weights, geometry[nodes]),
        move,
        smoothness=0.0,
        tolerance_m=tolerance_m,
        max_iterations=max_iterations,
    )
    return geometry, others


def adapt(
    reconstruction: Any,
    *,
    detail: str = "default",
    photos: Mapping[str, NDArray[np.uint8]] | None = None,
    masks: Mapping[str, NDArray[Any]] | None = None,
    outlines: bool = True,
    stereo: bool = True,
) -> FaceModel:
    """The generic head adapted to a person's reconstructed feature points (§2.2–2.4).

    1. Global adaptation (§2.2) of the whole head: skin, control mesh and eyes.
    2. Local adaptation (§2.4): skin and control mesh move together by one smooth
       field of space, the biharmonic spline that takes the skin's landmarks onto the
       reconstructed points (the pupils' skin points land just behind the
       reconstructed pupils, as on the generic head); the eyeballs follow their sockets.
    3. Attachment (§2.3) of the adapted skin to the adapted control mesh, which is what
       expressions then move.

    Moving the skin by the field itself, rather than through the control triangles as
    :func:`local_adaptation` does, keeps it as smooth as the field: the rig
    interpolates displacements linearly across each control triangle, which shows as
    faint creases along the control edges wherever the field bends, and can fold skin
    that sits in a crease several millimetres off the control mesh.

    Parameters
    ----------
    reconstruction
        A :class:`~facesdk.Reconstruction`, or a (14, 3) array of points in metres.
    detail
        Resolution of the generic head (``"default"`` or ``"high"``).
    photos, masks
        RGB photos (and the user's own person masks) by view name: with either, the
        head is also fitted to the person's outline in each photo
        (:mod:`facesdk.silhouette`), the 14 landmarks held; ``reconstruction`` must
        then be a :class:`~facesdk.Reconstruction` (its cameras). The report is the
        model's ``outlines``.
    outlines, stereo
        With photos: fit the outlines (above), and then the face's surface to where
        the photos agree (:mod:`facesdk.stereo`; photos of at most
        :data:`facesdk.stereo.WORK_SIDE` pixels suffice), the landmarks held. The
        report is the model's ``surface``.

    Returns
    -------
    FaceModel
    """
    from .head import DETAILS  # noqa: PLC0415

    if not isinstance(detail, str) or detail not in DETAILS:
        raise AdaptationError(f"detail: expected one of {', '.join(DETAILS)}, got {detail!r:.60}")
    person = numbers(
        getattr(reconstruction, "points", reconstruction), "reconstruction", AdaptationError
    )
    if person.shape != (len(LANDMARKS), 3) or not np.isfinite(person).all():
        raise AdaptationError(
            f"reconstruction: expected 14 finite points (14, 3), got {person.shape}"
        )
    head = generic_head(detail=detail)
    generic_points = head.landmark_points().copy()
    pupil_idx = {s: LANDMARK_INDEX[f"{s}_pupil"] for s in ("right", "left")}
    for side, i in pupil_idx.items():
        generic_points[i] = head.pupils[side]  # compare pupils with pupils
    fit = global_adaptation(generic_points, person)
    geometry = fit.apply(head.geometry.vertices)
    control = fit.apply(head.control_vertices)
    nodes = np.array(
        [head.geometry.faces[head.landmarks[n].triangle] for n in LANDMARKS], dtype=np.int64
    )
    weights = np.array([head.landmarks[n].weights for n in LANDMARKS], dtype=np.float64)
    targets = person.copy()
    for side, i in pupil_idx.items():
        # The skin landmark sits behind the pupil by the generic head's offset, mapped.
        offset = np.asarray(head.landmarks[f"{side}_pupil"].position) - np.asarray(
            head.pupils[side]
        )
        targets[i] = person[i] + fit.linear @ offset
    mouth_names = list(head.mouth)
    geometry, moved_others = _spline_adaptation(
        geometry,
        [control, *(fit.apply(head.mouth[n].vertices) for n in mouth_names)],
        nodes,
        weights,
        targets,
    )
    outlines_fit = None
    if (photos or masks) and outlines:
        geometry, moved_others, outlines_fit = _fit_outlines(
            reconstruction, head, geometry, moved_others, nodes, weights, targets, photos, masks
        )
    surface = None
    if photos and stereo:
        geometry, moved_others, surface = _fit_surface(
            reconstruction, head, geometry, moved_others, nodes, weights, targets, photos
        )
    control = moved_others[0]
    mouth = {
        name: SurfaceMesh(
            mv.astype(np.float32),
            head.mouth[name].faces,
            vertex_normals(mv, head.mouth[name].faces, np.zeros((0, 2), np.int64)).astype(
                np.float32
            ),
            head.mouth[name].uvs,
        )
        for name, mv in zip(mouth_names, moved_others[1:], strict=True)
    }
    moved = geometry.astype(np.float32)
    eyes = {}
    landmarks = {
        n: np.einsum("j,jk->k", weights[i], moved[nodes[i]].astype(np.float64))
        for i, n in enumerate(LANDMARKS)
    }
    for side, i in pupil_idx.items():
        # Each eyeball keeps its size and turns with the head; it moves with its socket.
        socket_shift = landmarks[f"{side}_pupil"] - targets[i]
        pupil_new = person[i] + socket_shift
        for part in ("sclera", "iris", "pupil"):
            eye = head.eyes[f"{side}_{part}"]
            v = (eye.vertices - np.asarray(head.pupils[side])) @ fit.rotation.T + pupil_new
            eyes[f"{side}_{part}"] = SurfaceMesh(
                v.astype(np.float32),
                eye.faces,
                (eye.normals @ fit.rotation.T).astype(np.float32),
                eye.uvs,
            )
        landmarks[f"{side}_pupil"] = pupil_new
    moved, control = _drape_lids(head, moved, control, eyes)
    att = attach(
        moved,
        control,
        head.control_faces,
        node_sides=head.node_sides,
        triangle_sides=head.control_sides,
        welds=head.control_cut,
    )
    skin = SurfaceMesh(
        moved,
        head.geometry.faces,
        vertex_normals(moved, head.geometry.faces, np.concatenate([head.seam, head.slit])).astype(
            np.float32
        ),
        head.geometry.uvs,
    )
    return FaceModel(
        geometry=skin,
        control_vertices=control.astype(np.float32),
        control_faces=head.control_faces,
        attachment=att,
        landmarks=landmarks,
        landmark_nodes=nodes,
        landmark_weights=weights,
        eyes=eyes,
        regions=head.regions,
        boundary=head.boundary,
        parts=head.parts,
        mouth=mouth,
        seam=head.seam,
        attach_sides=(head.node_sides, head.control_sides),
        outlines=outlines_fit,
        surface=surface,
    )


#: How far (mm) beyond the generic eyeball the lids' corrections reach (tapering off
#: beyond the first), and the Jacobi passes that spread them smoothly over that skin.
DRAPE_REACH_MM, DRAPE_FULL_MM = 9.0, 5.0
DRAPE_PASSES = 150
DRAPE_TOLERANCE_MM = 0.01


def _drape_lids(
    head: Any, skin: NDArray[np.float32], control: Array, eyes: dict[str, SurfaceMesh]
) -> tuple[NDArray[np.float32], Array]:
    """The skin around each eye laid over its eyeball as the generic head's is.

    An eyeball keeps its size while the head around it is scaled along each axis and
    bent by the adaptation, so its lids may pass into it: the white of the eye then
    shows through them. Each lid vertex (outside the generic eyeball, and outside the
    eye's opening and its margins) is kept at least as far outside the adapted eyeball
    as it was outside the generic one, up to the lid's thickness. The corrections are
    outward and radial from the eyeball's centre, spread over the skin around them so
    that no crease shows (never pushing out the skin of the opening, which lies behind
    the eyeball), and taper off to nothing :data:`DRAPE_REACH_MM` beyond the generic
    eyeball; each control node (a skin vertex) moves to exactly where its vertex does.
    Unchanged where nothing is wrong.
    """
    from ._mesh import fit_sphere  # noqa: PLC0415
    from .head.shape import LID_MARGIN, LID_THICKNESS, fissure  # noqa: PLC0415

    rest = np.asarray(head.geometry.vertices, np.float64)
    v = np.asarray(skin, np.float64)
    faces = np.asarray(head.geometry.faces, np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = len(v)
    degree = np.bincount(edges.ravel(), minlength=n).astype(np.float64)
    push = np.zeros(n)
    direction = np.zeros_like(v)
    for side in ("right", "left"):
        c0, r0 = fit_sphere(np.asarray(head.eyes[f"{side}_sclera"].vertices, np.float64))
        c1, r1 = fit_sphere(np.asarray(eyes[f"{side}_sclera"].vertices, np.float64))
        before = (np.linalg.norm(rest - c0, axis=1) - r0) / MM
        near = np.flatnonzero((before < DRAPE_REACH_MM) & ((rest - c0) @ _FORWARD > -0.3 * r0))
        rel = v[near] - c1
        dist = np.linalg.norm(rel, axis=1)
        after = (dist - r1) / MM
        b = before[near]
        # The skin in the eye's opening and at its margins (on the eyeball or beyond it
        # at the corners) is no lid: it stays.
        mm = rest[near] / MM
        upper, lower = fissure(np.abs(mm[:, 0]))
        in_opening = (mm[:, 1] < upper + LID_MARGIN) & (mm[:, 1] > lower - LID_MARGIN)
        b = np.where(in_opening, np.minimum(b, 0.0), b)
        # Outward only, and only where the skin lay outside: what is clear enough (to
        # within the float noise of the meshes) stays.
        deficit = np.minimum(b, LID_THICKNESS) - after
        low = np.where(b > 0.3, np.where(deficit > DRAPE_TOLERANCE_MM, deficit, 0.0), -np.inf)
        high = np.where(b < -0.3, 0.0, np.inf)
        if not (low > 0).any():
            continue
        # A field within the bounds at every vertex and smooth between them, zero
        # beyond the reach: start from the bounds and let the passes spread them over
        # the skin near the eye (its neighbours beyond count as zero), then taper it
        # off toward the reach so that it ends without a kink.
        local = np.full(n, -1)
        local[near] = np.arange(len(near))
        e = local[edges[(local[edges[:, 0]] >= 0) | (local[edges[:, 1]] >= 0)]]
        into, fro = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
        keep = into >= 0
        into, fro = into[keep], fro[keep]
        deg = degree[near]
        p = np.clip(np.zeros(len(near)), low, high)
        for _ in range(DRAPE_PASSES):
            padded = np.append(p, 0.0)  # index -1: a neighbour beyond the reach
            total = np.bincount(into, padded[fro], len(near))
            p = np.clip(total / np.maximum(deg, 1.0), low, high)
        taper = np.clip((DRAPE_REACH_MM - before[near]) / (DRAPE_REACH_MM - DRAPE_FULL_MM), 0, 1)
        p = np.maximum(p * taper * taper * (3.0 - 2.0 * taper), np.maximum(low, 0.0))
        # Its last micrometres are left out: the skin there stays exactly where it was.
        p[p < DRAPE_TOLERANCE_MM / 10] = 0.0
        push[near] += p
        direction[near] = rel / np.maximum(dist, 1e-12)[:, None]
    if not push.any():
        return skin, control
    out = (v + (push * MM)[:, None] * direction).astype(np.float32)
    # Every control node is a skin vertex of the generic head: it moves with it, to
    # exactly where the skin vertex now is.
    index = _control_vertices_on_skin(head)
    moved = push[index] != 0.0
    control = control.copy()
    control[moved] = out[index[moved]]
    return out, control


#: The generic head looks along +Z.
_FORWARD = np.array([0.0, 0.0, 1.0])


def _control_vertices_on_skin(head: Any) -> NDArray[np.int64]:
    """The skin vertex each control node of the generic head is (they are picked from
    the skin's grid)."""
    kept = _ON_SKIN.get(id(head))
    if kept is not None and kept[0] is head:
        return kept[1]
    skin = np.ascontiguousarray(np.asarray(head.geometry.vertices, np.float32))
    control = np.ascontiguousarray(np.asarray(head.control_vertices, np.float32))
    rows = {row.tobytes(): i for i, row in enumerate(skin)}
    found = np.array([rows.get(row.tobytes(), -1) for row in control], np.int64)
    if (found < 0).any():
        raise AdaptationError("generic head: a control node is not a skin vertex")
    _ON_SKIN[id(head)] = (head, found)
    return found


#: :func:`_control_vertices_on_skin` of each generic head loaded (there are at most a
#: few: one per detail).
_ON_SKIN: dict[int, tuple[Any, NDArray[np.int64]]] = {}


#: The face the photos' agreement shapes (:mod:`facesdk.stereo`), in the head's frame
#: from the landmarks (metres): in front of the ears by this much, and from this far
#: below the lip centre to this far above the inner brows; not within this of an
#: eyeball's centre (the lids and the opening), nor of the lips' meeting line.
SURFACE_FRONT_M = 0.02
SURFACE_BELOW_LIP_M, SURFACE_ABOVE_BROW_M = 0.035, 0.045
SURFACE_EYE_M, SURFACE_MOUTH_M = 0.016, 0.003
#: The field fades in over this beyond :data:`SURFACE_EYE_M` (the lids stay as the
#: landmarks and outlines put them, for the lid fit).
SURFACE_EYE_FADE_M = 0.008


def _surface_candidates(head: Any, geometry: Array, targets: Array) -> NDArray[np.int64]:
    """The skin vertices :mod:`facesdk.stereo` may measure: the face, without the lids,
    the eye openings and the lips' meeting line."""
    from .likeness import _Frame  # noqa: PLC0415

    frame = _Frame.of(targets)
    local = (geometry - frame.origin) @ frame.axes.T
    face = (
        (local[:, 2] > frame.ears + SURFACE_FRONT_M)
        & (local[:, 1] < frame.brow + SURFACE_ABOVE_BROW_M)
        & (local[:, 1] > frame.lip - SURFACE_BELOW_LIP_M)
    )
    for centre in _eyeball_centres(targets):
        face &= np.linalg.norm(geometry - centre, axis=1) > SURFACE_EYE_M
    slit = geometry[np.unique(np.asarray(head.slit, np.int64))]
    if len(slit):
        near = np.min(np.linalg.norm(geometry[:, None, :] - slit[None], axis=2), axis=1)
        face &= near > SURFACE_MOUTH_M
    out: NDArray[np.int64] = np.flatnonzero(face)
    return out


def _eyeball_centres(targets: Array) -> list[Array]:
    """Where the eyeballs' centres are for the landmarks ``targets``: behind each pupil
    by the eyeball's radius, along the head's axis out of the face."""
    from .reconstruction import head_frame  # noqa: PLC0415

    out = head_frame(targets)[2] * EYE_RADIUS * 1e-3
    return [targets[LANDMARK_INDEX[f"{side}_pupil"]] - out for side in ("right", "left")]


def _cameras(reconstruction: Any, doing: str) -> Any:
    """The reconstruction's cameras (its views), which ``doing`` needs."""
    views = getattr(reconstruction, "views", None)
    if views is None:
        raise AdaptationError(
            f"reconstruction: {doing} needs a Reconstruction (its cameras), not an array of points"
        )
    return views


def _fit_surface(
    reconstruction: Any,
    head: Any,
    geometry: Array,
    others: list[Array],
    nodes: NDArray[np.int64],
    weights: Array,
    targets: Array,
    photos: Mapping[str, NDArray[np.uint8]],
) -> tuple[Array, list[Array], Any]:
    """The photo-consistency step of :func:`adapt`, then the landmarks put back exactly."""
    from .stereo import fit_surface  # noqa: PLC0415

    views = _cameras(reconstruction, "fitting the face to the photos")
    faces = head.geometry.faces
    welds = np.concatenate([head.seam, head.slit])
    landmarks = np.einsum("lj,ljk->lk", weights, geometry[nodes])
    fit = fit_surface(
        [geometry, *others],
        faces,
        lambda v: vertex_normals(v, faces, welds),
        _surface_candidates(head, geometry, targets),
        landmarks,
        views,
        photos,
        reach=_away_from_eyes(targets),
    )
    geometry, others = _spline_adaptation(fit.parts[0], fit.parts[1:], nodes, weights, targets)
    return geometry, others, fit


def _away_from_eyes(targets: Array) -> Callable[[Array], Array]:
    """0 within :data:`SURFACE_EYE_M` of an eyeball's centre, rising smoothly to 1 over
    :data:`SURFACE_EYE_FADE_M` beyond."""
    centres = _eyeball_centres(targets)

    def reach(points: Array) -> Array:
        d = np.min([np.linalg.norm(points - c, axis=1) for c in centres], axis=0)
        t = np.clip((d - SURFACE_EYE_M) / SURFACE_EYE_FADE_M, 0.0, 1.0)
        out: Array = t * t * (3.0 - 2.0 * t)
        return out

    return reach


def _fit_outlines(
    reconstruction: Any,
    head: Any,
    geometry: Array,
    others: list[Array],
    nodes: NDArray[np.int64],
    weights: Array,
    targets: Array,
    photos: Mapping[str, NDArray[np.uint8]] | None,
    masks: Mapping[str, NDArray[Any]] | None,
) -> tuple[Array, list[Array], Any]:
    """The silhouette step of :func:`adapt`, then the landmarks put back exactly."""
    from .reconstruction import head_frame  # noqa: PLC0415
    from .silhouette import chin_height_of, fit_outlines  # noqa: PLC0415

    views = _cameras(reconstruction, "fitting the outlines")
    axes = head_frame(targets)
    landmarks = np.einsum("lj,ljk->lk", weights, geometry[nodes])
    fit = fit_outlines(
        [geometry, *others],
        head.geometry.faces,
        landmarks,
        views,
        photos or {},
        masks=masks,
        head_axes=axes,
        chin_height=chin_height_of(targets, axes),
    )
    geometry, others = _spline_adaptation(fit.parts[0], fit.parts[1:], nodes, weights, targets)
    return geometry, others, fit
