"""The dynamic cube map's partial updates: re-rendering only the texels the old and new
highlight footprints touch must give exactly the cube a full rebuild gives."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.demo import band_texture, sparkle_texture
from tsuya.gl import textures
from tsuya.gl.envmap import CubeBuilder, LayerEnv, face_coords, footprint_boxes
from tsuya.method.keys import Placement
from tsuya.method.latlong import from_latlong

S = 64


def _faces(cb: CubeBuilder) -> np.ndarray:
    return np.stack([np.frombuffer(cb.cubes[0].read(f), np.float16) for f in range(6)])


@pytest.mark.parametrize(
    "footprint,tex",
    [((0.3, 0.1), "band"), ((0.05, 0.07), "sparkle"), ((1.0, 0.2), "band"), ((0.002, 0.4), "band")],
)
def test_partial_updates_equal_full_rebuilds(engine, footprint, tex):
    ctx = engine.ctx
    img = band_texture() if tex == "band" else sparkle_texture()
    hl = textures.upload_highlight(ctx, img)
    bg = textures.constant(ctx, (0.1, 0.2, 0.3, 1.0))
    env = LayerEnv(hl, bg, footprint, 1.0)
    partial = CubeBuilder(ctx, engine.programs, S, 1)
    full = CubeBuilder(ctx, engine.programs, S, 1)
    full.partial = False
    rng = np.random.default_rng(7)
    # small moves, a jump, the u = 0/1 seam, both poles, and random positions
    path = [
        (0.5, 0.5),
        (0.51, 0.49),
        (0.98, 0.3),
        (0.01, 0.31),
        (0.5, 0.02),
        (0.7, 0.0),
        (0.2, 0.99),
        (0.21, 1.0),
    ] + [tuple(x) for x in rng.random((8, 2))]
    walk = np.cumsum(rng.normal(0.0, 0.03, (16, 2)), axis=0) + (0.95, 0.15)  # across seam and pole
    path += [(float(a % 1.0), float(np.clip(b, 0.0, 1.0))) for a, b in walk]
    saved = []
    try:
        for pos in path:
            partial.update(0, env, pos)
            full.update(0, env, pos)
            np.testing.assert_array_equal(_faces(partial), _faces(full), err_msg=f"at {pos}")
            saved.append(partial.texels)
    finally:
        partial.release()
        full.release()
        env.release()
    assert saved[0] == 6 * S * S  # the first build is whole
    if footprint[0] < 0.5:
        assert saved[1] < 6 * S * S / 4  # a small move re-renders a small part


def test_face_coords_invert_the_gl_convention():
    """Directions at face centres and corners land where the GL table puts them."""
    d = np.array(
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [1, -0.5, -0.5]],
        dtype=np.float64,
    )
    face, s, t = face_coords(d)
    assert list(face) == [0, 1, 2, 3, 4, 5, 0]
    np.testing.assert_allclose(s[:6], 0.5)
    np.testing.assert_allclose(t[:6], 0.5)
    np.testing.assert_allclose((s[6], t[6]), (0.75, 0.75))  # +X: sc = -z, tc = -y


def test_footprint_boxes_cover_every_sample_of_the_footprint():
    rect = (0.97, 0.45, 0.2, 0.3)
    boxes = footprint_boxes(rect, 128)
    u = (rng := np.random.default_rng(3)).uniform(rect[0] - 0.1, rect[0] + 0.1, 2000)
    v = rng.uniform(rect[1] - 0.15, rect[1] + 0.15, 2000)
    face, s, t = face_coords(from_latlong(u, v))
    for f, x, y in zip(face, s * 128, t * 128):
        x0, y0, x1, y1 = boxes[int(f)]
        assert x0 <= x <= x1 and y0 <= y <= y1


@pytest.mark.parametrize("v,face", [(0.0, 2), (1.0, 3)], ids=["north", "south"])
def test_cube_texels_at_a_pole_hold_the_texels_mean(engine, v, face):
    """Each cube texel holds Env averaged over the texel (what bilinear lookups of it then
    interpolate). At a pole a whole row of the highlight meets in one point: a footprint
    linear in (u', v') and one mip level for it (the old cube_face.frag) put the texels
    there up to 44/255 off; the closed-form derivatives, the footprint's split and the
    4 x 4 parts of the pole texels keep them within a few 1/255."""
    from tsuya.bench.workloads import ellipse_texture
    from tsuya.method.latlong import Environment

    S, hl = 128, ellipse_texture()
    fp, pos = (1.0, 0.3), (0.37, v)
    ctx = engine.ctx
    env = LayerEnv(
        textures.upload_highlight(ctx, hl), textures.constant(ctx, (0, 0, 0, 0)), fp, 1.0
    )
    cb = CubeBuilder(ctx, engine.programs, S, 1, mipmaps=False)
    try:
        cb.update(0, env, pos)
        got = np.frombuffer(cb.cubes[0].read(face), np.float16).reshape(S, S, 4).astype(float)
    finally:
        cb.release()
        env.release()
    E = Environment(hl.astype(np.float64), fp, pos, np.zeros(4))
    n = 16  # samples per texel side
    r = 12  # texels each way around the pole
    iy, ix = np.mgrid[S // 2 - r : S // 2 + r, S // 2 - r : S // 2 + r]
    mean = np.zeros(iy.shape + (4,))
    for oy in (np.arange(n) + 0.5) / n:
        for ox in (np.arange(n) + 0.5) / n:
            c = np.stack([(ix + ox) / S, (iy + oy) / S], -1) * 2 - 1
            y = np.ones_like(c[..., 0])
            d = (
                np.stack([c[..., 0], y, c[..., 1]], -1)
                if face == 2
                else np.stack([c[..., 0], -y, -c[..., 1]], -1)
            )  # face_dir of +Y, -Y (shaders/cube_face.frag)
            mean += E.at(d)
    mean /= n * n
    err = np.abs(got[S // 2 - r : S // 2 + r, S // 2 - r : S // 2 + r] - mean).max(axis=-1)
    assert mean[..., 3].max() > 0.5  # the highlight is there
    print(
        f"pole {v}: max {err.max() * 255:.2f}/255, at the four pole texels "
        f"{err[r - 1 : r + 1, r - 1 : r + 1].max() * 255:.2f}/255"
    )
    # measured 2.2/255 and 0.3/255 (llvmpipe, Mesa 22.3.6)
    assert err.max() <= 5.0 / 255.0
    assert err[r - 1 : r + 1, r - 1 : r + 1].max() <= 2.0 / 255.0


@pytest.mark.parametrize("footprint", [(0.3, 0.1), (0.05, 0.4)])
def test_partial_updates_of_turned_footprints_equal_full_rebuilds(engine, footprint):
    """Keys that turn, scale and fade the footprint: the face boxes cover the turned
    footprint, across the seam and over both poles."""
    ctx = engine.ctx
    hl = textures.upload_highlight(ctx, band_texture())
    bg = textures.constant(ctx, (0.1, 0.2, 0.3, 1.0))
    env = LayerEnv(hl, bg, footprint, 1.0)
    partial = CubeBuilder(ctx, engine.programs, S, 1, shaped=True)
    full = CubeBuilder(ctx, engine.programs, S, 1, shaped=True)
    full.partial = False
    rng = np.random.default_rng(11)
    path = [
        Placement(0.5, 0.5),
        Placement(0.5, 0.5, rotation=30.0),
        Placement(0.5, 0.5, rotation=90.0, scale=(1.5, 0.7)),
        Placement(0.99, 0.4, rotation=60.0),  # across the seam
        Placement(0.01, 0.4, rotation=-120.0, opacity=0.5),
        Placement(0.3, 0.03, rotation=45.0),  # over the north pole
        Placement(0.31, 0.97, rotation=-80.0, scale=(2.0, 1.2)),  # and the south
    ]
    walk = np.cumsum(rng.normal(0.0, 0.03, (12, 2)), axis=0) + (0.95, 0.1)
    turns = np.cumsum(rng.normal(0.0, 25.0, 12))
    path += [
        Placement(float(a % 1.0), float(np.clip(b, 0, 1)), rotation=float(r))
        for (a, b), r in zip(walk, turns)
    ]
    small = []
    try:
        for pl in path:
            partial.update(0, env, pl)
            full.update(0, env, pl)
            np.testing.assert_array_equal(_faces(partial), _faces(full), err_msg=f"at {pl}")
            small.append(partial.texels < 6 * S * S)
        # the turned highlight is really there: a turn changes the cube
        before = _faces(full)
        full.update(0, env, Placement(0.5, 0.5, rotation=45.0))
        assert np.any(_faces(full) != before)
    finally:
        partial.release()
        full.release()
        env.release()
    assert sum(small) >= len(path) // 2  # most updates stay partial


def test_turned_footprint_boxes_cover_every_sample():
    rect = (0.98, 0.06, 0.25, 0.15)
    for rot in (20.0, 90.0, -135.0):
        boxes = footprint_boxes(rect, 128, rot)
        rng = np.random.default_rng(5)
        s, t = rng.uniform(0.0, 1.0, (2, 3000))  # the texture's extent
        xt, yt = (s - 0.5) * 2.0 * rect[2], (t - 0.5) * rect[3]
        r = np.radians(rot)
        u = np.mod(rect[0] + (xt * np.cos(r) + yt * np.sin(r)) / 2.0, 1.0)
        v = rect[1] - xt * np.sin(r) + yt * np.cos(r)
        keep = (v >= 0.0) & (v <= 1.0)
        face, fs, ft = face_coords(from_latlong(u[keep], v[keep]))
        for f, x, y in zip(face, fs * 128, ft * 128):
            x0, y0, x1, y1 = boxes[int(f)]
            assert x0 <= x <= x1 and y0 <= y <= y1, (rot, f)


def test_an_unshaped_cube_builder_refuses_a_turned_placement(engine):
    ctx = engine.ctx
    hl = textures.upload_highlight(ctx, band_texture())
    env = LayerEnv(hl, textures.constant(ctx, (0, 0, 0, 0)), (0.2, 0.1), 1.0)
    cb = CubeBuilder(ctx, engine.programs, 16, 1)
    try:
        assert cb.update(0, env, Placement(0.5, 0.5, scale=(2.0, 1.0)))  # scale is fine
        with pytest.raises(ValueError, match="shaped"):
            cb.update(0, env, Placement(0.5, 0.5, rotation=10.0))
    finally:
        cb.release()
        env.release()
