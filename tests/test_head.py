"""The generic head: topology, proportions, UVs, regions, parts, rig, export, and a face."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

import facesdk
import facesdk.pipeline
from facesdk import LANDMARKS
from facesdk.anthropometry import MEAN_HEAD_MM
from facesdk.head import REGIONS, _counts, generic_head, head_meshes
from facesdk.head.check import EdgeCounts, edge_counts, intersecting_pairs, weld

from .test_export import validate


@pytest.fixture(scope="module")
def head() -> facesdk.head.GenericHead:
    return generic_head()


def test_counts_and_a_closed_manifold_skin(head: facesdk.head.GenericHead) -> None:
    g = head.geometry
    assert 10_000 <= g.n_vertices <= 30_000
    welded = trimesh.Trimesh(g.vertices, g.faces, process=True)  # joins the UV seam
    assert welded.is_watertight and welded.is_winding_consistent
    assert welded.euler_number == 2  # one closed surface, no handles
    assert welded.volume > 0  # outward normals
    assert 0.003 < welded.volume < 0.006  # m³: a head with a neck stub
    # Smooth, unit vertex normals pointing out.
    np.testing.assert_allclose(np.linalg.norm(g.normals, axis=1), 1.0, atol=1e-5)
    centre = g.vertices.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", g.normals, g.vertices - centre) > 0) > 0.97
    # No degenerate triangles.
    v, f = g.vertices.astype(np.float64), g.faces.astype(np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.min() > 1e-8


def test_landmarks_follow_the_cited_proportions(head: facesdk.head.GenericHead) -> None:
    points = head.landmark_points() * 1000
    for i, name in enumerate(LANDMARKS):
        assert np.linalg.norm(points[i] - MEAN_HEAD_MM[name]) < 2.0, name
        lm = head.landmarks[name]
        tri = head.geometry.vertices[head.geometry.faces[lm.triangle]].astype(np.float64)
        np.testing.assert_allclose(np.asarray(lm.weights) @ tri, lm.position, atol=1e-6)
    ipd = np.linalg.norm(
        points[LANDMARKS.index("left_pupil")] - points[LANDMARKS.index("right_pupil")]
    )
    assert ipd == pytest.approx(63.0, abs=0.05)
    # The ears stand out of the head's side: their landmarks are far off the midline.
    for name in ("right_ear_top", "left_ear_top", "right_ear_bottom", "left_ear_bottom"):
        assert abs(points[LANDMARKS.index(name)][0]) > 65


def test_eyes_sit_in_their_orbits(head: facesdk.head.GenericHead) -> None:
    assert sorted(head.eyes) == sorted(
        f"{s}_{p}" for s in ("right", "left") for p in ("sclera", "iris", "pupil")
    )
    for side in ("right", "left"):
        pts = np.concatenate(
            [head.eyes[f"{side}_{p}"].vertices for p in ("sclera", "iris", "pupil")]
        )
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        pupil = np.asarray(head.landmarks[f"{side}_pupil"].position)
        assert abs(centre[0] - pupil[0]) < 1e-3 and abs(centre[1] - pupil[1]) < 1e-3
        front = head.eyes[f"{side}_pupil"].vertices[:, 2].max()
        assert 0.0 < front - pupil[2] < 0.004  # the cornea stands just proud of the skin


def test_uv_layout(head: facesdk.head.GenericHead) -> None:
    g = head.geometry
    uv = g.uvs.astype(np.float64)[g.faces]
    assert uv.min() >= 0 and uv.max() <= 1
    signed = 0.5 * (
        (uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
        - (uv[:, 2, 0] - uv[:, 0, 0]) * (uv[:, 1, 1] - uv[:, 0, 1])
    )
    # Every triangle mapped, all with the same orientation (none folded over).
    assert (signed < 0).all()
    # No two charts overlap: the summed area of the UV triangles equals the area of
    # their union (rasterized at 2048²) only when nothing is covered twice.
    size = 2048
    union = np.zeros((size, size), np.uint8)
    cv2.fillPoly(union, list(np.round(uv * size).astype(np.int32)), 1)
    assert abs(np.abs(signed).sum() - union.sum() / size**2) < 0.02
    # The face (front, forehead and chin regions) gets at least 40 % of the texels.
    face = head.regions < 3
    assert np.abs(signed[face]).sum() / np.abs(signed).sum() >= 0.40


def test_regions_and_boundaries(head: facesdk.head.GenericHead) -> None:
    assert REGIONS == ("front", "forehead", "chin", "right", "left")
    counts = np.bincount(head.regions, minlength=5)
    assert len(head.regions) == len(head.geometry.faces) and (counts > 500).all()
    assert head.boundary.any() and head.boundary.sum() < 0.1 * len(head.regions)
    # The nose tip is in the front region, the crown in the forehead's, the ears at the sides.
    for name, region in (
        ("nose_tip", "front"),
        ("right_ear_top", "right"),
        ("left_ear_top", "left"),
        ("lip_center", "front"),
    ):
        assert REGIONS[head.regions[head.landmarks[name].triangle]] == region, name


def test_parts(head: facesdk.head.GenericHead) -> None:
    groups = ("brow", "upper_eyelid", "lower_eyelid", "mouth_corner", "cheek", "nose_wing")
    expected = {"upper_lip", "lower_lip", "jaw", "mouth_upper", "mouth_lower"} | {
        f"{p}_{s}" for p in (*groups, "eye_grid") for s in ("right", "left")
    }
    grids = {f"eye_grid_{s}_rows" for s in ("right", "left")}
    assert set(head.parts) == expected | grids
    v = head.geometry.vertices
    for side in ("right", "left"):
        # The skin grid around each eye: whole columns, each crossing the eye opening.
        rows = int(head.parts[f"eye_grid_{side}_rows"][0])
        columns = head.parts[f"eye_grid_{side}"].reshape(-1, rows)
        assert len(columns) >= 15 and rows >= 20
        centre = facesdk.head.mesh.eye_centre(side) / 1000
        assert np.ptp(v[columns[:, 0], 1]) < 0.004  # each column starts on one row
        assert (v[columns[:, 0], 1] > centre[1] + 0.012).all()
        assert (v[columns[:, -1], 1] < centre[1] - 0.012).all()
    for name, idx in head.parts.items():
        if name in grids:
            continue
        assert len(idx) > 10, name
        if name.endswith("_left"):
            assert (v[idx, 0] > 0).all(), name
        if name.endswith("_right"):
            assert (v[idx, 0] < 0).all(), name


def test_control_mesh_carries_every_node(head: facesdk.head.GenericHead) -> None:
    # Finest around the eyes and the mouth, where expressions move the skin most.
    assert 3000 <= len(head.control_vertices) <= 15000
    att = facesdk.attach(
        head.geometry.vertices,
        head.control_vertices,
        head.control_faces,
        node_sides=head.node_sides,
        triangle_sides=head.control_sides,
        welds=head.control_cut,
    )
    # Only the lips at the mouth's cut, where their one-sided triangles end, take
    # the closest-point attachment; it still comes back to within 10 µm.
    assert att.fallback_count <= 60
    assert (head.node_sides[att.fallback] > 0).all()
    back = facesdk.deform(att, head.control_vertices)
    assert np.abs(back - head.geometry.vertices).max() < 1e-5


def test_the_control_mesh_is_its_own_mirror_image(head: facesdk.head.GenericHead) -> None:
    """Every control node has a twin mirrored across the midline, and every control
    triangle's mirror image is a control triangle, turning the other way round (so a
    left shape deforms the skin exactly as its right twin mirrored)."""
    v = np.asarray(head.control_vertices, np.float64)
    f = np.asarray(head.control_faces, np.int64)
    lower = np.zeros(len(v), np.int64)  # the mouth cut's copies: their own side
    lower[np.asarray(head.control_cut, np.int64)[:, 1]] = 1
    key = {
        (*np.round(p * 1e6).astype(np.int64).tolist(), s): k
        for k, (p, s) in enumerate(zip(v, lower, strict=True))
    }
    twin = np.array(
        [
            key[(*np.round(p * [-1e6, 1e6, 1e6]).astype(np.int64).tolist(), s)]
            for p, s in zip(v, lower, strict=True)
        ]
    )
    assert (twin != np.arange(len(v))).sum() > 0.9 * len(v)

    def canonical(t: list[int]) -> tuple[int, ...]:
        k = t.index(min(t))
        return tuple(t[k:] + t[:k])

    mine = {canonical(t) for t in f.tolist()}
    mirrored = {canonical(t[::-1]) for t in twin[f].tolist()}
    assert mirrored == mine


def test_generated_deterministic_and_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a = facesdk.head.mesh.build_head()
    b = facesdk.head.mesh.build_head()
    assert a.geometry.vertices.tobytes() == b.geometry.vertices.tobytes()
    assert a.control_vertices.tobytes() == b.control_vertices.tobytes()
    # Built once into the cache, then loaded from it.
    monkeypatch.setenv("FACESDK_CACHE", str(tmp_path))
    generic_head.cache_clear()
    first = generic_head()
    cached = list(tmp_path.glob("generic-head-default-*.pickle"))
    assert len(cached) == 1
    generic_head.cache_clear()
    again = generic_head()  # from the file this time
    generic_head.cache_clear()
    assert again.geometry.vertices.tobytes() == first.geometry.vertices.tobytes()
    # A damaged cache file is rebuilt, not trusted.
    cached[0].write_bytes(b"not a pickle")
    rebuilt = generic_head()
    generic_head.cache_clear()
    assert rebuilt.geometry.vertices.tobytes() == first.geometry.vertices.tobytes()


def test_export_passes_the_validator(tmp_path: Path, head: facesdk.head.GenericHead) -> None:
    path = facesdk.write_glb(tmp_path / "generic.glb", head_meshes(head, with_control_mesh=True))
    report = validate(path)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    import pygltflib

    gltf = pygltflib.GLTF2().load(str(path))
    node = next(n for n in gltf.nodes if n.name == "head")
    marks = node.extras["facesdk"]["landmarks"]
    assert list(marks) == list(LANDMARKS)
    np.testing.assert_allclose(marks["nose_tip"], head.landmarks["nose_tip"].position, atol=1e-6)


def test_a_front_render_is_found_as_a_face(head: facesdk.head.GenericHead) -> None:
    """OpenCV's bundled Haar frontal-face cascade finds the head in a plain diffuse render."""
    cam = facesdk.Camera(np.diag([1.0, -1.0, -1.0]), np.array([0.0, -0.02, 0.75]), 1400.0, 400, 500)
    g = head.geometry
    out = facesdk.render_mesh(
        g.vertices, g.faces, cam, normals=g.normals, color=(0.86, 0.70, 0.60), specular=0.0
    )
    image = out.rgba.copy()
    for name, eye in head.eyes.items():
        colour = {
            "sclera": (0.93, 0.92, 0.9),
            "iris": (0.3, 0.2, 0.12),
            "pupil": (0.02, 0.02, 0.02),
        }[name.split("_")[1]]
        e = facesdk.render_mesh(
            eye.vertices, eye.faces, cam, normals=eye.normals, color=colour, specular=0.0
        )
        nearer = (e.triangle >= 0) & (e.depth < out.depth)
        image[nearer] = e.rgba[nearer]
    alpha = image[..., 3:4] / 255.0
    grey = cv2.cvtColor(
        (image[..., :3] * alpha + 255 * (1 - alpha)).astype(np.uint8), cv2.COLOR_RGB2GRAY
    )
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    faces = cascade.detectMultiScale(grey, scaleFactor=1.1, minNeighbors=3)
    assert len(faces) >= 1
    x, y, w, h = faces[0]
    # Around the eyes and nose, where the face is.
    u, v = (
        200 + 1400 * head.landmarks["nose_tip"].position[0] / 0.75,
        250 + 1400 * (0.02 - head.landmarks["nose_tip"].position[1]) / 0.75,
    )
    assert x < u < x + w and y < v < y + h


