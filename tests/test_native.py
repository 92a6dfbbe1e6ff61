"""The native module: real results, and bad arrays raise instead of crashing."""

from __future__ import annotations

import numpy as np
import pytest

from facesdk import _core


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
    with pytest.raises(_core.RigInputError, match=message):
        _core.control_normals(vertices, faces)


def test_kernels_reject_bad_arrays() -> None:
    q = np.zeros((4, 2))
    view = np.zeros(4, np.uint32)
    point = np.array([0, 1, 2, 9], np.uint32)
    m, t, s = np.zeros((1, 2, 3)), np.zeros((1, 2)), np.zeros((3, 3))
    with pytest.raises(_core.ReconInputError, match="point index 9"):
        _core.orthographic_step(q, view, point, m, t, s, max_iterations=3, tolerance=1e-9)
    with pytest.raises(_core.ReconInputError, match="same length"):
        _core.orthographic_step(q, view, point[:3], m, t, s, max_iterations=3, tolerance=1e-9)
    with pytest.raises(_core.ReconInputError, match=r"shape \(n, 2, 3\)"):
        _core.orthographic_step(
            q, view, point, np.zeros((1, 3, 3)), t, s, max_iterations=3, tolerance=1e-9
        )
    with pytest.raises(TypeError):
        _core.orthographic_step(
            q.astype(np.float32), view, point, m, t, s, max_iterations=3, tolerance=1e-9
        )
    R = np.tile(np.eye(3), (1, 1, 1))
    with pytest.raises(_core.ReconInputError, match="focal"):
        _core.bundle_adjust(
            q,
            view,
            np.zeros(4, np.uint32),
            np.zeros((1, 2)),
            np.zeros(1, bool),
            R,
            np.array([[0.0, 0.0, 1.0]]),
            np.zeros((1, 3)),
            np.array([-1.0]),
            cauchy_scale=1.0,
            max_iterations=5,
            tolerance=1e-9,
        )
