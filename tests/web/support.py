"""What the editor tests share: waiting for the page, reading its preview, dragging on the
lat-long panel, and the batch path (`rendering.batch.render_job` on the scene's files) that every
preview is compared with."""

from __future__ import annotations

import base64
import io
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image

from tsuya.spec import parse_spec

# Identical pipeline (same spec at the preview's settings, same build, same shader
# variant, same GL): the batch frame equals the editor's preview. The tolerance only allows for a 1-level rounding
# difference in a handful of pixels, should the driver ever reorder a computation.
BATCH_TOL_MAX = 1  # 8-bit levels
BATCH_TOL_FRACTION = 1e-3  # of pixels allowed to differ at all


def open_editor(page, service, demo: str | None = None) -> None:
    """The editor's page from a clean slate (its saved state cleared); with `demo`, that
    demo loaded ("" for the default one) and the first frame drawn."""
    page.goto(service.url + "/ui")
    page.evaluate("localStorage.clear()")
    page.reload()
    if demo is None:
        return
    if demo:
        page.select_option("#demo-which", demo)
    page.click("#load-demo")
    idle(page)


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


def at_settings(spec: dict, settings: dict | None) -> dict:
    """`spec` at a preview's settings (the frame info's `settings`): where a job leaves
    env or aa `auto`, a preview is a draft (quality.auto with `draft`; docs/accuracy.md),
    and the batch at the same settings draws the same frame."""
    if settings is None:
        return spec
    env, aa = settings["env"], settings["aa"]
    fixed = {"mode": env["mode"]}
    if env["mode"] == "cube":
        fixed["face_size"] = env["face_size"]
    out = {**spec, "env": {**spec.get("env", {}), **fixed}}
    out["aa"] = {"mode": aa["mode"]} if aa["mode"] == "none" else dict(aa)
    return out


class Batch:
    """The batch path: a job folder with the scene's files, rendering.batch.render_job."""

    def __init__(self, service, scene: dict, tmp: Path):
        self.src = service.storage / "ui" / "scenes" / scene["id"]
        self.scene, self.tmp = scene, tmp
        self.n = 0

    def render(
        self,
        payload: dict,
        *,
        sequence=None,
        frame=0,
        keys: Path | None = None,
        aovs=(),
        settings: dict | None = None,
    ):
        """The batch frame of the page's `payload` (at the preview's `settings`, its
        frame info's, where given): PNG pixels, the highlight AOV's alpha, the record."""
        from tsuya.io.images import read_pixels_raw
        from tsuya.rendering.batch import render_job
        from tsuya.web.jobspec import scene_spec
        from tsuya.web.routes import EditorState

        self.n += 1
        d = self.tmp / f"job{self.n}"
        d.mkdir()
        for f in self.src.iterdir():
            if f.is_file() and not f.name.startswith("."):
                shutil.copyfile(f, d / f.name)
        st = EditorState.model_validate(payload).as_state()  # a drag: one key there
        outputs = {"name": "b", "png": {"bits": 8}, "exr": {"aovs": list(aovs)} if aovs else None}
        spec = scene_spec(self.scene, st, sequence=sequence, outputs=outputs)
        if keys is not None:
            shutil.copyfile(keys, d / "keys.json")
            spec["highlights"][0]["keys"] = "keys.json"
        job = parse_spec(at_settings(spec, settings), d)
        number = job.spec.outputs.first_frame + frame  # `frame`: the sequence's index
        m = render_job(job, frames=[number], out_dir=d / "out")
        rec = m["frames"][0]
        png = np.asarray(Image.open(d / "out" / rec["files"]["png"]).convert("RGBA"))
        hl = None
        if aovs:
            px, info = read_pixels_raw(d / "out" / rec["files"]["exr"])
            hl = px[..., info["channels"].index("highlight.A")]
        return png, hl, rec

    def close(self):
        pass  # the process's engine stays warm


def dilate(m: np.ndarray, r: int) -> np.ndarray:
    out = m.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(m, dy, 0), dx, 1)
    return out


@contextmanager
def new_page(browser, width: int, height: int) -> Iterator:
    """A page in a fresh browser context of that viewport (downloads accepted), its
    uncaught script errors collected in `page.errors`."""
    ctx = browser.new_context(viewport={"width": width, "height": height}, accept_downloads=True)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors
    try:
        yield pg
    finally:
        ctx.close()
