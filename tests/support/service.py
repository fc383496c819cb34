"""Helpers for the service tests. Real servers on loopback: `tsuya serve` / `tsuya worker`
subprocesses, redis-server and PostgreSQL (Debian's packages, started here on free ports
in temporary folders), driven by httpx. Every process a test starts is stopped by the test
(by its pid)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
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
        self.prefix: list[str] = []  # e.g. `ip netns exec NAME`: run it on another "host"
        self.p: subprocess.Popen | None = None

    def start(self):
        self.fh = open(self.log, "ab")  # noqa: SIM115 (lives as long as the process)
        self.p = subprocess.Popen(
            [*self.prefix, sys.executable, "-m", "tsuya.cli", *self.args],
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


def settings_env(**settings) -> dict[str, str]:
    """Settings as the `TSUYA_*` variables the service reads."""
    return {
        f"TSUYA_{k.upper()}": (json.dumps(v) if isinstance(v, list) else str(v))
        for k, v in settings.items()
        if v is not None
    }


class Server(Proc):
    """`tsuya serve` on a free loopback port (short leases and polls, for tests)."""

    def __init__(self, storage: Path, port: int | None = None, **settings):
        self.storage, self.port = storage, port or free_port()
        env = {
            "TSUYA_STORAGE": str(storage),
            "TSUYA_PORT": str(self.port),
            "TSUYA_HOST": "127.0.0.1",
            "TSUYA_LEASE_SECONDS": "3",
            "TSUYA_POLL_SECONDS": "0.05",
            "TSUYA_RETRY_BASE_SECONDS": "0.2",
            "TSUYA_RETRY_MAX_SECONDS": "1",
            "TSUYA_TOKENS": "[]",
            "TSUYA_CONFIG": "",
        }
        env.update(settings_env(**settings))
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

    def worker(self, log_name: str, *args: str, **settings) -> Proc:
        """A `tsuya worker` with this server's settings (plus `settings`), not started."""
        env = {**self.env, **settings_env(**settings)}
        return Proc(["worker", *args], env, self.storage / log_name)


# ================================================================ backing servers


