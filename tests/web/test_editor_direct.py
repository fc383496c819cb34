"""Direct manipulation in the editor on Godette, in headless Chromium at 1366 x 768 against
a real `tsuya serve` (the shared Godette, used in place; skipped when absent).

She is posed (`a`, eyes to the camera, a mouth expression) from the page; a hair band and
one pinned sparkle per eye are made with at most 10 actions per layer, counted: the
band's pieces picked by clicking, its highlight dragged on the model (each step solved
live; the drag's end by tsuya.aim on the page's scene, checked here against `aim_at` in
this process) and kept as a key when the frame changes; each sparkle's mask picked (a new
layer starts centred on its mask as seen) and pinned by one click. The saved scene
renders the editor's pixels exactly, and in its 24-frame turntable each star's peak (a
gaussian in its place, as tests/test_aim.py checks the sample jobs) stays within 2 px of
the pinned point's projection wherever that point is visible, through the mask and
highlight AOVs. Also: the workspace (preview, scrubber, key table) on one 1366 x 768
screen with no sideways scroll, every control with an accessible name, no broken image
before the first frame, the mask and hover overlays, a region pick (a UV island), the
footprint's scale and rotation handles, arrow keys on the preview and the lat-long panel,
undo back to the state before with no stale message, the job name over a reload, and
pose, expression and gaze in the saved scene.

Set TSUYA_UPDATE_DOCS=1 to write the screenshot to docs/editor_direct.png.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zipfile

import numpy as np
import pytest
from PIL import Image

from tests.support.avatars import godette
from tests.support.highlights import gaussian, peak
from tests.support.paths import ROOT
from tests.web.support import (
    BATCH_TOL_FRACTION,
    BATCH_TOL_MAX,
    at_settings,
    idle,
    new_page,
    open_editor,
    preview,
    state,
)
from tests.web.test_editor_godette import FACE, HAIR, inside, wait

EYES = (41, 42)  # her eyes (left, right: tsuya inspect)
STEP = 2
MAX_ACTIONS = 10  # per layer (issue 19)

_MESHES: dict = {}


def page_scene(service, page):
    """(job, scene, camera) of the page's current state, built in this process."""
    from tsuya.rendering.frame import frame_inputs
    from tsuya.scene import build_scene, load_job_mesh, mesh_key
    from tsuya.sequence import FrameAngles
    from tsuya.spec import parse_spec
    from tsuya.web.jobspec import scene_spec
    from tsuya.web.routes import EditorState

    sc = page.evaluate("window.tsuya.scene")
    payload = page.evaluate("window.tsuya.payload()") | {"override": None}
    st = EditorState.model_validate(payload).as_state()
    job = parse_spec(scene_spec(sc, st), service.storage / "ui" / "scenes" / sc["id"])
    key = mesh_key(job)
    if key not in _MESHES:
        _MESHES[key] = load_job_mesh(job)
    scene = build_scene(job, _MESHES[key])
    f = FrameAngles(0, (st["view"]["rx"], st["view"]["ry"]), (st["light"]["rx"], st["light"]["ry"]))
    return job, scene, frame_inputs(job, scene, f).camera


def piece_ids(service, page) -> np.ndarray:
    _, scene, cam = page_scene(service, page)
    r = page.evaluate("window.tsuya.state.resolution")
    ys, xs = np.mgrid[0:r:STEP, 0:r:STEP] + 0.5
    return scene.piece_at(cam, xs, ys)


class Actions:
    """Counts what the user does, per layer."""

    def __init__(self, page):
        self.page, self.n = page, {}
        self.layer = None

    def __call__(self, fn, *a, **kw):
        self.n[self.layer] = self.n.get(self.layer, 0) + 1
        out = fn(*a, **kw)
        idle(self.page, 120_000)
        return out


def screen(page, x, y):
    page.locator("#preview").scroll_into_view_if_needed()
    box = page.locator("#preview").bounding_box()
    res = page.evaluate("window.tsuya.state.resolution")
    return box["x"] + x * box["width"] / res, box["y"] + y * box["height"] / res


def click_at(page, x, y):
    page.mouse.click(*screen(page, x, y))


