"""The key editor in real headless Chromium against a real `tsuya serve` on loopback.

One walk through the paper's section 3.3: load the demo, drag the highlight on the
lat-long panel, add two keys at different light angles, delete and undo, reload,
scrub a light sweep, save the key file, submit a job. Checked: the saved key file
(spec.KeyFile), that the preview changed where the highlight is (pixels, against the
batch renderer's highlight AOV), and that the batch renderer (rendering.batch.render_job) given
the saved keys renders the editor's preview for the same angles.
"""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest

from tests.web.support import (
    BATCH_TOL_FRACTION,
    BATCH_TOL_MAX,
    Batch,
    dilate,
    drag,
    idle,
    open_editor,
    preview,
    set_number,
    state,
)
from tsuya.spec import KeyFile


def test_editor_walkthrough(page, service, tmp_path):
    url = service.url
    open_editor(page, service, demo="")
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
    before_settings = page.evaluate("window.tsuya.frame.settings")

    # ------------------------------------------------ drag the band: down and to the right
    times = drag(page, (0.5, 0.3), (0.60, 0.37))
    ov = state(page)["override"]
    assert ov["layer"] == 0 and abs(ov["u"] - 0.60) < 0.01 and abs(ov["v"] - 0.37) < 0.01, ov
    after, after_payload = preview(page), page.evaluate("window.tsuya.payload()")
    after_settings = page.evaluate("window.tsuya.frame.settings")

    batch = Batch(service, scene, tmp_path)
    try:
        # the preview changed, and only where the band was or is now (the batch's highlight AOV)
        b0, hl0, _ = batch.render(before_payload, aovs=["highlight"], settings=before_settings)
        b1, hl1, _ = batch.render(after_payload, aovs=["highlight"], settings=after_settings)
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
        # the refused, dragged position is not dropped when the view changes: the page
        # tries to key it, and asks before letting it go (here: yes)
        asked = []
        page.once("dialog", lambda d: (asked.append(d.message), d.accept()))
        set_number(page, "#view-rx-num", -10)
        assert asked and "could not be keyed" in asked[0]
        assert state(page)["override"] is None and state(page)["view"]["rx"] == -10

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
        bpng, _, rec = batch.render(
            scrub_payload,
            sequence=seq,
            frame=frame_i,
            keys=saved,
            settings=scrub_frame["settings"],
        )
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

    # a file over the upload limit is named, with its size and the limit in MB, before it
    # is sent (the service would refuse the whole body unread); sparse: nothing is written
    limit = page.evaluate("window.tsuya.info.max_upload_bytes")
    assert limit == 64 * 1024 * 1024
    with open(tmp_path / "big avatar.vrm", "wb") as f:
        f.truncate(80_000_000)
    page.set_input_files("#up-mesh", str(tmp_path / "big avatar.vrm"))
    page.click("#upload")
    assert page.inner_text("#message") == (
        "files: mesh: big avatar.vrm is 80.0 MB, over the upload limit of 67.1 MB"
    )
    page.set_input_files("#up-mesh", str(tmp_path / "head.glb"))
    with open(tmp_path / "huge.png", "wb") as f:
        f.truncate(70_000_000)
    page.set_input_files("#up-texture", str(tmp_path / "huge.png"))
    page.click("#upload")
    assert page.inner_text("#message") == (
        "files: texture: huge.png is 70.0 MB, over the upload limit of 67.1 MB"
    )
    layers = state(page)["layers"]
    page.set_input_files("#swap-texture-file", str(tmp_path / "huge.png"))  # a layer's texture
    assert page.inner_text("#message") == (
        "texture: huge.png is 70.0 MB, over the upload limit of 67.1 MB"
    )
    assert state(page)["layers"] == layers

    r = httpx.post(
        service.url + "/ui/api/scenes", files={"mesh": ("m.txt", b"x"), "texture": ("t.png", b"y")}
    )
    assert r.status_code == 415 and r.json()["field"] == "mesh"
    assert not page.errors, page.errors


