"""Helpers for the service tests. Real servers on loopback: `tsuya serve` / `tsuya worker` subprocesses, redis-server,
driven by httpx. Every process a test starts is stopped by the test (by its pid)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from tests.support.ports import free_port

TOKEN_A = "token-aaaa-1111"
TOKEN_B = "token-bbbb-2222"


class Proc:
    """A `tsuya` subprocess with its settings in the environment."""

    def __init__(self, args: list[str], env: dict, log: Path):
        self.args, self.env, self.log = args, env, log
        self.p: subprocess.Popen | None = None

    def start(self):
        self.fh = open(self.log, "ab")  # noqa: SIM115 (lives as long as the process)
        self.p = subprocess.Popen(
            [sys.executable, "-m", "tsuya.cli", *self.args],
            env={**os.environ, **self.env},
            stdout=self.fh,
            stderr=subprocess.STDOUT,
        )
        return self

    def signal(self, sig):
        if self.p and self.p.poll() is None:
            os.kill(self.p.pid, sig)

    def stop(self, timeout=15):
        if self.p is None:
            return
        self.signal(signal.SIGTERM)
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.p.wait(5)
        self.fh.close()


class Server(Proc):
    def __init__(self, storage: Path, port: int | None = None, **settings):
        self.storage, self.port = storage, port or free_port()
        env = {
            "TSUYA_STORAGE": str(storage),
            "TSUYA_PORT": str(self.port),
            "TSUYA_HOST": "127.0.0.1",
            "TSUYA_LEASE_SECONDS": "3",
            "TSUYA_POLL_SECONDS": "0.05",
        }
        env.update(
            {
                f"TSUYA_{k.upper()}": (json.dumps(v) if isinstance(v, list) else str(v))
                for k, v in settings.items()
            }
        )
        storage.mkdir(parents=True, exist_ok=True)
        super().__init__(["serve"], env, storage / "serve.log")
        self.url = f"http://127.0.0.1:{self.port}"

    def start(self, timeout=60):
        super().start()
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.p.poll() is not None:
                raise RuntimeError(
                    f"tsuya serve exited {self.p.returncode}:\n{self.log.read_text()[-3000:]}"
                )
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"tsuya serve not ready in {timeout} s:\n{self.log.read_text()[-3000:]}")

    def stop(self, timeout=15):
        super().stop(timeout)
        left = workers_of(self.storage, timeout=15)
        for pid in left:  # don't leave them behind, but fail: a worker must exit with its serve
            os.kill(pid, signal.SIGKILL)
        assert not left, f"worker processes {left} outlived tsuya serve"

    def client(self, token: str | None = None, **kw) -> httpx.Client:
        h = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=h, timeout=kw.pop("timeout", 60), **kw)


def upload(c: httpx.Client, path: Path, name: str | None = None) -> str:
    with open(path, "rb") as fh:
        r = c.post("/v1/assets", files={"file": (name or path.name, fh)})
    assert r.status_code in (200, 201), r.text
    return r.json()["sha256"]


def upload_all(c: httpx.Client, assets: dict[str, Path]) -> dict[str, str]:
    return {
        n: upload(c, assets[n])
        for n in ("head.glb", "hair_band.png", "sparkle.png", "hair_band.json")
    }


def make_spec(h: dict[str, str], frames: int = 8, res: int = 96, name: str = "tt", **extra) -> dict:
    spec = {
        "name": name,
        "mesh": {"path": f"sha256:{h['head.glb']}"},
        "resolution": [res, res],
        "camera": {"rx": -10},
        "sequence": {"kind": "turntable", "frames": frames, "start": -60, "degrees": 120}
        if frames > 1
        else {"kind": "still"},
        "highlights": [
            {
                "name": "hair_band",
                "texture": f"sha256:{h['hair_band.png']}",
                "footprint": [0.55, 0.12],
                "keys": f"sha256:{h['hair_band.json']}",
                "gamma": 0.9,
                "mask": {"groups": ["hair"]},
            },
            {
                "name": "sparkle",
                "texture": f"sha256:{h['sparkle.png']}",
                "footprint": [0.1, 0.14],
                "gamma": 0.0,
                "lookup": "normal",
                "mask": {"groups": ["eyes"]},
            },
        ],
        "env": {"mode": "cube", "face_size": 64},
    }
    spec.update(extra)
    return spec


def wait_state(
    c: httpx.Client, job_id: str, states=("done", "failed", "cancelled"), timeout=120
) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        j = c.get(f"/v1/jobs/{job_id}").json()
        if j["state"] in states:
            return j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not in {states} after {timeout} s: {j}")


def check_frames(out: Path, manifest: dict, name: str, numbers: list[int]) -> None:
    """Every frame present exactly once, no temporary files, pixels matching the manifest."""
    import hashlib

    import numpy as np
    from PIL import Image

    files = sorted(p.name for p in out.iterdir())
    assert not [f for f in files if f.startswith(".") or f.endswith(".tmp")], files
    for ext in ("png", "exr"):
        got = sorted(f for f in files if f.endswith("." + ext) and f.startswith(name + "."))
        assert got == [f"{name}.{n:04d}.{ext}" for n in numbers]
    recs = manifest["frames"]
    assert [r["frame"] for r in recs] == numbers
    for r in recs:
        px = np.asarray(Image.open(out / r["files"]["png"]))
        assert px.shape[2] == 4
        assert hashlib.sha256(px.tobytes()).hexdigest() == r["pixel_sha256"]["png"], r["frame"]


def workers_of(storage: Path, timeout: float = 0.0) -> list[int]:
    """pids of live `tsuya worker` processes on `storage`, after waiting up to `timeout` s for none."""
    want = f"TSUYA_STORAGE={storage}".encode()
    t0 = time.monotonic()
    while True:
        pids = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                if (
                    b"tsuya.cli\0worker" in (d / "cmdline").read_bytes()
                    and want in (d / "environ").read_bytes().split(b"\0")
                    and (d / "stat").read_text().split(") ")[1][0] != "Z"
                ):
                    pids.append(int(d.name))
            except OSError:
                continue
        if not pids or time.monotonic() - t0 >= timeout:
            return pids
        time.sleep(0.1)