def drag_on_model(page, a, b, steps=6) -> list:
    """Drag on the preview from pixel a to b; per step, the pixel the render solved (the
    drag is live: each step is drawn where the pointer is)."""
    page.mouse.move(*screen(page, *a))
    page.mouse.down()
    solved = []
    for k in range(1, steps + 1):
        t = k / steps
        page.mouse.move(*screen(page, a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t))
        page.wait_for_function("window.tsuya.settled()")
        aims = page.evaluate("window.tsuya.frame.aims") or [{}]
        solved.append(aims[0].get("pixel"))
    page.mouse.up()
    return solved


def overlay_counts(page) -> dict:
    """Pixels of the preview's overlay: tinted as the mask (blue) and as hovered (yellow)."""
    return page.evaluate(
        """() => { const c = document.querySelector('#overlay');
          const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
          let mask = 0, hover = 0;
          for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0) {
            if (d[i + 2] > d[i] + 60) mask++; else if (d[i] > d[i + 2] + 60) hover++; }
          return { mask, hover }; }"""
    )


def unnamed_controls(page) -> list[str]:
    """Visible controls (and file inputs) without an accessible name."""
    return page.evaluate(
        """() => [...document.querySelectorAll('input, select, button, textarea, canvas[tabindex],'
                + ' [role=application]')]
          .filter((e) => e.offsetParent !== null || e.type === 'file')
          .filter((e) => !((e.getAttribute('aria-label') || '').trim()
              || (e.labels && [...e.labels].some((l) => l.textContent.trim()))
              || (e.title || '').trim()
              || (e.tagName === 'BUTTON' && e.textContent.trim())))
          .map((e) => e.id || e.outerHTML.slice(0, 80))"""
    )


@pytest.fixture
def small_page(browser, service):
    with new_page(browser, 1366, 768) as pg:
        yield pg


