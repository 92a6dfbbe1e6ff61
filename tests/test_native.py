"""The native module: real results, typed; bad arrays raise the public error classes
of their domain; a panic is an InternalError, never a PanicException."""

from __future__ import annotations

import numpy as np
import pytest

from facesdk import _core
from facesdk.errors import AdaptationError, ReconstructionError, RenderError


def test_control_normals_of_an_octahedron() -> None:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        np.uint32,
    )
    n = _core.control_normals(v, f)
    assert n.dtype == np.float32 and n.shape == (6, 3)
    np.testing.assert_allclose(n, v, atol=1e-6)


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((3, 2), np.float32), np.zeros((1, 3), np.uint32), "shape"),
        (np.eye(3, dtype=np.float32), np.array([[0, 1, 7]], np.uint32), "refers to vertex 7"),
        (np.eye(3, dtype=np.float32), np.array([[0, 0, 1]], np.uint32), "degenerate"),
        (np.full((3, 3), np.nan, np.float32), np.array([[0, 1, 2]], np.uint32), "non-finite"),
        (np.eye(3, dtype=np.float32), np.zeros((0, 3), np.uint32), "no triangles"),
    ],
)
def test_control_normals_reject_bad_meshes(
    vertices: np.ndarray, faces: np.ndarray, message: str
) -> None:
    with pytest.raises(AdaptationError, match=message):
        _core.control_normals(vertices, faces)


def _bundle_args(point: np.ndarray, focal: float) -> tuple[np.ndarray, ...]:
    q = np.zeros((4, 2))
    return (
        q,
        np.zeros(4, np.uint32),
        point,
        np.zeros((1, 2)),
        np.zeros(1, bool),
        np.eye(3)[None],
        np.array([[0.0, 0.0, 1.0]]),
        np.zeros((3, 3)),
        np.array([focal]),
    )


def test_kernels_reject_bad_arrays_with_their_domain_s_error() -> None:
    options = {"cauchy_scale": 1.0, "max_iterations": 5, "tolerance": 1e-9}
    with pytest.raises(ReconstructionError, match="point index 9"):
        _core.bundle_adjust(*_bundle_args(np.array([0, 1, 2, 9], np.uint32), 500.0), **options)
    with pytest.raises(ReconstructionError, match="same length"):
        _core.bundle_adjust(*_bundle_args(np.array([0, 1, 2], np.uint32), 500.0), **options)
    with pytest.raises(ReconstructionError, match="focal"):
        _core.bundle_adjust(*_bundle_args(np.zeros(4, np.uint32), -1.0), **options)
    eye = np.eye(3, dtype=np.float32)
    with pytest.raises(RenderError, match="refers to vertex 5"):
        _core.render_mesh(eye, np.array([[0, 1, 5]], np.uint32), eye, [0, 0, 1], 100.0, 8, 8)
    with pytest.raises(RenderError, match="image size"):
        _core.render_mesh(eye, np.array([[0, 1, 2]], np.uint32), eye, [0, 0, 1], 100.0, 0, 8)


def test_results_are_typed_objects() -> None:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        np.uint32,
    )
    att = _core.attach(1.5 * v, v, f)
    assert isinstance(att, _core.AttachResult)
    assert att.triangle.dtype == np.uint32 and att.weights.shape == (6, 3)
    np.testing.assert_allclose(att.distance, 0.5, atol=1e-5)
    assert not att.fallback.any()
    with pytest.raises(AttributeError):
        att.triangle = np.zeros(6, np.uint32)  # type: ignore[misc]


def test_deform_fills_the_callers_buffer() -> None:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        np.uint32,
    )
    geometry = 1.2 * v
    att = _core.attach(geometry, v, f)
    out = np.zeros_like(geometry)
    args = (att.triangle, att.weights, att.distance, 6, 2 * v, f)
    got = _core.deform(*args, out=out)
    assert got is out
    np.testing.assert_allclose(out, 2.2 * v, atol=1e-5)
    for threads in (1, 2, 3):
        np.testing.assert_array_equal(_core.deform(*args, threads=threads), out)
    with pytest.raises(AdaptationError, match="threads"):
        _core.deform(*args, threads=0)
    with pytest.raises(AdaptationError, match=r"out: expected shape \(6, 3\)"):
        _core.deform(*args, out=np.zeros((5, 3), np.float32))


