"""A real avatar in the editor, in headless Chromium against a real `tsuya serve`.

The shared Godette (VRM 0.x, used in place from ../shared/assets; skipped when absent) is
uploaded as a mesh alone, then: her VRM meta is shown; she is framed (full, head, bust,
a camera distance); her hair is picked by clicking the preview (the hair cap and bangs,
then the three buns, one of them off and on again) and one eye for the sparkle; both
layers are keyed on a turntable (u-only drags: with Shift, and where the keys share
Δrx), the sparkle with a shape (rotation, opacity); the whole scene is saved, and the
saved job, read by `spec.load_job` and rendered by `rendering.batch.render_job`, gives the frame
the editor showed. Where she is, is the renderer's own answer: `Scene.piece_at` on the
page's job, in this process.

Set TSUYA_UPDATE_DOCS=1 to write the editor's screenshot to docs/key_editor.png.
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
from tests.support.paths import JOBS, ROOT
from tests.web.support import (
    BATCH_TOL_FRACTION,
    BATCH_TOL_MAX,
    at_settings,
    drag,
    idle,
    open_editor,
    preview,
    set_number,
    state,
)

HAIR = [2, 34, 35, 36]  # Godette's hair cap with the bangs, and the buns (tsuya inspect)
EYE = 41  # one flat eye
FACE = 32  # her face
STEP = 2  # the piece map's pixel step


def wait(page, js, timeout=60_000):
    page.wait_for_function(js, timeout=timeout)
    idle(page, timeout)


_MESHES = {}


def piece_map(service, page) -> np.ndarray:
    """(H / STEP, W / STEP) piece ids of the page's current frame, at pixel centres."""
    from tsuya.rendering.frame import frame_inputs
    from tsuya.scene import build_scene, load_job_mesh
    from tsuya.sequence import FrameAngles
    from tsuya.spec import parse_spec
    from tsuya.web.jobspec import scene_spec
    from tsuya.web.routes import EditorState

    scene = page.evaluate("window.tsuya.scene")
    st = EditorState.model_validate(page.evaluate("window.tsuya.payload()")).as_state()
    job = parse_spec(scene_spec(scene, st), service.storage / "ui" / "scenes" / scene["id"])
    if scene["id"] not in _MESHES:
        _MESHES[scene["id"]] = load_job_mesh(job)
    sc = build_scene(job, _MESHES[scene["id"]])
    f = FrameAngles(0, (st["view"]["rx"], st["view"]["ry"]), (st["light"]["rx"], st["light"]["ry"]))
    cam = frame_inputs(job, sc, f).camera
    r = st["resolution"]
    ys, xs = np.mgrid[0:r:STEP, 0:r:STEP] + 0.5
    return sc.piece_at(cam, xs, ys)


def inside(ids: np.ndarray, piece: int) -> tuple[float, float]:
    """A frame pixel (x, y) well inside `piece`: of its map cells whose neighbours all show
    it, the one nearest their centroid."""
    m = ids == piece
    core = m.copy()
    for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        core &= np.roll(np.roll(m, dy, 0), dx, 1)
    ys, xs = np.nonzero(core if core.any() else m)
    assert len(ys), f"piece {piece} is not in view"
    k = np.argmin((ys - ys.mean()) ** 2 + (xs - xs.mean()) ** 2)
    return (xs[k] + 0.5) * STEP, (ys[k] + 0.5) * STEP


def click_piece(page, ids, piece, layer: int, expect_in: bool):
    x, y = inside(ids, piece)
    page.locator("#preview").scroll_into_view_if_needed()  # a control below may have scrolled
    box = page.locator("#preview").bounding_box()
    res = page.evaluate("window.tsuya.state.resolution")
    page.mouse.click(box["x"] + x * box["width"] / res, box["y"] + y * box["height"] / res)
    has = "" if expect_in else "!"
    wait(page, f"{has}window.tsuya.state.layers[{layer}].mask.pieces.includes({piece})")


