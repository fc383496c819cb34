"""method/material.py (texture sampling, base and alpha, the cel per material) and the
reference's alpha cut-out on a textured mesh (method/reference.py with a Surface)."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.method.angles import direction
from tsuya.method.frame import Camera, Cel, Frame
from tsuya.method.material import MaterialShade, Texture, base_and_alpha, diffuse, sample
from tsuya.method.reference import Surface, render_mesh


def test_sample_bilinear_between_texel_centres():
    px = np.zeros((2, 2, 4))
    px[0, 0] = 1.0  # top-left texel
    t = Texture(px, ("clamp", "clamp"))
    # OpenGL UVs: (0.25, 0.75) is the top-left texel's centre
    np.testing.assert_allclose(sample(t, [[0.25, 0.75]])[0], 1.0)
    np.testing.assert_allclose(sample(t, [[0.5, 0.75]])[0], 0.5)  # half way to the right
    np.testing.assert_allclose(sample(t, [[0.5, 0.5]])[0], 0.25)
    rep = Texture(px, ("repeat", "repeat"))
    np.testing.assert_allclose(sample(rep, [[1.25, -0.25]]), sample(rep, [[0.25, 0.75]]))
    near = Texture(px, nearest=True)
    np.testing.assert_allclose(sample(near, [[0.45, 0.55]])[0], 1.0)


def test_mtoon_linear_ramp_is_linearstep():
    toony, shift = 0.8, -0.1
    lo, hi = -1 + toony - shift, 1 - toony - shift
    c = Cel((lo + hi) / 2, hi - lo, ramp="linear")
    t = np.linspace(-1, 1, 101)
    want = np.clip((t + shift - (-1 + toony)) / ((1 - toony) - (-1 + toony)), 0, 1)
    np.testing.assert_allclose(c.weight(t), want, atol=1e-12)
    step = Cel(0.3, 0.0, ramp="linear")
    np.testing.assert_array_equal(step.weight([0.29, 0.31]), [0.0, 1.0])


def test_shade_sources():
    base = np.array([[0.5, 0.5, 0.5]])
    tex = Texture(np.full((1, 1, 4), 0.4))
    cel = Cel(0.0, 0.0, lit=(1, 1, 1), shade=(0.2, 0.4, 0.6))
    uv = np.array([[0.5, 0.5]])
    for src, want in (
        ("base", [0.1, 0.2, 0.3]),
        ("flat", [0.2, 0.4, 0.6]),
        ("texture", [0.08, 0.16, 0.24]),
    ):
        m = MaterialShade(cel, shade_from=src, shade_texture=tex)
        np.testing.assert_allclose(diffuse(m, np.array([-1.0]), base, uv)[0], want)
        np.testing.assert_allclose(diffuse(m, np.array([1.0]), base, uv)[0], base[0])


def test_base_and_alpha_terms():
    tex = Texture(np.array([[[0.5, 1.0, 1.0, 0.25]]]))
    m = MaterialShade(
        Cel(), factor=(0.5, 1, 1, 0.8), use_texture=True, texture=tex, use_vertex=True
    )
    b, a = base_and_alpha(m, np.array([[0.5, 0.5]]), np.array([[1.0, 0.5, 1.0, 0.5]]))
    np.testing.assert_allclose(b[0], [0.25, 0.5, 1.0])
    np.testing.assert_allclose(a[0], 0.8 * 0.25 * 0.5)
    opaque_tex_alpha = MaterialShade(Cel(), texture=tex, use_texture=False, alpha_mode="MASK")
    _, a = base_and_alpha(opaque_tex_alpha, np.array([[0.5, 0.5]]), None)
    assert a[0] == pytest.approx(0.25)  # a MASK reads the texture's alpha even so


def test_reference_cuts_a_masked_texture(failure_dir):
    """A quad whose texture is opaque on its left half and clear on its right, in front of
    a second quad: MASK shows the back quad exactly on the right half; OPAQUE never."""
    w = 64
    cam = Camera(0.0, 0.0, np.zeros(3), 4.0, w, w, projection="orthographic", ortho_height=1.0)
    quad = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], float)
    pos = np.vstack([quad, quad * [2, 2, 1] - [0, 0, 0.5]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    uv = np.tile([[0, 0], [1, 0], [1, 1], [0, 1]], (2, 1)).astype(float)
    px = np.ones((1, 2, 4))
    px[0, 1, 3] = 0.0  # right texel clear
    tex = Texture(px, ("clamp", "clamp"), nearest=True)
    cel = Cel(0.0, 0.0, lit=(1, 1, 1), shade=(1, 1, 1))
    front = MaterialShade(cel, factor=(1, 0, 0, 1), texture=tex, alpha_mode="MASK")
    back = MaterialShade(cel, factor=(0, 0, 1, 1))
    fr = Frame(cam, direction(0, 0), cel)
    nrm = np.tile([0, 0, 1.0], (8, 1))
    ref = render_mesh(
        fr, pos, nrm, faces, ss=1, surface=Surface([front, back], np.array([0, 0, 1, 1]), uv)
    )
    img = ref["beauty"]
    left, right = img[16:48, 2:30], img[16:48, 34:62]
    np.testing.assert_allclose(left[..., :3], np.broadcast_to([1, 0, 0], left[..., :3].shape))
    np.testing.assert_allclose(right[..., :3], np.broadcast_to([0, 0, 1], right[..., :3].shape))
    assert (ref["face_id"][16:48, 34:62] >= 2).all()  # the data AOVs are the back quad's
    front.alpha_mode = "OPAQUE"
    ref = render_mesh(
        fr, pos, nrm, faces, ss=1, surface=Surface([front, back], np.array([0, 0, 1, 1]), uv)
    )
    assert (ref["beauty"][16:48, 2:62, 0] == 1.0).all()
