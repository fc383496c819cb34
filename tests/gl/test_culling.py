"""Back-face culling of closed meshes (gl.culling): which meshes count as closed, when a
frame may cull, and that culling leaves the image as it was (measured against the float64
reference where the two differ)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_erosion

from tests.support.paths import SHARED_ASSETS
from tsuya.bench import workloads
from tsuya.gl.culling import outside
from tsuya.io.meshes import closed_outward
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec


def _sphere(level=2):
    s = trimesh.creation.icosphere(subdivisions=level)
    return np.asarray(s.vertices, np.float64), np.asarray(s.faces, np.int64)


def test_a_sphere_is_closed_and_outward():
    v, f = _sphere()
    assert closed_outward(v, f)


def test_inside_out_open_or_doubly_used_edges_are_not_closed():
    v, f = _sphere()
    assert not closed_outward(v, f[:, ::-1])  # wound inward
    assert not closed_outward(v, f[1:])  # a hole
    assert not closed_outward(v, np.vstack([f, f[:1]]))  # a face twice: an edge used twice one way
    g = f.copy()
    g[0] = g[0, ::-1]  # one face flipped: inconsistent winding
    assert not closed_outward(v, g)
    assert not closed_outward(v[:0], f[:0])


def test_pieces_seams_and_degenerate_faces():
    v, f = _sphere()
    # two separate spheres: closed; one of them inside out: not
    v2 = np.vstack([v, v * 0.5 + 3.0])
    assert closed_outward(v2, np.vstack([f, f + len(v)]))
    assert not closed_outward(v2, np.vstack([f, f[:, ::-1] + len(v)]))
    # a shell inside out within an outward one (a room inside a box): not closed outward
    v3 = np.vstack([v, v * 0.5])
    assert not closed_outward(v3, np.vstack([f, f[:, ::-1] + len(v)]))
    # vertices split at a seam (same position, separate index) still close the surface
    seam = f.copy()
    dup = np.vstack([v, v[f[:10].ravel()]])
    seam[:10] = len(v) + np.arange(30).reshape(10, 3)
    assert closed_outward(dup, seam)
    # a zero-area face (a repeated vertex) and an unused vertex change nothing
    assert closed_outward(np.vstack([v, [[9.0, 9.0, 9.0]]]), np.vstack([f, [[0, 0, 1]]]))
    # but a seam split by a tiny offset is a crack, not a closed surface
    crack = dup.copy()
    crack[len(v) : len(v) + 3] += 1e-7
    assert not closed_outward(crack, seam)


def test_outside_means_the_bounding_sphere_is_beyond_the_near_plane():
    view = np.eye(4)
    view[2, 3] = -5.0  # the origin 5 units in front of the eye
    assert outside(view, 1.0, 0.1)
    assert not outside(view, 4.95, 0.1)  # the near plane cuts the sphere
    assert not outside(view, 6.0, 0.1)  # the eye is inside it
    view[2, 3] = 5.0  # behind the eye
    assert not outside(view, 1.0, 0.1)


def _frames(engine, folder, spec, cull, n=3):
    job = parse_spec(spec, folder)
    fr = upload(build_scene(job), engine)
    fr.cull_closed = cull
    out = []
    try:
        arrays = fr.new_arrays()
        for f in job_frames(job.spec)[:n]:
            x = frame_inputs(job, fr.scene, f)
            tm = fr.render(x.camera, x.light, x.placements, arrays)
            out.append((arrays.exr["beauty"].astype(np.float32), arrays.png.copy(), tm.culled))
        return out, fr.closed
    finally:
        fr.release()


@pytest.mark.parametrize(
    "aa", [{"mode": "none"}, {"mode": "msaa", "samples": 4}, {"mode": "ssaa", "samples": 2}]
)
def test_culling_a_closed_sphere_changes_only_depth_ties_on_the_silhouette(
    engine, tmp_path, aa, failure_dir
):
    spec = workloads.job_spec(
        tmp_path, "sphere", 160, {"mode": "cube", "face_size": 128}, aa, 3, level=4
    )
    culled, closed = _frames(engine, tmp_path, spec, True)
    full, _ = _frames(engine, tmp_path, spec, False)
    assert closed
    assert all(c[2] for c in culled) and not any(c[2] for c in full)
    for (a, pa, _), (b, pb, _) in zip(culled, full):
        diff = np.abs(a - b).max(axis=2)
        covered = (a[..., 3] > 0) | (b[..., 3] > 0)
        # where front and back faces meet at the rim their depths tie within the depth
        # buffer's precision: without culling a back face can win such a pixel. Elsewhere
        # (two pixels in from any uncovered pixel) the images must be bit-identical.
        interior = binary_erosion((a[..., 3] >= 1.0) & (b[..., 3] >= 1.0), iterations=2)
        if diff[interior].max() > 0 or np.count_nonzero(diff) > 0.002 * covered.sum():
            failure_dir.save("culled", a)
            failure_dir.save("not_culled", b)
            failure_dir.save("diff", diff, scale=10.0)
        assert diff[interior].max() == 0.0
        assert np.count_nonzero(diff) <= 0.002 * covered.sum()
        assert np.array_equal(pa[interior], pb[interior])


def test_open_meshes_and_a_camera_inside_are_not_culled(engine, tmp_path):
    # an open hemisphere seen from its open side shows its inside (back faces)
    v, f = _sphere(3)
    keep = v[f].mean(axis=1)[:, 2] < 0.0
    workloads.write_obj(tmp_path / "bowl.obj", v, f[keep], v)
    spec = workloads.job_spec(
        tmp_path, "sphere", 96, {"mode": "cube", "face_size": 64}, {"mode": "none"}, 1, level=2
    )
    spec["mesh"]["path"] = "bowl.obj"
    spec["camera"] = {"rx": 0.0, "ry": 0.0, "fov": 30.0, "distance": 5.0}
    frames, closed = _frames(engine, tmp_path, spec, True, n=1)
    assert not closed and not frames[0][2]
    assert (frames[0][0][..., 3] > 0).mean() > 0.2  # the inside of the bowl is drawn
    # the closed sphere with the eye inside it: nothing may be culled
    spec = workloads.job_spec(
        tmp_path, "sphere", 64, {"mode": "cube", "face_size": 64}, {"mode": "none"}, 1, level=2
    )
    spec["camera"]["distance"] = 0.5
    frames, closed = _frames(engine, tmp_path, spec, True, n=1)
    assert closed and not frames[0][2]
    assert (frames[0][0][..., 3] > 0).all()  # the inside fills the view


def test_vertex_merge_matches_numpy_unique():
    from tsuya.io.pieces import merge_equal

    rng = np.random.default_rng(3)
    p = rng.integers(0, 4, (500, 3)).astype(np.float64)  # many exact duplicates
    p[:5] = [[0.0, -0.0, 1.0]] * 5
    q, inv = merge_equal(p)
    uq, uinv = np.unique(p, axis=0, return_inverse=True)
    assert np.array_equal(q, uq) and np.array_equal(inv, uinv.reshape(-1))
    assert np.array_equal(q[inv], p)


def test_real_meshes_of_shared_assets():
    """spot and the vertex-coloured box are closed; Suzanne, the Utah teapot and Godette's
    VRM each have edges that only one face uses (or one used twice the same way)."""

    from tsuya.io.meshes import load_mesh

    assets = SHARED_ASSETS
    want = {
        "spot/spot.obj": True,
        "suzanne/suzanne.obj": False,
        "teapot/teapot.obj": False,
        "godette_vrm/Godette_vrm_v4.vrm": False,
        "boxvertexcolors/BoxVertexColors.gltf": True,
    }
    missing = [rel for rel in want if not (assets / rel).is_file()]
    if missing:
        pytest.skip(
            f"shared asset missing: {assets / missing[0]} (no ../shared beside the checkout)"
        )
    got = {}
    for rel in want:
        m = load_mesh(assets / rel)
        got[rel] = closed_outward(m.positions, m.faces)
    assert got == want