def test_godette_band_and_pinned_sparkles_by_direct_manipulation(
    small_page, service, tmp_path, failure_dir
):
    from tsuya.aim import aim_at

    page = small_page
    vrm = godette()
    open_editor(page, service)
    # no broken image before the first frame
    assert page.evaluate("document.querySelector('#preview').getAttribute('src')") is None
    assert page.evaluate("getComputedStyle(document.querySelector('#preview')).visibility") == (
        "hidden"
    )
    assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth")  # empty
    page.set_input_files("#up-mesh", str(vrm))
    page.click("#upload")
    wait(page, "window.tsuya.frame !== null", timeout=120_000)
    assert page.evaluate("getComputedStyle(document.querySelector('#preview')).visibility") == (
        "visible"
    )

    # ------------------------------------------------ the workspace at 1366 x 768
    assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth"), (
        page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
    )
    for sel in ("#preview", "#scrub", "#latlong", "#keys-table", "#layer", "#tool"):
        box = page.locator(sel).bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 1366, (sel, box)
    # on one screen: preview, scrubber and the key table at its tallest (its max-height)
    for sel in ("#preview-box", "#scrub", "#tool"):
        box = page.locator(sel).bounding_box()
        assert box["y"] + box["height"] <= 768, (sel, box)
    tb = page.locator(".table-box").bounding_box()
    tallest = page.evaluate(
        "parseFloat(getComputedStyle(document.querySelector('.table-box')).maxHeight)"
    )
    assert tb["y"] + tallest <= 768, (tb, tallest)
    assert unnamed_controls(page) == []

    # ------------------------------------------------ her pose from the page (issue 22)
    assert not page.is_hidden("#pose-box")
    page.select_option("#pose", "a")
    idle(page, 120_000)
    page.select_option("#look-kind", "camera")
    idle(page, 120_000)
    names = page.evaluate("window.tsuya.scene.mesh_info.avatar.expressions")
    mouth = next(n for n in ("a", "aa") if n in names)  # the mouth opens; her eyes stay
    page.fill(f'#expressions input[type=number][data-name="{mouth}"]', "0.5")
    page.press(f'#expressions input[type=number][data-name="{mouth}"]', "Tab")
    idle(page, 120_000)
    assert page.evaluate("window.tsuya.payload()")["expressions"] == {mouth: 0.5}
    assert page.evaluate("window.tsuya.payload().pose") == "a"
    ids = piece_ids(service, page)
    assert set(HAIR) | set(EYES) <= set(np.unique(ids).tolist())

    act = Actions(page)
    # ------------------------------------------------ the hair band (layer 0)
    act.layer = "hair_band"
    act(page.select_option, "#tool", "pick")
    for p in HAIR:
        act(click_at, page, *inside(ids, p))
    assert state(page)["layers"][0]["mask"]["pieces"] == HAIR
    act(page.select_option, "#tool", "place")
    a, b = inside(ids, 2), inside(ids, 34)
    live = act(drag_on_model, page, a, b)
    steps = [[a[0] + (b[0] - a[0]) * k / 6, a[1] + (b[1] - a[1]) * k / 6] for k in range(1, 7)]
    assert live == [pytest.approx(s, abs=1e-3) for s in steps], live
    ov = state(page)["override"]
    _, scene, cam = page_scene(service, page)
    want = aim_at(scene, 0, cam, pixel=b)  # the same solver, in this process
    assert ov["layer"] == 0 and "pixel" not in ov
    assert (ov["u"], ov["v"]) == pytest.approx((want.u, want.v), abs=1e-6)
    assert page.evaluate("window.tsuya.frame.positions[0]") == pytest.approx([ov["u"], ov["v"]])
    # the frame changes: the dragged position is keyed at the angles it was put at
    view0 = state(page)["view"]
    act(page.fill, "#scrub", "6")
    wait(page, "window.tsuya.state.layers[0].keys.length === 1")
    k = state(page)["layers"][0]["keys"][0]
    assert k["view"] == view0 and (k["u"], k["v"]) == pytest.approx((ov["u"], ov["v"]), abs=1e-6)
    assert state(page)["override"] is None and "kept before the angles changed" in (
        page.inner_text("#message")
    )

    # ------------------------------------------------ one pinned sparkle per eye
    ids = piece_ids(service, page)  # at frame 6, her view turned
    pins = {}
    for layer, eye, name in ((1, EYES[0], "sparkle"), (2, EYES[1], "sparkle_2")):
        act.layer = name
        if layer == 2:
            act(page.select_option, "#add-layer-kind", "sparkle")
            act(page.click, "#add-layer")
            wait(page, "window.tsuya.state.layers.length === 3")
        else:
            act(page.select_option, "#layer", "1")
        assert page.evaluate("window.tsuya.state.layer") == layer
        act(page.select_option, "#tool", "pick")
        act(click_at, page, *inside(ids, eye))
        assert state(page)["layers"][layer]["mask"]["pieces"] == [eye]
        # a new layer starts centred on its mask as seen: the map's centre, on the eye
        assert page.evaluate("window.tsuya.refreshMap()")  # the map at the frame shown
        m = page.evaluate("window.tsuya.map")
        c = m["centre"]
        assert c["piece"] == eye and c["seen"]
        assert state(page)["layers"][layer]["position"] == pytest.approx([c["u"], c["v"]], abs=1e-6)
        act(page.select_option, "#tool", "pin")
        act(click_at, page, *c["pixel"])
        pin = state(page)["layers"][layer]["pin"]
        assert pin["piece"] == eye
        fp = page.evaluate(f"window.tsuya.frame.pins[{layer}]")
        assert fp["pixel"] == pytest.approx(c["pixel"], abs=0.01) and fp["fade"] > 0
        pins[name] = pin
    assert all(n <= MAX_ACTIONS for n in act.n.values()), act.n
    print("\nactions per layer:", json.dumps(act.n))
    assert [x["name"] for x in state(page)["layers"]] == ["hair_band", "sparkle", "sparkle_2"]

    # ------------------------------------------------ overlays and handles, arrow keys
    page.mouse.move(5, 5)  # off the preview
    page.select_option("#tool", "pick")
    page.select_option("#layer", "0")
    idle(page)
    assert page.evaluate("window.tsuya.refreshMap()")
    m = page.evaluate("window.tsuya.map")
    tinted = overlay_counts(page)  # the mask (blue), nothing hovered yet
    assert m["cells"] > 50 and tinted["hover"] == 0
    assert tinted["mask"] == pytest.approx(m["cells"] * m["step"] ** 2, rel=0.02), (tinted, m)
    ids = piece_ids(service, page)
    page.mouse.move(*screen(page, *inside(ids, FACE)))  # hover: the piece under the pointer
    wait(page, "window.tsuya.map !== null")
    hovered = overlay_counts(page)
    face_px = int((ids == FACE).sum()) * STEP**2
    assert hovered["hover"] == pytest.approx(face_px, rel=0.1), (hovered, face_px)
    page.mouse.move(5, 5)
    assert overlay_counts(page)["hover"] == 0
    # a region of a piece (here: a UV island of her hair cap, which holds the bangs too)
    page.select_option("#pick-by", "uv")
    idle(page)
    kept = state(page)
    click_at(page, *inside(ids, HAIR[0]))
    wait(page, "(window.tsuya.state.layers[0].mask.regions || []).length === 1")
    (reg,) = state(page)["layers"][0]["mask"]["regions"]
    assert reg["piece"] == HAIR[0] and reg["by"] == "uv", reg
    assert page.inner_text("#message").startswith(f"region {reg['region'] + 1} of ")
    page.click("#undo")
    idle(page)
    assert state(page) == kept
    page.select_option("#pick-by", "piece")
    page.mouse.move(5, 5)

    # the footprint's handles on the model (place tool): scale, then rotation
    page.select_option("#tool", "place")
    idle(page)
    assert page.evaluate("window.tsuya.refreshMap()")
    h = page.evaluate("window.tsuya.handles()")
    assert h is not None, "no handles"
    shape0 = page.evaluate("window.tsuya.frame.shapes[0]")
    kept = state(page)
    c, s = np.array([h["c"]["x"], h["c"]["y"]]), np.array([h["scale"]["x"], h["scale"]["y"]])
    page.mouse.move(*screen(page, *s))
    page.mouse.down()
    page.mouse.move(*screen(page, *(c + 1.5 * (s - c))), steps=4)
    page.mouse.up()
    idle(page)
    ov = state(page)["override"]
    assert ov["scale"][0] == pytest.approx(1.5 * shape0["scale"][0], rel=0.02), (ov, shape0)
    assert ov["scale"][1] == pytest.approx(1.5 * shape0["scale"][1], rel=0.02)
    assert page.evaluate("window.tsuya.refreshMap()")
    h = page.evaluate("window.tsuya.handles()")
    c, r = np.array([h["c"]["x"], h["c"]["y"]]), np.array([h["rot"]["x"], h["rot"]["y"]])
    a = np.radians(30.0)  # 30 degrees counter-clockwise on the screen (y down)
    d = r - c
    turned = c + [d[0] * np.cos(a) + d[1] * np.sin(a), -d[0] * np.sin(a) + d[1] * np.cos(a)]
    page.mouse.move(*screen(page, *r))
    page.mouse.down()
    page.mouse.move(*screen(page, *turned), steps=4)
    page.mouse.up()
    idle(page)
    rot = state(page)["override"]["rotation"] - shape0["rotation"]
    assert (rot + 180) % 360 - 180 == pytest.approx(30.0, abs=1.0), rot
    for _ in range(2):
        page.click("#undo")
        idle(page)
    assert state(page) == kept

    # arrow keys move the highlight, on the preview and on the lat-long panel
    before = page.evaluate("window.tsuya.frame.positions[0]")
    kept = state(page)
    page.focus("#preview-box")
    page.keyboard.press("ArrowRight")
    idle(page)
    du = (state(page)["override"]["u"] - before[0] + 0.5) % 1.0 - 0.5  # u wraps
    assert du == pytest.approx(0.005, abs=1e-9)
    page.focus("#latlong")
    page.keyboard.press("Shift+ArrowDown")  # v stays: the band's key shares this Δrx
    idle(page)
    assert state(page)["override"]["v"] == pytest.approx(before[1], abs=1e-9)
    assert "so v stays" in page.inner_text("#pos-info")
    page.keyboard.press("Shift+ArrowLeft")  # Shift: 5 times as far
    idle(page)
    du = (state(page)["override"]["u"] - before[0] + 0.5) % 1.0 - 0.5
    assert du == pytest.approx(0.005 - 0.025, abs=1e-9)
    u = page.evaluate("window.tsuya.frame.positions[0][0]")
    assert u == pytest.approx(state(page)["override"]["u"], abs=1e-6)  # drawn there
    for _ in range(2):  # undo: the two nudges gone (the one that kept v made no step)
        page.keyboard.press("Control+z")
    idle(page)
    assert state(page) == kept
    assert page.inner_text("#message").startswith("undone")
    assert unnamed_controls(page) == []  # with keys, three layers and her expressions shown

    # ------------------------------------------------ the job name persists
    page.fill("#job-name", "godette_pins")
    page.press("#job-name", "Tab")
    page.reload()
    idle(page, 120_000)
    assert page.input_value("#job-name") == "godette_pins"

    # ------------------------------------------------ the saved scene renders the editor's pixels
    page.fill("#scrub", "12")
    idle(page)
    shown = preview(page)
    drawn_at = page.evaluate("window.tsuya.frame.settings")
    with page.expect_download() as dl:
        page.click("#save-scene")
    assert dl.value.suggested_filename == "godette_pins.zip"
    with zipfile.ZipFile(io.BytesIO(open(dl.value.path(), "rb").read())) as z:
        z.extractall(tmp_path)
    folder = tmp_path / "godette_pins"
    from tsuya.io.images import read_pixels_raw, write_exr
    from tsuya.rendering.batch import render_job
    from tsuya.spec import load_job, parse_spec

    job = load_job(folder / "job.json")
    sp = job.spec
    assert sp.pose == "a" and sp.look_at == "camera" and sp.sequence.frames == 24
    assert json.loads((folder / "job.json").read_text())["expressions"] == {mouth: 0.5}
    assert [h.pin is not None for h in sp.highlights] == [False, True, True]
    # the saved job is at the defaults, the preview a draft of it (docs/accuracy.md): at
    # the draft's settings the batch frame is the preview
    saved = json.loads((folder / "job.json").read_text())
    job = parse_spec(at_settings(saved, drawn_at), folder, sandbox=False)
    m = render_job(job, frames=[sp.outputs.first_frame + 12], out_dir=folder / "out")
    batch = np.asarray(Image.open(folder / "out" / m["frames"][0]["files"]["png"]).convert("RGBA"))
    d = np.abs(batch.astype(int) - shown.astype(int))
    n_diff, n_px = int((d > 0).any(axis=2).sum()), d.shape[0] * d.shape[1]
    print(f"saved scene vs the editor's frame: {n_diff} of {n_px} pixels differ")
    assert d.max() <= BATCH_TOL_MAX and (d > 0).mean() <= BATCH_TOL_FRACTION, (
        d.max(),
        (d > 0).mean(),
    )

    # the screenshot of docs/editor.md: the workspace at 1366 x 768, the band's mask tinted
    # and its handles on the model (TSUYA_UPDATE_DOCS=1 writes it)
    page.select_option("#tool", "place")
    page.select_option("#layer", "0")
    idle(page)
    assert page.evaluate("window.tsuya.refreshMap()")
    page.evaluate("window.scrollTo(0, 0)")
    shot = tmp_path / "editor_direct.png"
    page.screenshot(path=str(shot))
    if os.environ.get("TSUYA_UPDATE_DOCS"):
        shutil.copyfile(shot, ROOT / "docs" / "editor_direct.png")

    # ------------------------------------------------ the turntable: each star on its pin
    write_exr(folder / "gauss.exr", gaussian().astype(np.float32), list("RGBA"), ["float"] * 4)
    doc = json.loads((folder / "job.json").read_text())
    names = [h["name"] for h in doc["highlights"]]
    for h in doc["highlights"]:
        if "pin" in h:
            h["texture"] = "gauss.exr"  # same footprint: its peak is a point
    doc["outputs"] = {"dir": "turn", "name": "t", "png": None,
                      "exr": {"aovs": ["highlight"] + [f"{n}.mask" for n in names]}}  # fmt: skip
    tj = parse_spec(doc, folder)
    tm = render_job(tj)
    assert len(tm["frames"]) == 24
    shown_n, worst = 0, 0.0
    for rec in tm["frames"]:
        px, info = read_pixels_raw(folder / "turn" / rec["files"]["exr"])
        ch = lambda c: px[..., info["channels"].index(c)]  # noqa: B023
        alpha = ch("highlight.A")
        for name in ("sparkle", "sparkle_2"):
            pin, mask = rec["pins"][name], ch(f"{name}.mask") > 0
            if pin["fade"] == 0.0:
                assert float((alpha * mask).max(initial=0.0)) < 1e-3, (rec["frame"], name)
                continue
            shown_n += 1
            x, y = (int(c) for c in pin["pixel"])
            assert mask[y, x], (rec["frame"], name)
            err = float(np.hypot(*(peak(alpha, mask) - pin["pixel"])))
            worst = max(worst, err)
            if err > 2.0:
                failure_dir.save(
                    f"editor_pins_{rec['frame']}_{name}", np.stack([alpha, mask * 0.3, alpha], -1)
                )
            assert err <= 2.0, (rec["frame"], name, err)
    print(f"editor's pinned sparkles: {shown_n} shown in 24 frames, worst peak {worst:.2f} px")
    assert shown_n >= 20
    assert not page.errors, page.errors
