"""The shader variant (gl/variant.py), without GL: the targets and defines a scene, its
settings and its outputs compile, so that no job pays for code it does not use."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.support.sphere import CEL, camera, icosphere, sphere_scene
from tests.test_accuracy import HL
from tsuya.errors import SpecError
from tsuya.gl.variant import targets, variant
from tsuya.method.keys import Placement
from tsuya.method.proxies import CapsuleProxy
from tsuya.quality.auto import RenderSettings

CUBE = RenderSettings("cube", 64, False, "none", 1)
DIRECT = RenderSettings("direct", None, False, "none", 1)


def scene(layers, aovs=(), mesh=None, aa="none"):
    cam = camera(0.0, 0.0, w=32)
    return sphere_scene(layers, cam, "cube", 64, aa, CEL, mesh or icosphere(2), aovs, 2, "color")


def defines(layers, settings=CUBE, aovs=(), png_bits=None, max_targets=8):
    sc = scene(layers, aovs)
    t = targets(sc.job.spec, settings)
    if png_bits is not None:
        t = replace(t, png_bits=png_bits)
    return variant(sc, settings, t, max_targets)


def layer(**kw):
    return {"hl": HL, "footprint": (0.3, 0.3), "place": (0.5, 0.5), **kw}


def test_the_plain_job_compiles_nothing_it_does_not_use():
    v = defines([layer(gamma=0.0, name="a")])
    d = v.defines
    assert d["NUM_LAYERS"] == 1 and d["NUM_PSEUDO"] == 0 and v.pslot == (-1,)
    assert d["ENV_CUBE"] and not d["ENV_DIRECT"]
    assert not any(
        d[k]
        for k in (
            "MAT_TEXTURE",
            "BASE_VERTEX",
            "CEL_LINEAR",
            "SHADE_TEXTURE",
            "ALPHA_MASK",
            "ALPHA_BLEND",
            "MASK_FACES",
            "MASK_TEXTURE",
            "PROXY_CAPSULE",
            "FOOTPRINT_SHAPE",
            "LOOKUP_AOVS",
        )
    )
    assert v.target_names == ("beauty",) and v.exr_names == ("beauty",)
    assert v.outline_defines is None and not v.shaped
    assert defines([layer(gamma=0.0)], DIRECT).defines["ENV_DIRECT"]


def test_pseudo_normal_slots_only_for_gamma_above_zero():
    v = defines([layer(gamma=0.0), layer(gamma=0.5), layer(gamma=1.0)])
    assert v.pslot == (-1, 0, 1) and v.defines["NUM_PSEUDO"] == 2
    assert v.defines["LAYER_PSLOT"] == "int[](-1,0,1)"


def test_aovs_and_layer_aovs_are_packed_into_targets():
    aovs = ("Z", "highlight", "a.u", "a.mask", "b.v")
    v = defines([layer(name="a"), layer(name="b")], aovs=aovs)
    assert v.target_names == ("beauty", "highlight", "Z", "lookup0")
    assert v.exr_names == ("beauty", "highlight", "Z", "a.u", "a.mask", "b.v")
    assert v.lookup_slots == {
        "a.u": ("lookup0", 0),
        "a.mask": ("lookup0", 1),
        "b.v": ("lookup0", 2),
    }
    d = v.defines
    assert (d["TARGET_HIGHLIGHT"], d["TARGET_Z"], d["TARGET_LOOKUP_0"]) == (1, 2, 3)
    assert d["LOOKUP_0"] == "vec4(lk[0].x,lk[0].z,lk[1].y,0.0)"
    assert d["NUM_TARGETS"] == 4 and d["LOOKUP_AOVS"]


def test_the_frame_pass_writes_the_png_only_without_anti_aliasing():
    plain = defines([layer()], png_bits=8)
    assert plain.png_in_shade and plain.defines["TARGET_PNG"] == 1
    assert plain.defines["NUM_TARGETS"] == 2
    ssaa = RenderSettings("cube", 64, False, "ssaa", 2)
    v = defines([layer()], ssaa, png_bits=8)
    assert not v.png_in_shade and v.defines["TARGET_PNG"] is None


def test_shaped_footprints_and_capsules_only_where_used():
    turned = layer(place=Placement(0.5, 0.5, (1.0, 1.0), 30.0, 1.0))
    assert defines([turned], DIRECT).defines["FOOTPRINT_SHAPE"]
    assert not defines([turned]).defines["FOOTPRINT_SHAPE"]  # the cube has its own
    assert defines([turned]).shaped
    scaled = layer(place=Placement(0.5, 0.5, (2.0, 0.5)))  # scale alone: the same program
    assert not defines([scaled], DIRECT).defines["FOOTPRINT_SHAPE"]
    cap = CapsuleProxy(np.array([0.0, -0.5, 0.0]), np.array([0.0, 0.5, 0.0]), 0.5)
    d = defines([layer(), layer(center=cap)]).defines
    assert d["PROXY_CAPSULE"] and d["LAYER_CAPSULE"] == "bool[](false,true)"
    assert not defines([layer(center=cap, gamma=0.0)]).defines["PROXY_CAPSULE"]


def test_masks_compile_their_code():
    upper = icosphere(2).positions[icosphere(2).faces].mean(axis=1)[:, 1] > 0.0
    assert defines([layer(face_mask=upper)]).defines["MASK_FACES"]


def test_too_many_targets_is_a_spec_error():
    aovs = ("diffuse", "highlight", "N", "Nb", "Z") + tuple(
        f"l{i}.{w}" for i in range(4) for w in ("u", "v", "mask")
    )
    layers = [layer(name=f"l{i}") for i in range(4)]
    with pytest.raises(SpecError) as e:
        defines(layers, aovs=aovs, max_targets=8)
    assert e.value.field == "outputs.exr.aovs" and "at most 8" in e.value.reason
    assert defines(layers, aovs=aovs, max_targets=9).defines["NUM_TARGETS"] == 9