def test_godette_framed_picked_keyed_saved(page, service, tmp_path):
    vrm = godette()
    open_editor(page, service)
    page.set_input_files("#up-mesh", str(vrm))
    page.click("#upload")
    wait(page, "window.tsuya.frame !== null", timeout=120_000)
    assert "files loaded: VRM 0.x 'Low-Poly Godette'" in page.inner_text("#message")

    # ------------------------------------------------ her meta, her layers
    assert page.inner_text("#meta-title") == "Low-Poly Godette"
    assert page.inner_text("#meta-authors") == "SirRichard94"
    assert page.inner_text("#meta-license") == "CC_BY"
    assert page.inner_text("#meta-commercial") == "allowed"
    assert page.inner_text("#meta-redistribution") == "yes"
    scene = page.evaluate("window.tsuya.scene")
    assert [x["name"] for x in scene["layers"]] == ["hair_band", "sparkle"]
    assert len(scene["mesh_info"]["pieces"]) == 49
    # the stock textures keep their aspect: the band is 512 x 96, the sparkle square
    w, h = scene["layers"][0]["footprint"]
    assert w / h == pytest.approx((512 / 96) / 2, rel=1e-3)
    w, h = scene["layers"][1]["footprint"]
    assert w / h == pytest.approx(0.5, rel=1e-3)
    assert page.is_checked("#keep-aspect")
    set_number(page, "#fp-w-num", 0.6)  # the height follows the width
    w, h = state(page)["layers"][0]["footprint"]
    assert w == 0.6 and w / h == pytest.approx((512 / 96) / 2, rel=1e-3)

    # ------------------------------------------------ framing: whole, head, bust, a distance
    face = {}
    for fr in ("full", "head", "bust"):
        page.select_option("#cam-frame", fr)
        wait(page, f"window.tsuya.payload().camera.frame === '{fr}'")
        ids = piece_map(service, page)  # the renderer's own framing, cast in this process
        shown = preview(page)[::STEP, ::STEP, 3] > 0
        assert (shown == (ids >= 0)).mean() > 0.97, fr  # the preview is framed so
        face[fr] = int((ids == FACE).sum())
    assert face["full"] < face["bust"] < face["head"], face  # her face grows as framed closer
    assert face["head"] > 3 * face["full"], face
    auto = page.evaluate("window.tsuya.frame.camera.distance")
    page.uncheck("#dist-auto")
    idle(page)
    assert state(page)["camera"]["distance"] == pytest.approx(auto, rel=1e-3)
    set_number(page, "#distance", round(2 * auto, 3))  # twice as far: her face a quarter
    assert page.evaluate("window.tsuya.frame.rebuilt") is False  # the camera is per frame
    far = piece_map(service, page)
    assert ((preview(page)[::STEP, ::STEP, 3] > 0) == (far >= 0)).mean() > 0.97
    assert (far == FACE).sum() == pytest.approx(face["bust"] / 4, rel=0.2), face
    page.check("#dist-auto")
    idle(page)

    # ------------------------------------------------ pick her hair, then an eye, by clicking
    assert set(HAIR) | {EYE} <= set(np.unique(ids).tolist())  # the bust framing's map
    set_number(page, "#intensity-num", 0)
    dark = preview(page)
    set_number(page, "#intensity-num", 0.9)
    for p in HAIR:
        click_piece(page, ids, p, 0, True)
        assert f"piece {p} " in page.inner_text("#message")
    click_piece(page, ids, 35, 0, False)  # a click again takes it out ...
    click_piece(page, ids, 35, 0, True)  # ... and in
    assert state(page)["layers"][0]["mask"] == {"materials": [], "parts": [], "pieces": HAIR}
    chips = page.eval_on_selector_all(
        "#mask-pieces .chip", "cs => cs.map(c => [+c.dataset.piece, c.title])"
    )  # the mask shows each piece with its part and material
    assert chips == [
        [2, "BodyMesh · Body, 139 faces"],
        *([p, "FaceMesh · Face, 80 faces"] for p in HAIR[1:]),
    ]
    # the band lights her hair and nothing else: what it adds lies on the picked pieces
    lit = np.abs(preview(page).astype(int) - dark.astype(int)).max(axis=2)[::STEP, ::STEP] > 2
    on_hair = np.isin(ids, HAIR)
    near_hair = on_hair | np.roll(on_hair, 1, 0) | np.roll(on_hair, -1, 0)
    near_hair |= np.roll(near_hair, 1, 1) | np.roll(near_hair, -1, 1)
    assert lit.sum() > 50 and (lit & ~near_hair).sum() <= 0.01 * lit.sum(), (
        lit.sum(),
        (lit & ~near_hair).sum(),
    )
    page.select_option("#layer", "1")
    idle(page)
    click_piece(page, ids, EYE, 1, True)
    assert state(page)["layers"][1]["mask"]["pieces"] == [EYE]

    # ------------------------------------------------ key both layers on a turntable
    page.select_option("#seq-kind", "turntable")
    set_number(page, "#seq-start", -30)
    set_number(page, "#seq-degrees", 60)
    set_number(page, "#seq-frames", 5)
    page.fill("#scrub", "0")
    idle(page)
    assert state(page)["view"]["ry"] == -30
    # the sparkle, no keys yet: with Shift a drag moves u only
    p0 = page.evaluate("window.tsuya.frame.positions[1]")
    page.keyboard.down("Shift")
    drag(page, tuple(p0), (p0[0] + 0.06, p0[1] + 0.08), steps=4)
    page.keyboard.up("Shift")
    ov = state(page)["override"]
    assert ov["layer"] == 1 and ov["v"] == p0[1] and abs(ov["u"] - (p0[0] + 0.06)) < 0.01, ov
    set_number(page, "#rotation-num", 20)
    page.click("#add-key")
    wait(page, "window.tsuya.state.layers[1].keys.length === 1")
    assert state(page)["layers"][1]["keys"][0]["rotation"] == 20
    page.fill("#scrub", "4")
    idle(page)
    set_number(page, "#rotation-num", -20)
    set_number(page, "#opacity-num", 0.6)
    page.click("#add-key")
    wait(page, "window.tsuya.state.layers[1].keys.length === 2")
    k = state(page)["layers"][1]["keys"][1]
    assert (k["rotation"], k["opacity"], k["view"]["ry"]) == (-20, 0.6, 30)
    # the hair band: a key at frame 0 dragged anywhere, then at frame 4 the drag keeps v
    # (the keys share Δrx on a turntable) and the key is taken, not refused
    page.select_option("#layer", "0")
    idle(page)
    page.fill("#scrub", "0")
    idle(page)
    p0 = page.evaluate("window.tsuya.frame.positions[0]")
    drag(page, tuple(p0), (p0[0] + 0.05, p0[1] - 0.05), steps=4)
    page.click("#add-key")
    wait(page, "window.tsuya.state.layers[0].keys.length === 1")
    v0 = state(page)["layers"][0]["keys"][0]["v"]
    page.fill("#scrub", "4")
    idle(page)
    assert "drag: u only" in page.inner_text("#pos-info")
    p4 = page.evaluate("window.tsuya.frame.positions[0]")
    drag(page, tuple(p4), (p4[0] - 0.07, p4[1] + 0.1), steps=4)
    assert state(page)["override"]["v"] == v0
    page.click("#add-key")
    wait(page, "window.tsuya.state.layers[0].keys.length === 2")
    assert "refused" not in page.inner_text("#message")
    hair_keys = state(page)["layers"][0]["keys"]
    assert [k["v"] for k in hair_keys] == [v0, v0] and hair_keys[1]["view"]["ry"] == 30

    # ------------------------------------------------ save the scene; the batch renders it
    page.fill("#scrub", "2")  # view ry 0, between the keys
    idle(page)
    shown = preview(page)
    keyed = page.evaluate("window.tsuya.frame")
    page.fill("#job-name", "godette_editor")
    with page.expect_download() as dl:
        page.click("#save-scene")
    assert dl.value.suggested_filename == "godette_editor.zip"
    with zipfile.ZipFile(io.BytesIO(open(dl.value.path(), "rb").read())) as z:
        assert sorted(z.namelist()) == [
            "godette_editor/assets/Godette_vrm_v4.vrm",
            "godette_editor/assets/hair_band.png",
            "godette_editor/assets/sparkle.png",
            "godette_editor/job.json",
            "godette_editor/keys/hair_band.json",
            "godette_editor/keys/sparkle.json",
        ]
        z.extractall(tmp_path)
    folder = tmp_path / "godette_editor"
    from tsuya.rendering.batch import render_job
    from tsuya.spec import KeyFile, load_job, parse_spec

    job = load_job(folder / "job.json")
    sp = job.spec
    # the saved job is at the defaults; the preview was a draft of it: drawn at the
    # draft's settings, the batch frame is the preview
    saved = json.loads((folder / "job.json").read_text())
    job = parse_spec(at_settings(saved, keyed["settings"]), folder, sandbox=False)
    assert [h.name for h in sp.highlights] == ["hair_band", "sparkle"]
    assert sp.highlights[0].mask.pieces == HAIR and sp.highlights[1].mask.pieces == [EYE]
    assert sp.sequence.kind == "turntable" and sp.sequence.frames == 5
    for h in sp.highlights:  # the key files are the inline keys
        kf = KeyFile.model_validate_json((folder / "keys" / f"{h.name}.json").read_text())
        assert kf == h.keys
    assert [k.rotation for k in sp.highlights[1].keys.keys] == [20, -20]
    m = render_job(job, frames=[3], out_dir=folder / "out")  # the sequence's third frame
    rec = m["frames"][0]
    assert rec["view"] == [-5, 0] and m["mesh"]["vrm"]["meta"]["title"] == "Low-Poly Godette"
    assert rec["highlights"]["hair_band"] == pytest.approx(keyed["positions"][0])
    batch = np.asarray(Image.open(folder / "out" / rec["files"]["png"]).convert("RGBA"))
    d = np.abs(batch.astype(int) - shown.astype(int))
    assert d.max() <= BATCH_TOL_MAX and (d > 0).mean() <= BATCH_TOL_FRACTION, (
        d.max(),
        (d > 0).mean(),
    )

    # ------------------------------------------------ live update at 384² while dragging her band
    c = keyed["positions"][0]
    circle = [
        (c[0] + 0.06 * np.sin(t), c[1] + 0.03 * np.cos(t) - 0.03)
        for t in np.linspace(0, 2 * np.pi, 25)[1:]
    ]
    times = drag(page, tuple(c), None, path=circle)
    server = np.array([t[0] for t in times])
    report = {"p50_ms": round(float(np.median(server)), 1), "max_ms": round(float(server.max()), 1)}
    print("\nGodette live update at 384² while dragging (server render + PNG):", json.dumps(report))
    # Speed is the bench's to report (`tsuya bench`: the Godette live row); a drag that
    # rebuilt the scene per step would cost seconds
    assert report["p50_ms"] <= 1000, report

    # ------------------------------------------------ the screenshot for the README:
    # the sample job's hair band keys and shaped sparkle keys opened into the layers (the
    # sample job pins its sparkles, which the editor does not do yet: these are keyed
    # round the turn, u by hand, each tilting as it goes)
    page.click("#revert-pos")
    turn = [(90, 0.1091, 20.0), (60, 0.2756, 20.0), (30, 0.4549, 10.0), (0, 0.6426, 0.0),
            (-30, 0.8187, -10.0), (-60, 0.9836, -20.0), (-90, 1.146, -20.0)]  # fmt: skip
    sparkle = tmp_path / "eye_l_keys.json"
    sparkle.write_text(json.dumps({"version": 1, "keys": [
        {"view": {"rx": -5, "ry": ry}, "light": {"rx": -30, "ry": 30}, "u": u, "v": 0.6,
         "rotation": rot} for ry, u, rot in turn]}))  # fmt: skip
    for layer, path in ((1, sparkle), (0, JOBS / "keys" / "hair_band.json")):
        page.select_option("#layer", str(layer))
        page.set_input_files("#open-keys", str(path))
        wait(page, f"document.querySelector('#message').textContent.startsWith('{path.name}')")
    assert state(page)["layers"][1]["keys"][0]["rotation"] == 20  # shape keys read
    page.fill("#scrub", "2")  # she faces the camera
    idle(page)
    page.set_viewport_size({"width": 1480, "height": 1000})
    page.evaluate("window.scrollTo(0, 0)")
    shot = tmp_path / "key_editor.png"
    page.screenshot(path=str(shot))
    if os.environ.get("TSUYA_UPDATE_DOCS"):
        shutil.copyfile(shot, ROOT / "docs" / "key_editor.png")
    assert not page.errors, page.errors
