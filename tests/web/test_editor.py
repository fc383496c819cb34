"""The key editor in real headless Chromium against a real `tsuya serve` on loopback.

One walk through the paper's section 3.3: load the demo, drag the highlight on the
lat-long panel, add two keys at different light angles, delete and undo, reload,
scrub a light sweep, save the key file, submit a job. Checked: the saved key file
(spec.KeyFile), that the preview changed where the highlight is (pixels, against the
batch renderer's highlight AOV), and that the batch renderer (runner.render_job) given
the saved keys renders the editor's preview for the same angles.

Set TSUYA_UPDATE_DOCS=1 to write the editor's screenshot to docs/key_editor.png.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.support.paths import ROOT
from tsuya.spec import KeyFile, parse_spec

# Identical pipeline (same spec, same build, same shader variant, same GL): the batch
# frame equals the editor's preview. The tolerance only allows for a 1-level rounding
# difference in a handful of pixels, should the driver ever reorder a computation.
BATCH_TOL_MAX = 1  # 8-bit levels
BATCH_TOL_FRACTION = 1e-3  # of pixels allowed to differ at all


def idle(page, timeout=30_000):
    page.wait_for_function("window.tsuya.idle() && window.tsuya.frame !== null", timeout=timeout)


def preview(page) -> np.ndarray:
    b64 = page.evaluate("window.tsuya.previewBase64()")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(b64))).convert("RGBA"))


def set_number(page, sel: str, value):
    page.fill(sel, str(value))
    page.press(sel, "Tab")
    idle(page)


def canvas_xy(page, u, v):
    box = page.locator("#latlong").bounding_box()
    p = page.evaluate(f"window.tsuya.latlongPoint({u}, {v})")
    return box["x"] + p["x"] * box["width"], box["y"] + p["y"] * box["height"]


def drag(page, a, b, steps=16, path=None) -> list[tuple[float, float]]:
    """Drag on the lat-long panel from (u, v) a to b (or along `path`), one render per
    step; returns per step (server render + PNG ms, round trip ms: pointer move -> the
    new preview shown on the page, as the test sees it)."""
    pts = path or [
        (a[0] + (b[0] - a[0]) * k / steps, a[1] + (b[1] - a[1]) * k / steps)
        for k in range(1, steps + 1)
    ]
    page.mouse.move(*canvas_xy(page, *a))
    page.mouse.down()
    times = []
    for p in pts:
        t0 = time.perf_counter()
        page.mouse.move(*canvas_xy(page, *p))
        page.wait_for_function("window.tsuya.settled()")
        times.append(
            (page.evaluate("window.tsuya.frame.total_ms"), (time.perf_counter() - t0) * 1e3)
        )
    page.mouse.up()
    idle(page)
    return times


def state(page) -> dict:
    return page.evaluate("JSON.parse(JSON.stringify(window.tsuya.state))")


class Batch:
    """The batch path: a job folder with the scene's files, runner.render_job."""

    def __init__(self, service, scene: dict, tmp: Path):
        from tsuya.runner import Renderer

        self.src = service.storage / "ui" / "scenes" / scene["id"]
        self.scene, self.tmp = scene, tmp
        self.renderer = Renderer()
        self.n = 0

    def render(self, payload: dict, *, sequence=None, frame=0, keys: Path | None = None, aovs=()):
        from tsuya.io.images import read_pixels_raw
        from tsuya.runner import render_job
        from tsuya.web.editor import scene_spec
        from tsuya.web.routes import EditorState

        self.n += 1
        d = self.tmp / f"job{self.n}"
        d.mkdir()
        for f in self.src.iterdir():
            if f.is_file() and not f.name.startswith("."):
                shutil.copyfile(f, d / f.name)
        st = EditorState.model_validate(payload).as_state()
        ov = st.pop("override", None)
        if ov is not None:  # an explicit dragged position is the layer's fixed position, no keys
            st["layers"][ov["layer"]].update(position=[ov["u"] % 1.0, ov["v"]], keys=[])
        outputs = {"name": "b", "png": {"bits": 8}, "exr": {"aovs": list(aovs)} if aovs else None}
        spec = scene_spec(self.scene, st, sequence=sequence, outputs=outputs)
        if keys is not None:
            shutil.copyfile(keys, d / "keys.json")
            spec["highlights"][0]["keys"] = "keys.json"
        job = parse_spec(spec, d)
        m = render_job(job, frames=[frame], out_dir=d / "out", renderer=self.renderer)
        rec = m["frames"][0]
        png = np.asarray(Image.open(d / "out" / rec["files"]["png"]).convert("RGBA"))
        hl = None
        if aovs:
            px, info = read_pixels_raw(d / "out" / rec["files"]["exr"])
            hl = px[..., info["channels"].index("highlight.A")]
        return png, hl, rec

    def close(self):
        self.renderer.release()