def test_texture_swapped_in_place_on_the_page(page, service, tmp_path):
    """A layer's texture changed from the page: its mask, keys and pin stay, and the saved
    scene holds only the textures in use, under their own names."""
    import io
    import zipfile

    from PIL import Image

    open_editor(page, service, demo="avatar_vrm0")
    page.fill("#job-name", "swapped")
    page.press("#job-name", "Tab")
    before = state(page)["layers"]
    shown = preview(page)
    Image.new("RGBA", (64, 32), (255, 255, 255, 255)).save(tmp_path / "my star.png")
    page.select_option("#layer", "0")
    page.set_input_files("#swap-texture-file", str(tmp_path / "my star.png"))
    page.wait_for_function("!!window.tsuya.state.layers[0].texture")
    idle(page)
    after = state(page)["layers"]
    assert "hair_band now shows my star.png" in page.inner_text("#message")
    assert page.input_value("#layer-texture") == after[0]["texture"]
    assert page.evaluate("document.querySelector('#layer-texture').selectedOptions[0].text") == (
        "my star.png"
    )
    for k in ("mask", "keys", "pin", "name", "position"):
        assert after[0].get(k) == before[0].get(k), k
    assert after[1] == before[1]
    assert np.abs(preview(page).astype(int) - shown.astype(int)).max() > 10  # it is drawn
    with page.expect_download() as dl:
        page.click("#save-scene")
    with zipfile.ZipFile(io.BytesIO(open(dl.value.path(), "rb").read())) as z:
        names = z.namelist()
        job = json.loads(z.read("swapped/job.json"))
    textures = [h["texture"] for h in job["highlights"]]
    assert textures[0] == "assets/my_star.png", textures
    assert sorted(n for n in names if n.endswith((".png", ".exr"))) == sorted(
        {f"swapped/{x}" for x in textures}
    ), names  # only the textures in use: the stock hair band is gone
    kept = [{k: v for k, v in x["mask"].items() if v} for x in before]  # empty lists left out
    assert [h.get("mask") for h in job["highlights"]] == kept
    # undo: the previous texture
    page.click("#undo")
    idle(page)
    assert state(page)["layers"][0].get("texture") is None
    assert page.inner_text("#message").startswith("undone")
    assert not page.errors, page.errors


def _saved_job(page, name: str) -> dict:
    import io
    import zipfile

    page.fill("#job-name", name)
    page.press("#job-name", "Tab")
    with page.expect_download() as dl:
        page.click("#save-scene")
    with zipfile.ZipFile(io.BytesIO(open(dl.value.path(), "rb").read())) as z:
        return json.loads(z.read(f"{name}/job.json"))


def test_pose_expression_and_gaze_from_the_page(page, service):
    """Issue 22's controls on the demo avatar (rigged by code, with a blink): the pose, an
    expression's weight and the gaze as yaw / pitch change the frame, survive a reload and
    are the saved job's `pose`, `expressions` and `look_at`; back at rest, as stored and
    0, the saved job has none of them (an unposed job, as before)."""
    open_editor(page, service, demo="avatar_vrm1")
    assert not page.is_hidden("#pose-box")
    names = page.evaluate("window.tsuya.scene.mesh_info.avatar.expressions")
    assert "blink" in names, names
    page.select_option("#cam-frame", "full")
    idle(page)
    rest = preview(page)
    page.select_option("#pose", "a")
    idle(page)
    posed = preview(page)
    assert (np.abs(posed.astype(int) - rest.astype(int)).max(axis=2) > 30).mean() > 0.01
    blink = '#expressions input[type=number][data-name="blink"]'
    set_number(page, blink, 1)
    page.select_option("#look-kind", "angles")
    assert not page.is_hidden("#look-angles")
    set_number(page, "#look-yaw", 20)
    set_number(page, "#look-pitch", -5)
    p = page.evaluate("window.tsuya.payload()")
    assert p["pose"] == "a" and p["expressions"] == {"blink": 1}
    assert p["look_at"] == {"yaw": 20, "pitch": -5}
    page.reload()
    idle(page)
    assert page.input_value("#pose") == "a" and page.input_value(blink) == "1"
    assert page.input_value("#look-kind") == "angles" and page.input_value("#look-yaw") == "20"
    job = _saved_job(page, "posed")
    assert job["pose"] == "a" and job["expressions"] == {"blink": 1}
    assert job["look_at"] == {"yaw": 20, "pitch": -5}
    page.select_option("#pose", "rest")
    set_number(page, blink, 0)
    page.select_option("#look-kind", "none")
    idle(page)
    assert not {"pose", "expressions", "look_at"} & set(_saved_job(page, "unposed"))
    assert not page.errors, page.errors