def test_skin_is_manifold_and_free_of_self_intersections(head: facesdk.head.GenericHead) -> None:
    v, f = weld(head.geometry.vertices, head.geometry.faces)
    # Only the UV seam copies and the closed mouth slit's copies join.
    assert len(v) == head.geometry.n_vertices - len(head.seam) - len(head.slit)
    edges = edge_counts(f)
    assert (edges.boundary, edges.non_manifold, edges.inconsistent) == (0, 0, 0)
    assert edges.edges == 3 * len(f) // 2
    assert len(intersecting_pairs(v, f)) == 0
    counts = _counts(head)
    assert counts["skin self-intersecting triangle pairs"] == 0
    assert counts["skin non-manifold edges"] == 0 and counts["skin boundary edges"] == 0
    assert counts["eyeball self-intersecting triangle pairs"] == 0
    # The eyeballs come through the skin (the eye openings), so those pairs exist.
    assert counts["eyeball-skin crossing triangle pairs (the lid margins)"] > 0


def test_edge_counts_see_holes_fins_and_flipped_neighbours() -> None:
    assert edge_counts([[0, 1, 2]]) == EdgeCounts(3, 3, 0, 0)
    fin = edge_counts([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # three triangles on edge 0-1
    assert fin.non_manifold == 1 and fin.inconsistent == 1
    assert edge_counts([[0, 1, 2], [0, 1, 3]]).inconsistent == 1
    tetra = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    assert edge_counts(tetra) == EdgeCounts(6, 0, 0, 0)


def test_intersection_counter_on_hand_made_meshes() -> None:
    v = np.array(
        [
            [0.0, 0.0, 0.0],  # 0-2: a triangle in the plane z = 0
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.5, 0.5, -1.0],  # 3-5: pierces it at (0.5, 0.5, 0)
            [0.5, 0.5, 1.0],
            [3.0, 3.0, 0.0],
            [5.0, 5.0, 5.0],  # 6-8: far off
            [6.0, 5.0, 5.0],
            [5.0, 6.0, 5.0],
            [2.0, 0.0, 0.0],  # 9-11: touches the first at its corner, does not cross
            [3.0, 0.0, 1.0],
            [3.0, 1.0, -1.0],
            [0.3, 0.3, 1.0],  # 12-13: with vertex 0, folds through the first
            [0.3, 0.3, -1.0],
            [0.2, 0.2, 0.0],  # 14-16: in the first's plane, inside it
            [1.0, 0.2, 0.0],
            [0.2, 1.0, 0.0],
        ]
    )
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [9, 10, 11], [0, 12, 13], [14, 15, 16]])
    pairs = intersecting_pairs(v, f)
    # The fold and the piercing triangle both pass through the coplanar one, too; the
    # piercing and the folding triangles lie in one plane, x = y, apart.
    assert pairs.tolist() == [[0, 1], [0, 4], [0, 5], [1, 5], [4, 5]]
    # Between two meshes: the far triangle, in both, lies on itself; the first and the
    # piercing one cross; the touching one crosses neither.
    between = intersecting_pairs(v, f[[2, 0]], other=(v, f[[3, 2, 1]]))
    assert between.tolist() == [[0, 1], [1, 2]]
    # Neighbours sharing an edge are not crossings.
    assert len(intersecting_pairs(v, np.array([[0, 1, 2], [1, 0, 4]]))) == 0