def test_srgb_conversions_are_the_renderer_s() -> None:
    bytes_ = np.arange(256, dtype=np.uint8).reshape(16, 16)
    linear = _core.srgb8_to_linear(bytes_)
    assert linear.shape == (16, 16) and linear.dtype == np.float32
    assert linear[8, 0] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-5)
    np.testing.assert_array_equal(_core.linear_to_srgb8(linear), bytes_)
    clipped = _core.linear_to_srgb8(np.array([-1.0, 2.0, np.nan], np.float32))
    assert clipped.tolist() == [0, 255, 0]


def test_the_morph_builder_makes_each_target_as_the_deformation_does() -> None:
    # A subdivided octahedron's skin 20 % outside a coarse one; each target added is
    # made on the native threads while more are added, and comes back in order.
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
        np.uint32,
    )
    edges = sorted(
        {
            (min(a, b), max(a, b))
            for t in f.tolist()
            for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))
        }
    )
    mid = {e: 6 + k for k, e in enumerate(edges)}
    points = np.concatenate([v, [(v[a] + v[b]) / 2 for a, b in edges]])
    skin = (1.2 * points / np.linalg.norm(points, axis=1, keepdims=True)).astype(np.float32)
    faces = []
    for a, b, c in f.tolist():
        ab, bc, ca = (mid[(min(x, y), max(x, y))] for x, y in ((a, b), (b, c), (c, a)))
        faces += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
    skin_faces = np.array(faces, np.uint32)
    att = _core.attach(skin, v, f)
    none2 = np.zeros((0, 2), np.uint32)
    builder = _core.MorphBuilder(
        att.triangle, att.weights, att.distance, v, f, none2, skin_faces, none2, none2,
        iterations=0, strength=0.5,
    )  # fmt: skip
    rng = np.random.default_rng(3)
    moves = [rng.normal(0, 0.05, v.shape).astype(np.float32) for _ in range(5)]
    moves[2][:] = 0.0
    assert [builder.add(d) for d in moves] == list(range(5))
    out = builder.finish()
    neutral = _core.deform(att.triangle, att.weights, att.distance, 6, v, f)
    for d, got in zip(moves, out.positions, strict=True):
        want = _core.deform(att.triangle, att.weights, att.distance, 6, v + d, f) - neutral
        want[np.linalg.norm(want, axis=1) < 2e-5] = 0.0  # what counts as still
        np.testing.assert_allclose(got, want, atol=1e-6)
    assert not out.positions[2].any() and not out.normals[2].any()
    assert np.abs(out.normals[0]).max() > 0.01
    # A new batch starts after each finish; with a mix, the weighted sums.
    builder.add(moves[0])
    builder.add(moves[1])
    mixed = builder.finish(np.array([[1.0, 0.0], [0.5, 2.0]], np.float32))
    np.testing.assert_array_equal(mixed.positions[0], out.positions[0])
    np.testing.assert_allclose(
        mixed.positions[1], 0.5 * out.positions[0] + 2.0 * out.positions[1], atol=1e-7
    )
    assert builder.finish().positions.shape == (0, len(skin), 3)
    # Sealed: the sums are made as soon as the last target is; no more targets.
    builder.add(moves[0])
    builder.add(moves[1])
    builder.seal(np.array([[0.0, 1.0]], np.float32))
    with pytest.raises(AdaptationError, match="sealed"):
        builder.add(moves[0])
    with pytest.raises(AdaptationError, match="sealed already"):
        builder.seal(np.ones((1, 2), np.float32))
    sealed = builder.finish()
    assert sealed.positions.shape == (1, len(skin), 3) and sealed.positions.flags.c_contiguous
    np.testing.assert_array_equal(sealed.positions[0], out.positions[1])
    np.testing.assert_array_equal(sealed.normals[0], out.normals[1])
    for _ in range(300):  # finish never takes a batch whose sums are being made
        builder.add(moves[0])
        builder.seal(np.ones((2, 1), np.float32))
        assert builder.finish().positions.shape == (2, len(skin), 3)
    builder.add(moves[3])  # finished: a new batch
    np.testing.assert_array_equal(builder.finish().positions[0], out.positions[3])
    with pytest.raises(AdaptationError, match="displacement"):
        builder.add(np.zeros((5, 3), np.float32))
    bad = moves[0].copy()
    bad[4, 1] = np.nan
    with pytest.raises(AdaptationError, match="vertex 4"):
        builder.add(bad)
    with pytest.raises(AdaptationError, match="skip"):
        builder.add(moves[0], np.zeros(3, bool))
    builder.add(moves[0])
    with pytest.raises(AdaptationError, match=r"mix: expected shape \(W, 1\)"):
        builder.finish(np.ones((1, 2), np.float32))
    with pytest.raises(AdaptationError, match="strength"):
        _core.MorphBuilder(
            att.triangle, att.weights, att.distance, v, f, none2, skin_faces, none2, none2,
            iterations=3, strength=1.5,
        )  # fmt: skip