class RedisServer:
    """redis-server on a free loopback port, no persistence (a SIGKILL loses everything)."""

    def __init__(self, folder: Path, listen=("127.0.0.1",)):
        exe = shutil.which("redis-server") or "/usr/bin/redis-server"
        if not Path(exe).exists():
            raise FileNotFoundError("redis-server (Debian package redis-server)")
        self.exe, self.folder, self.port = exe, folder, free_port()
        self.listen = list(listen)
        self.url = self.url_at("127.0.0.1")
        self.p: subprocess.Popen | None = None

    def url_at(self, host: str) -> str:
        return f"redis://{host}:{self.port}/0"

    def start(self) -> RedisServer:
        import redis

        self.folder.mkdir(parents=True, exist_ok=True)
        self.p = subprocess.Popen(
            [
                self.exe,
                "--port",
                str(self.port),
                "--bind",
                *self.listen,
                "--save",
                "",
                "--appendonly",
                "no",
                "--dir",
                str(self.folder),
                "--protected-mode",
                "yes" if self.listen == ["127.0.0.1"] else "no",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        r = redis.Redis(port=self.port)
        for _ in range(200):
            try:
                r.ping()
                return self
            except redis.ConnectionError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    def kill(self) -> None:
        """SIGKILL: the queue's messages are gone."""
        if self.p and self.p.poll() is None:
            os.kill(self.p.pid, signal.SIGKILL)
            self.p.wait(10)

    def stop(self) -> None:
        if self.p and self.p.poll() is None:
            self.p.terminate()
            self.p.wait(10)


PG_BIN = Path("/usr/lib/postgresql/15/bin")


class PostgresServer:
    """PostgreSQL 15 (Debian's `postgresql`) on a free loopback port: `initdb` in a temporary
    folder owned by the `postgres` user (the server refuses to run as root), started with
    `runuser -u postgres --`, trust auth on loopback, database `tsuya`."""

    def __init__(self, listen=("127.0.0.1",), trust: str | None = None):
        """`listen`: the addresses it listens on; `trust`: a further network (CIDR) whose
        clients it lets in without a password, as it does loopback's."""
        if not (PG_BIN / "initdb").exists():
            raise FileNotFoundError(f"{PG_BIN}/initdb (Debian package postgresql)")
        self.root = Path(tempfile.mkdtemp(prefix="tsuya-pg-"))
        self.data = self.root / "data"
        self.port = free_port()
        self.listen = ",".join(listen)
        self.url = self.url_at("127.0.0.1")
        self.p: subprocess.Popen | None = None
        self.log = self.root / "postgres.log"
        shutil.chown(self.root, "postgres", "postgres")
        self._as_pg(
            [
                str(PG_BIN / "initdb"),
                "-D",
                str(self.data),
                "-U",
                "postgres",
                "--auth=trust",
                "-E",
                "UTF8",
                "--no-sync",
            ],
        )
        if trust:
            with open(self.data / "pg_hba.conf", "a") as fh:
                fh.write(f"host all all {trust} trust\n")

    def url_at(self, host: str) -> str:
        return f"postgresql://postgres@{host}:{self.port}/tsuya"

    def _as_pg(self, args, **kw):
        return subprocess.run(
            ["runuser", "-u", "postgres", "--", *args],
            check=True,
            capture_output=True,
            timeout=kw.pop("timeout", 120),
            **kw,
        )

    def start(self) -> PostgresServer:
        import psycopg

        self.fh = open(self.log, "ab")  # noqa: SIM115 (lives as long as the server)
        self.p = subprocess.Popen(
            [
                "runuser",
                "-u",
                "postgres",
                "--",
                str(PG_BIN / "postgres"),
                "-D",
                str(self.data),
                "-p",
                str(self.port),
                "-c",
                f"listen_addresses={self.listen}",
                "-c",
                f"unix_socket_directories={self.root}",
                "-c",
                "fsync=off",
                "-c",
                "max_connections=300",
                "-c",
                "shared_buffers=32MB",
            ],
            stdout=self.fh,
            stderr=subprocess.STDOUT,
        )
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            if self.p.poll() is not None:
                raise RuntimeError(f"postgres exited: {self.log.read_text()[-2000:]}")
            try:
                with psycopg.connect(
                    f"postgresql://postgres@127.0.0.1:{self.port}/postgres",
                    autocommit=True,
                    connect_timeout=2,
                ) as c:
                    if not c.execute("SELECT 1 FROM pg_database WHERE datname='tsuya'").fetchone():
                        c.execute("CREATE DATABASE tsuya")
                return self
            except psycopg.OperationalError:
                time.sleep(0.2)
        raise RuntimeError(f"postgres not ready in 60 s: {self.log.read_text()[-2000:]}")

    def postmaster_pid(self) -> int | None:
        try:
            return int((self.data / "postmaster.pid").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return None

    def kill(self) -> None:
        """SIGKILL the postmaster (its backends then exit); the next start recovers."""
        pid = self.postmaster_pid()
        if pid:
            backends = _children(pid)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            _wait_gone([pid, *backends])
        if self.p is not None:
            self.p.wait(15)
        self.fh.close()

    def stop(self) -> None:
        pid = self.postmaster_pid()
        if self.p is not None and self.p.poll() is None and pid:
            os.kill(pid, signal.SIGINT)  # fast shutdown
            try:
                self.p.wait(30)
            except subprocess.TimeoutExpired:
                os.kill(pid, signal.SIGKILL)
                self.p.wait(10)
        if self.p is not None:
            self.fh.close()

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(") ", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    return out


def _wait_gone(pids: list[int], timeout: float = 15) -> None:
    """Wait until none of `pids` is alive (a new postmaster refuses to start while the old
    one's backends hold its shared memory)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        live = []
        for pid in pids:
            try:
                if Path(f"/proc/{pid}/stat").read_text().rsplit(") ", 1)[1][0] != "Z":
                    live.append(pid)
            except (OSError, IndexError):
                pass
        if not live:
            return
        time.sleep(0.05)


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
        r = c.get(f"/v1/jobs/{job_id}")
        if r.status_code == 503:  # the job table's database is down for now
            time.sleep(0.2)
            continue
        j = r.json()
        if j["state"] in states:
            return j
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not in {states} after {timeout} s: {r.text}")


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