def test_intersection_counter_matches_brute_force() -> None:
    """On a soup of random triangles, every pair tested one by one, another way: the
    point where an edge meets the other triangle's plane, in barycentric coordinates."""
    rng = np.random.default_rng(7)
    n = 250
    tri = rng.uniform(0.0, 10.0, (n, 1, 3)) + rng.normal(0.0, 0.8, (n, 3, 3))
    tri[:20] *= [1.0, 1.0, 0.05]  # some long flat ones, several cells wide
    tri[:20] *= 3.0

    i, j = np.triu_indices(n, k=1)

    def edges_meet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether an edge of triangles a (m, 3, 3) passes through triangles b."""
        normal = np.cross(b[:, 1] - b[:, 0], b[:, 2] - b[:, 0])
        e1, e2 = b[:, 1] - b[:, 0], b[:, 2] - b[:, 0]
        gram = np.stack(
            [
                np.stack([np.sum(e1 * e1, 1), np.sum(e1 * e2, 1)], 1),
                np.stack([np.sum(e1 * e2, 1), np.sum(e2 * e2, 1)], 1),
            ],
            1,
        )
        out = np.zeros(len(a), bool)
        for k in range(3):
            p, q = a[:, k], a[:, (k + 1) % 3]
            dp = np.sum((p - b[:, 0]) * normal, 1)
            dq = np.sum((q - b[:, 0]) * normal, 1)
            x = p + (q - p) * (dp / np.where(dp == dq, 1.0, dp - dq))[:, None] - b[:, 0]
            rhs = np.stack([np.sum(x * e1, 1), np.sum(x * e2, 1)], 1)[..., None]
            w = np.linalg.solve(gram, rhs)[..., 0]
            out |= (dp * dq < 0) & (w[:, 0] > 0) & (w[:, 1] > 0) & (w.sum(1) < 1)
        return out

    meets = edges_meet(tri[i], tri[j]) | edges_meet(tri[j], tri[i])
    expected = np.stack([i[meets], j[meets]], 1).tolist()
    got = intersecting_pairs(tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3))
    assert len(expected) > 20
    assert got.tolist() == expected


@pytest.mark.slow
def test_the_high_detail_head() -> None:
    """``detail="high"``: up to about 100k vertices, as sound as the default head."""
    high = generic_head(detail="high")
    g = high.geometry
    assert 60_000 <= g.n_vertices <= 100_000
    assert g.n_vertices > 3 * generic_head().geometry.n_vertices
    v, f = weld(g.vertices, g.faces)
    assert edge_counts(f) == EdgeCounts(3 * len(f) // 2, 0, 0, 0)
    assert trimesh.Trimesh(v, f, process=False).euler_number == 2
    assert len(intersecting_pairs(v, f)) == 0
    points = high.landmark_points() * 1000
    for i, name in enumerate(LANDMARKS):
        assert np.linalg.norm(points[i] - MEAN_HEAD_MM[name]) < 2.0, name
    assert 3000 <= len(high.control_vertices) <= 20000
    att = facesdk.attach(
        g.vertices,
        high.control_vertices,
        high.control_faces,
        node_sides=high.node_sides,
        triangle_sides=high.control_sides,
        welds=high.control_cut,
    )
    # Fallbacks (closest-point attachment) are the mouth's cut, and on this head a few
    # nodes in the crease of the folded upper lids, between two control prisms and
    # within 0.1 mm of the control mesh.
    fallback = np.flatnonzero(att.fallback)
    others = fallback[high.node_sides[fallback] == 0]
    lids = {int(n) for side in ("left", "right") for n in high.parts[f"upper_eyelid_{side}"]}
    assert len(others) <= 5 and set(others.tolist()) <= lids, others
    assert np.abs(att.distance[others]).max(initial=0.0) < 1e-4
    back = facesdk.deform(att, high.control_vertices)
    error = np.linalg.norm(back - g.vertices, axis=1)
    assert error[~np.isin(np.arange(len(error)), others)].max() < 1e-5
    # The lid nodes ride on their closest point's normal, which misses them by at most
    # their distance from the control mesh.
    assert error[others].max(initial=0.0) < 1e-4
    assert len(high.regions) == len(g.faces) and set(high.parts) == set(generic_head().parts)


def test_nose_profile_and_nostrils(head: facesdk.head.GenericHead) -> None:
    from facesdk.anthropometry import PROFILE_MM
    from facesdk.head import shape

    g = head.geometry
    v = g.vertices.astype(np.float64) * 1000
    # The midline column of the grid, from the nose tip down the upper lip: the
    # subnasale is where the profile turns from the columella (going back) to the lip
    # (going down), its tangent at 45°.
    mid = np.flatnonzero((np.abs(v[:, 0]) < 1e-6) & (v[:, 2] > 0) & (v[:, 1] < -40))
    mid = mid[(v[mid, 1] > -60)]
    prof = v[mid][np.argsort(np.arccos(np.clip(shape._direction(v[mid])[:, 1], -1, 1)))]
    step = np.diff(prof, axis=0)
    angle = np.degrees(np.arctan2(-step[:, 1], -step[:, 2]))
    turn = np.flatnonzero((angle[1:] >= 45) & (angle[:-1] < 45) & (prof[1:-1, 2] < 15))[0]
    sn = prof[turn + 1]
    assert np.linalg.norm(sn - PROFILE_MM["subnasale"]) < 2.0
    assert (
        np.linalg.norm(
            head.landmark_points()[LANDMARKS.index("nose_tip")] * 1000 - MEAN_HEAD_MM["nose_tip"]
        )
        < 2.0
    )
    # Two nostril pits, one each side of the columella, seen from below as dark hollows
    # and from the front as openings under the tip.
    depth = shape._nostrils(shape._direction(v))
    assert depth.max() > 6.0 and (depth[np.abs(v[:, 0]) < 2.0] == 0).all()
    inside = depth[g.faces].min(axis=1) > 0.4 * shape.NOSTRIL_DEPTH
    near = (depth[g.faces].max(axis=1) == 0) & (
        np.linalg.norm(v[g.faces].mean(axis=1)[:, :2] - [0.0, -46.0], axis=1) < 16
    )
    below = facesdk.Camera.look_at(
        [0.0, -0.35, 0.12], [0.0, -0.045, 0.012], focal_px=4500.0, width=400, height=300
    )
    # The camera of the face-detection test, zoomed in: 2 cm above the nose tip, 75 cm off.
    front = facesdk.Camera(
        np.diag([1.0, -1.0, -1.0]), np.array([0.0, -0.02, 0.75]), 5000.0, 400, 500
    )
    for cam, least in ((below, 2000), (front, 8)):
        out = facesdk.render_mesh(g.vertices, g.faces, cam, normals=g.normals, specular=0.0)
        t = out.triangle
        seen = (t >= 0) & inside[np.maximum(t, 0)]
        x_seen = v[g.faces[t[seen]]].mean(axis=1)[:, 0]
        assert (x_seen < 0).sum() > least and (x_seen > 0).sum() > least
        if cam is below:
            grey = out.rgba[..., :3].astype(np.float64).mean(axis=2)
            ring = (t >= 0) & near[np.maximum(t, 0)]
            assert grey[seen].mean() < 0.93 * grey[ring].mean()


def _visible_eye_pixels(
    head: facesdk.head.GenericHead, vertices: np.ndarray, parts: tuple[str, ...]
) -> int:
    """Pixels of the named eye parts in front of the skin, seen from the front."""
    cam = facesdk.Camera(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.75]), 5000.0, 600, 300)
    skin = facesdk.render_mesh(vertices, head.geometry.faces, cam, specular=0.0)
    seen = 0
    for side in ("right", "left"):
        for part in parts:
            eye = head.eyes[f"{side}_{part}"]
            e = facesdk.render_mesh(eye.vertices, eye.faces, cam, specular=0.0)
            seen += int(((e.triangle >= 0) & ((skin.triangle < 0) | (e.depth < skin.depth))).sum())
    return seen


def test_the_eyelids_close_over_the_eyes(head: facesdk.head.GenericHead) -> None:
    """Open, the whole iris shows (no skin crosses the cornea); half shut, the upper lid
    hides part of it; shut, no iris or pupil pixel is left and the skin is still sound."""
    from facesdk.head import eyelid_closure

    v = head.geometry.vertices
    assert eyelid_closure(head, 0.0).tobytes() == v.tobytes()
    counts = _counts(head)
    assert counts["cornea-skin crossing triangle pairs"] == 0
    iris = _visible_eye_pixels(head, v, ("iris", "pupil"))
    # Both corneas whole: two discs of 6 mm radius, 5000 px per 0.75 m.
    disc = np.pi * (0.006 * 5000 / 0.75) ** 2
    assert iris > 0.95 * 2 * disc
    half = eyelid_closure(head, 0.5)
    assert 0 < _visible_eye_pixels(head, half, ("iris", "pupil")) < 0.7 * iris
    shut = eyelid_closure(head, 1.0)
    assert _visible_eye_pixels(head, shut, ("iris", "pupil", "sclera")) == 0
    # Only the upper lids move, and the skin does not fold through itself.
    moved = np.flatnonzero(np.any(shut != v, axis=1))
    lids = np.concatenate([head.parts["upper_eyelid_right"], head.parts["upper_eyelid_left"]])
    assert moved.size > 100 and np.isin(moved, lids).all()
    for closed in (half, shut):
        wv, wf = weld(closed, head.geometry.faces)
        assert len(intersecting_pairs(wv, wf)) == 0
    # One eye at a time: a wink moves the right lid only.
    wink = eyelid_closure(head, 1.0, sides=("right",))
    assert (wink[v[:, 0] > 0] == v[v[:, 0] > 0]).all()
    with pytest.raises(ValueError, match="amount"):
        eyelid_closure(head, 1.5)


def _open_mouth(head: facesdk.head.GenericHead, drop_m: float) -> np.ndarray:
    """The skin with the lower lip pulled down by ``drop_m`` at the middle (a test
    stand-in for an expression): the lower side of the slit and the skin below it."""
    v = head.geometry.vertices.astype(np.float64).copy()
    line = v[head.slit[:, 0], 1].mean()
    lower = np.zeros(len(v), bool)
    lower[head.slit[:, 1]] = True
    below = ((v[:, 1] < line - 1e-4) & (v[:, 2] > -0.03) & (np.abs(v[:, 0]) < 0.06)) | lower
    falloff = np.clip(1 - (np.abs(v[:, 0]) / 0.03) ** 2, 0, 1) * (
        1 - 0.5 * np.clip((line - v[:, 1]) / 0.03, 0, 1)
    )
    v[below, 1] -= drop_m * falloff[below]
    return v


def test_the_mouth_is_closed_and_opens_onto_its_interior(head: facesdk.head.GenericHead) -> None:
    g = head.geometry
    # The slit: pairs of coinciding vertices between the mouth corners, upper lip's
    # vertex first; the lower lip's triangles use the copies.
    assert 20 <= len(head.slit) <= 120
    v = g.vertices
    np.testing.assert_array_equal(v[head.slit[:, 0]], v[head.slit[:, 1]])
    assert np.abs(v[head.slit[:, 0], 0]).max() < 0.022  # inside the lip corners (25 mm)
    lips = head.landmarks["lip_center"].position[1]
    assert np.abs(v[head.slit[:, 0], 1] - lips).max() < 0.003
    used = np.unique(g.faces)
    assert np.isin(head.slit[:, 1], used).all() and np.isin(head.slit[:, 0], used).all()
    # The slit opens exactly its own edges: two per segment between the corners.
    from facesdk.head.check import edge_counts

    faces = g.faces.astype(np.int64)
    closed_up = np.arange(g.n_vertices)
    closed_up[head.slit[:, 1]] = head.slit[:, 0]
    open_edges = edge_counts(faces).boundary - edge_counts(closed_up[faces]).boundary
    assert open_edges == 2 * (len(head.slit) + 1)
    # The interior stays inside the skin.
    from facesdk.head.check import intersecting_pairs, weld

    wv, wf = weld(g.vertices, g.faces)
    for name, part in head.mouth.items():
        assert len(intersecting_pairs(part.vertices, part.faces, other=(wv, wf))) == 0, name
    # Closed, a front render shows none of it; opened 8 mm, teeth and cavity show.
    cam = facesdk.pipeline.view_camera("front", size=(512, 640))

    def interior_pixels(skin: np.ndarray) -> dict[str, int]:
        depth = facesdk.render_mesh(skin, g.faces, cam, normals=g.normals).depth
        out = {}
        for name, part in head.mouth.items():
            d = facesdk.render_mesh(part.vertices, part.faces, cam, normals=part.normals).depth
            out[name] = int((d < depth).sum())
        return out

    closed = interior_pixels(g.vertices)
    assert set(closed) == {
        "mouth_teeth_upper",
        "mouth_teeth_lower",
        "mouth_cavity",
        "mouth_tongue",
    }
    assert sum(closed.values()) == 0, closed
    opened = interior_pixels(_open_mouth(head, 0.008).astype(np.float32))
    teeth = opened["mouth_teeth_upper"] + opened["mouth_teeth_lower"]
    assert teeth > 300 and opened["mouth_cavity"] > 100, opened