def dilate(m: np.ndarray, r: int) -> np.ndarray:
    out = m.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(m, dy, 0), dx, 1)
    return out


def test_editor_walkthrough(page, service, tmp_path):
    url = service.url
    page.goto(url + "/ui")
    page.evaluate("localStorage.clear()")
    page.reload()
    page.click("#load-demo")
    idle(page)
    assert "demo loaded" in page.inner_text("#message")
    scene = page.evaluate("window.tsuya.scene")
    assert [x["name"] for x in scene["layers"]] == ["hair_band", "sparkle"]

    # ------------------------------------------------ start from no keys on the hair band
    page.click("#clear-keys")
    page.wait_for_function("window.tsuya.state.layers[0].keys.length === 0")
    idle(page)
    set_number(page, "#view-rx-num", -10)
    set_number(page, "#view-ry-num", 0)
    set_number(page, "#light-rx-num", -30)
    set_number(page, "#light-ry-num", 30)
    assert page.evaluate("window.tsuya.frame.positions[0]") == [0.5, 0.3]
    before, before_payload = preview(page), page.evaluate("window.tsuya.payload()")

    # ------------------------------------------------ drag the band: down and to the right
    times = drag(page, (0.5, 0.3), (0.60, 0.37))
    ov = state(page)["override"]
    assert ov["layer"] == 0 and abs(ov["u"] - 0.60) < 0.01 and abs(ov["v"] - 0.37) < 0.01, ov
    after, after_payload = preview(page), page.evaluate("window.tsuya.payload()")

    batch = Batch(service, scene, tmp_path)
    try:
        # the preview changed, and only where the band was or is now (the batch's highlight AOV)
        b0, hl0, _ = batch.render(before_payload, aovs=["highlight"])
        b1, hl1, _ = batch.render(after_payload, aovs=["highlight"])
        changed = np.abs(after.astype(int) - before.astype(int)).max(axis=2) > 2
        where = dilate((hl0 > 0.01) | (hl1 > 0.01), 2)
        assert changed.sum() > 500, changed.sum()
        assert (changed & ~where).sum() <= 0.002 * changed.sum(), (changed & ~where).sum()
        # a larger v is lower on the lat-long (rx > 0 tilts toward -Y): the band moved down
        ys = np.arange(after.shape[0])[:, None]
        cy0 = (ys * (hl0 > 0.5)).sum() / (hl0 > 0.5).sum()
        cy1 = (ys * (hl1 > 0.5)).sum() / (hl1 > 0.5).sum()
        assert cy1 > cy0 + 3, (cy0, cy1)
        # the editor's preview is the batch frame (EXR AOVs do not touch the PNG)
        diffs = []
        for a, b in ((before, b0), (after, b1)):
            d = np.abs(a.astype(int) - b.astype(int))
            diffs.append({"max": int(d.max()), "differing": float((d > 0).mean())})
            assert d.max() <= BATCH_TOL_MAX and (d > 0).mean() <= BATCH_TOL_FRACTION, (
                d.max(),
                (d > 0).mean(),
            )

        # ------------------------------------------------ two keys at different light angles
        page.click("#add-key")
        page.wait_for_function("window.tsuya.state.layers[0].keys.length === 1")
        idle(page)
        # v follows Δrx: a second key at the same Δrx would have to keep v, so tilt the light too
        set_number(page, "#light-rx-num", -45)
        set_number(page, "#light-ry-num", -40)
        assert state(page)["override"] is None  # angles changed: the keyed position
        p = page.evaluate("window.tsuya.frame.positions[0]")
        times += drag(page, tuple(p), (0.42, 0.27))
        page.click("#add-key")
        page.wait_for_function("window.tsuya.state.layers[0].keys.length === 2")
        idle(page)
        keys = state(page)["layers"][0]["keys"]
        assert [(k["light"]["rx"], k["light"]["ry"]) for k in keys] == [(-30, 30), (-45, -40)]

        # select, delete, undo; a conflicting key is refused without losing anything
        page.click("#keys-table tbody tr:nth-child(1) td:first-child")
        page.wait_for_function("window.tsuya.state.selectedKey === 0")
        assert state(page)["light"] == {"rx": -30, "ry": 30}  # selecting a key shows its angles
        page.click("#delete-key")
        page.wait_for_function("window.tsuya.state.layers[0].keys.length === 1")
        page.click("#undo")
        page.wait_for_function("window.tsuya.state.layers[0].keys.length === 2")
        idle(page)
        set_number(page, "#view-rx-num", 0)  # key 1's light, view ry 0 -> key 1's Δry, another u
        drag(page, tuple(page.evaluate("window.tsuya.frame.positions[0]")), (0.7, 0.3), steps=3)
        page.click("#add-key")
        page.wait_for_function("document.querySelector('#message').textContent.includes('refused')")
        assert "dry=" in page.inner_text("#message") and state(page)["layers"][0]["keys"] == keys
        set_number(page, "#view-rx-num", -10)

        # bad value: a clear message, the value is not taken
        page.fill("#gamma-num", "3")
        page.press("#gamma-num", "Tab")
        assert "between 0 and 1" in page.inner_text("#message")
        assert state(page)["layers"][0]["gamma"] == 0.9

        # a reload keeps the work in progress
        page.reload()
        idle(page)
        assert state(page)["layers"][0]["keys"] == keys
        assert page.inner_text("#keys-count").startswith("(2")

        # ------------------------------------------------ scrub a light sweep over the keys
        page.select_option("#seq-kind", "light_sweep")
        page.select_option("#seq-axis", "ry")
        set_number(page, "#seq-start", -60)
        set_number(page, "#seq-degrees", 120)
        set_number(page, "#seq-frames", 13)
        us = []
        for i in range(13):
            page.fill("#scrub", str(i))
            idle(page)
            assert state(page)["light"]["ry"] == pytest.approx(-60 + 10 * i)
            us.append(page.evaluate("window.tsuya.frame.positions[0][0]"))
        # smooth (monotone) between the keys: u goes from key 2's u (at ry -40) to key 1's (at 30)
        k1, k2 = keys
        i_lo, i_hi = 2, 9  # ry = -40 and 30
        assert us[i_lo] == pytest.approx(k2["u"], abs=1e-6) and us[i_hi] == pytest.approx(
            k1["u"], abs=1e-6
        )
        seg = np.array(us[i_lo : i_hi + 1])
        assert np.all(np.diff(seg) >= -1e-9), us
        frame_i = 5  # light ry = -10, between the keys
        page.fill("#scrub", str(frame_i))
        idle(page)
        scrub_png, scrub_payload = preview(page), page.evaluate("window.tsuya.payload()")
        scrub_frame = page.evaluate("window.tsuya.frame")

        # ------------------------------------------------ save the key file
        with page.expect_download() as dl:
            page.click("#save-keys")
        saved = tmp_path / "hair_band.json"
        dl.value.save_as(saved)
        assert dl.value.suggested_filename == "hair_band.json"
        kf = KeyFile.model_validate_json(saved.read_text())
        assert kf.version == 1 and kf.interpolation == "smooth" and tuple(kf.v_range) == (0.22, 0.4)
        assert len(kf.keys) == 2
        assert (
            kf.keys[0].view.rx,
            kf.keys[0].view.ry,
            kf.keys[0].light.rx,
            kf.keys[0].light.ry,
        ) == (-10, 0, -30, 30)
        assert (
            kf.keys[1].view.rx,
            kf.keys[1].view.ry,
            kf.keys[1].light.rx,
            kf.keys[1].light.ry,
        ) == (-10, 0, -45, -40)
        assert abs(kf.keys[0].u - 0.60) < 0.01 and abs(kf.keys[0].v - 0.37) < 0.01
        assert abs(kf.keys[1].u - 0.42) < 0.01 and abs(kf.keys[1].v - 0.27) < 0.01
        assert kf.model_dump(mode="json")["keys"] == keys

        # ------------------------------------------------ the batch render of the saved keys
        seq = {
            "kind": "light_sweep",
            "axis": "ry",
            "start": -60,
            "degrees": 120,
            "frames": 13,
            "endpoint": True,
        }
        bpng, _, rec = batch.render(scrub_payload, sequence=seq, frame=frame_i, keys=saved)
        assert rec["light"] == [-30, -10] and rec["highlights"]["hair_band"] == pytest.approx(
            scrub_frame["positions"][0]
        )
        d = np.abs(bpng.astype(int) - scrub_png.astype(int))
        diffs.append({"max": int(d.max()), "differing": float((d > 0).mean())})
        assert d.max() <= BATCH_TOL_MAX and (d > 0).mean() <= BATCH_TOL_FRACTION, (
            d.max(),
            (d > 0).mean(),
        )
    finally:
        batch.close()

    # ------------------------------------------------ submit the sweep as a job (queued: no workers here)
    page.fill("#job-name", "sweep")
    page.click("#submit-job")
    page.wait_for_function("document.querySelector('#job-status').dataset.job", timeout=30_000)
    jid = page.evaluate("document.querySelector('#job-status').dataset.job")
    j = httpx.get(f"{url}/v1/jobs/{jid}").json()
    assert j["name"] == "sweep" and j["frames"]["total"] == 13 and j["state"] == "queued"

    # ------------------------------------------------ the live update time at 384²
    c = page.evaluate("window.tsuya.frame.positions[0]")
    circle = [
        (c[0] + 0.08 * np.sin(t), c[1] + 0.04 * np.cos(t) - 0.04)
        for t in np.linspace(0, 2 * np.pi, 41)[1:]
    ]
    times += drag(page, tuple(c), None, path=circle)
    page.click("#revert-pos")
    idle(page)
    server, rt = np.array(times).T
    q = lambda x: {
        "n": len(x),
        "p50": round(float(np.percentile(x, 50)), 1),
        "p95": round(float(np.percentile(x, 95)), 1),
        "max": round(float(x.max()), 1),
    }
    report = {
        "server_render_png_ms": q(server),
        "drag_step_roundtrip_ms": q(rt),
        "batch_vs_preview": diffs,
    }
    print("\nlive update at 384² while dragging:", json.dumps(report))
    (tmp_path / "latency.json").write_text(json.dumps(report))
    # Speed is the bench's to report (`tsuya bench`: the live preview row). Here only a
    # pathology is caught: a drag that rebuilt the scene per step would cost seconds.
    assert report["server_render_png_ms"]["p50"] <= 1000, report

    # ------------------------------------------------ the screenshot for the README
    page.set_viewport_size({"width": 1480, "height": 820})
    page.fill("#scrub", "4")
    idle(page)
    shot = tmp_path / "key_editor.png"
    page.screenshot(path=str(shot))
    if os.environ.get("TSUYA_UPDATE_DOCS"):
        shutil.copyfile(shot, ROOT / "docs" / "key_editor.png")
    assert not page.errors, page.errors


