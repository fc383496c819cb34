"""Expression weights, binary outputs and override rules (tsuya.method.expressions),
against VRMC_vrm-1.0/expressions.md."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.method.expressions import (
    ColorBind,
    Expression,
    MorphBind,
    UvBind,
    applied,
    material_colors,
    morph_weights,
    preset_name,
    uv_transforms,
)


def _set(**overrides):
    e = {
        "blink": Expression("blink", True, morphs=(MorphBind(3, 0, 1.0),)),
        "blinkLeft": Expression("blinkLeft", True, is_binary=True, morphs=(MorphBind(3, 1, 1.0),)),
        "lookUp": Expression("lookUp", True, morphs=(MorphBind(3, 2, 1.0),)),
        "aa": Expression("aa", True, morphs=(MorphBind(3, 3, 1.0),)),
        "happy": Expression("happy", True, morphs=(MorphBind(3, 4, 0.5), MorphBind(3, 0, 0.25))),
    }
    e.update(overrides)
    return e


def test_weights_accumulate_over_binds():
    """sum over the binds of weight x applied value, not clamped (three-vrm)."""
    ex = _set()
    w = applied(ex, {"blink": 1.0, "happy": 0.6, "aa": 1.7})
    assert w["aa"] == 1.0  # asked values are clamped to [0, 1]
    mw = morph_weights(ex, w)
    assert mw[(3, 0)] == pytest.approx(1.0 + 0.25 * 0.6)
    assert mw[(3, 4)] == pytest.approx(0.3)
    assert mw[(3, 1)] == 0.0


def test_binary_expressions_switch_at_one_half():
    ex = _set()
    assert applied(ex, {"blinkLeft": 0.5})["blinkLeft"] == 0.0
    assert applied(ex, {"blinkLeft": 0.51})["blinkLeft"] == 1.0


@pytest.mark.parametrize("happy", [0.3, 1.0])
def test_block_removes_and_blend_attenuates_the_procedural_ones(happy):
    ex = _set(
        happy=Expression(
            "happy", True, override_blink="block", override_look_at="blend", override_mouth="none"
        )
    )
    w = applied(ex, {"happy": happy, "blink": 1.0, "lookUp": 0.8, "aa": 0.9})
    assert w["blink"] == 0.0  # block: any output above 0
    assert w["lookUp"] == pytest.approx(0.8 * (1.0 - happy))  # blend: by the output
    assert w["aa"] == pytest.approx(0.9)  # none
    assert w["happy"] == happy
    assert applied(ex, {"happy": 0.0, "blink": 1.0})["blink"] == 1.0  # no output, no override


def test_override_amounts_add_up_and_a_binary_overrider_counts_its_output():
    ex = _set(
        happy=Expression("happy", True, override_look_at="blend"),
        angry=Expression("angry", True, is_binary=True, override_look_at="blend"),
    )
    assert applied(ex, {"happy": 0.3, "angry": 0.4, "lookUp": 1.0})["lookUp"] == pytest.approx(0.7)
    # angry is binary: 0.6 outputs 1, which blends lookUp away entirely
    assert applied(ex, {"happy": 0.3, "angry": 0.6, "lookUp": 1.0})["lookUp"] == 0.0


def test_an_overridden_binary_expression_is_suppressed_entirely():
    ex = _set(happy=Expression("happy", True, override_blink="blend"))
    w = applied(ex, {"happy": 0.2, "blinkLeft": 1.0, "blink": 1.0})
    assert w["blink"] == pytest.approx(0.8) and w["blinkLeft"] == 0.0


def test_an_override_of_its_own_kind_is_ignored():
    ex = _set(blink=Expression("blink", True, override_blink="block"))
    assert applied(ex, {"blink": 1.0, "blinkLeft": 1.0})["blinkLeft"] == 1.0


def test_material_values_move_from_their_base_by_each_weight():
    ex = {
        "a": Expression("a", colors=(ColorBind(0, "color", (1.0, 0.0, 0.0, 1.0)),),
                        uvs=(UvBind(1, (2.0, 2.0), (0.5, 0.0)),)),
        "b": Expression("b", colors=(ColorBind(0, "color", (0.0, 0.0, 1.0, 1.0)),)),
    }  # fmt: skip
    base = {(0, "color"): (0.5, 0.5, 0.5, 1.0)}
    got = material_colors(ex, {"a": 0.5, "b": 0.5}, lambda m, k: base[(m, k)])
    np.testing.assert_allclose(got[(0, "color")], [0.5, 0.0, 0.5, 1.0])  # base + both deltas
    s, o = uv_transforms(ex, {"a": 0.5}, lambda m: ((1.0, 1.0), (0.0, 0.0)))[1]
    np.testing.assert_allclose(s, [1.5, 1.5])
    np.testing.assert_allclose(o, [0.25, 0.0])


def test_vrm0_preset_names_map_to_vrm1():
    assert preset_name("joy") == "happy" and preset_name("blink_l") == "blinkLeft"
    assert preset_name("a") == "aa" and preset_name("happy") == "happy"
    assert preset_name("my_custom") == "my_custom"