def _lid_strip(overtaking: float) -> tuple[np.ndarray, ...]:
    """A 6 x 6 grid of nodes 13 mm from an eyeball's centre, 4 degrees apart, turning
    down about the x axis; row 3 turns ``overtaking`` degrees, the others 2."""
    rows, cols = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
    az, el = np.radians((cols - 2.5) * 4.0).ravel(), np.radians((rows - 2.5) * 4.0).ravel()
    rel = 13.0 * np.stack([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)], 1)
    k = np.array([1.0, 0.0, 0.0])
    cross = np.cross(k, rel)
    along = (rel @ k)[:, None] * k
    turns = np.where(rows.ravel() == 3, overtaking, 2.0)
    a = (rows[:5, :5] * 6 + cols[:5, :5]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + 7], 1), np.stack([a, a + 7, a + 6], 1)])
    return rel, cross, along, np.zeros(36, bool), faces.astype(np.uint32), turns


_UNTANGLE = {
    "min_area": 0.05,
    "min_cos": 0.26,
    "stiffness": 1e5,
    "lift_cost": 25.0,
    "max_lift": 1.5,
    "iterations": 500,
}


def test_untangle_lids_unfolds_a_row_that_overtakes_the_one_below() -> None:
    rel, cross, along, ball, faces, turns = _lid_strip(14.0)
    weights = np.ones(36)
    weights[:6] = 0.0  # the bottom row keeps its turn
    out, lifts, _, folded = _core.untangle_lids(
        rel, cross, along, ball, faces, turns, weights, **_UNTANGLE
    )
    assert folded == 0 and out.dtype == np.float64 and out.shape == (36,)
    assert np.array_equal(out[:6], turns[:6])
    assert np.all((lifts >= 0.0) & (lifts <= 1.5))
    # Row 3 still turns farther than the rows two below and above it.
    by_row = out.reshape(6, 6).mean(axis=1)
    assert by_row[3] > by_row[1] and by_row[3] > by_row[5], by_row
    # Unfolded turns come back as they are.
    calm = _lid_strip(2.0)
    same, no_lift, _, _ = _core.untangle_lids(*calm, np.ones(36), **_UNTANGLE)
    np.testing.assert_allclose(same, calm[5], atol=1e-9)
    assert np.abs(no_lift).max() < 1e-9


def test_untangle_lids_rejects_bad_arrays() -> None:
    rel, cross, along, ball, faces, turns = _lid_strip(14.0)
    with pytest.raises(AdaptationError, match="turns: expected 36 entries, got 35"):
        _core.untangle_lids(rel, cross, along, ball, faces, turns[1:], np.ones(36), **_UNTANGLE)
    bad = faces.copy()
    bad[0, 0] = 99
    with pytest.raises(AdaptationError, match="refers to vertex 99"):
        _core.untangle_lids(rel, cross, along, ball, bad, turns, np.ones(36), **_UNTANGLE)
    nan = turns.copy()
    nan[5] = np.nan
    with pytest.raises(AdaptationError, match="non-finite"):
        _core.untangle_lids(rel, cross, along, ball, faces, nan, np.ones(36), **_UNTANGLE)
    with pytest.raises(AdaptationError, match="shape"):
        flat = rel[:, :2].copy()
        _core.untangle_lids(flat, cross, along, ball, faces, turns, np.ones(36), **_UNTANGLE)