def test_bad_uploads_are_named(page, service, tmp_path):
    """A bad file gets a message naming its field, on the page and from the API."""
    from tsuya.demo import make_demo_assets

    make_demo_assets(tmp_path)
    (tmp_path / "broken.glb").write_bytes(b"glTF-not-really")
    (tmp_path / "bad_keys.json").write_text('{"version": 1, "interpolation": "cubic", "keys": []}')
    page.goto(service.url + "/ui")
    page.set_input_files("#up-mesh", str(tmp_path / "broken.glb"))
    page.set_input_files("#up-texture", str(tmp_path / "hair_band.png"))
    page.click("#upload")
    page.wait_for_function("document.querySelector('#message').className === 'error'")
    assert page.inner_text("#message").startswith("files: mesh:")

    page.set_input_files("#up-mesh", str(tmp_path / "head.glb"))
    page.set_input_files("#up-keys", str(tmp_path / "bad_keys.json"))
    page.click("#upload")
    page.wait_for_function(
        "document.querySelector('#message').textContent.includes('keys.interpolation')"
    )

    page.set_input_files("#up-keys", [])
    page.click("#upload")
    idle(page)
    assert "files loaded" in page.inner_text("#message")
    assert page.evaluate("window.tsuya.scene.groups") == ["eyes", "hair", "head"]

    r = httpx.post(
        service.url + "/ui/api/scenes", files={"mesh": ("m.txt", b"x"), "texture": ("t.png", b"y")}
    )
    assert r.status_code == 415 and r.json()["field"] == "mesh"
    assert not page.errors, page.errors
