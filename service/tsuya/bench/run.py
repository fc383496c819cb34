"""`tsuya bench`: the sweep, the peers, the error model's fit and held-out verification,
the report.

Every row renders a job through the real batch (tsuya.rendering.batch.render_job) on the
process's warm engine and measures frame 0's files against the float64 reference. `--quick` is the CI
smoke run (256², a few settings, under a minute); the full run takes several minutes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ..quality.choose import load_cost
from ..quality.model import MODEL_FILE, Coefficients
from ..quality.model import load as load_model
from ..rendering.engine import Engine, shared
from ..sequence import FrameAngles
from ..spec import parse_spec
from . import (
    accuracy,
    cel_fit,
    character,
    compare_speed,
    cost_fit,
    editor_live,
    measure,
    oracle,
    peers,
    previews,
    report,
    tolerances,
    workloads,
)

ENVS: list[dict[str, Any]] = [
    {"mode": "cube", "face_size": s} for s in (32, 64, 128, 256, 512, 1024)
] + [{"mode": "direct"}]
AAS: list[dict[str, Any]] = [
    {"mode": "none"},
    {"mode": "msaa", "samples": 4},
    {"mode": "ssaa", "samples": 2},
]


def _aa_name(aa):
    return aa["mode"] + (str(aa["samples"]) if aa["mode"] != "none" else "")


def _env_name(env):
    return f"cube{env['face_size']}" if env["mode"] == "cube" else env["mode"]


def _resolved_env(m_env: dict) -> str:
    """The env a row used, from its manifest; `auto ` in front where the model chose."""
    name = f"cube{m_env['face_size']}" if m_env["mode"] == "cube" else m_env["mode"]
    auto = m_env.get("auto", {}).get("auto", [])
    return ("auto " if any(a.startswith("env.") for a in auto) else "") + name


def _resolved_aa(m_env: dict) -> str:
    aa = m_env["aa"]
    name = aa["mode"] + (str(aa["samples"]) if aa["mode"] != "none" else "")
    return ("auto " if "aa.mode" in m_env.get("auto", {}).get("auto", []) else "") + name


class Bench:
    def __init__(self, out: Path, quick: bool, log=print):
        self.out = out
        self.quick = quick
        self.log = log
        self.engine = shared().open()  # the process's: left open for the process
        self.work = Path(tempfile.mkdtemp(prefix="tsuya-bench-"))
        self.rows: list[dict] = []

    def close(self):
        shutil.rmtree(self.work, ignore_errors=True)

    # -------------------------------------------------------------- one row
    def row(
        self,
        group: str,
        scene: str,
        res: int,
        env: dict,
        aa: dict,
        frames: int,
        level: int = 6,
        ss: int | None = 3,
        footprint=(0.3, 0.3),
        **extra,
    ) -> dict:
        folder = self.work / scene
        spec = workloads.job_spec(
            folder, scene, res, env, aa, frames, level=level, footprint=footprint
        )
        shutil.rmtree(folder / "out", ignore_errors=True)
        r = measure.run_job(self.engine, folder, spec)
        m = r["manifest"]
        row = {
            "group": group,
            "scene": scene,
            "triangles": m["mesh"]["faces"],
            "res": res,
            "env": _resolved_env(m["env"]),
            "face_size": m["env"].get("face_size"),
            "aa": _resolved_aa(m["env"]),
            "frames": r["frames"],
            **{
                k: round(r[k], 3)
                for k in ("env_ms", "draw_ms", "readback_ms", "encode_ms", "frame_ms")
            },
            "fps": round(1e3 / r["frame_ms"], 2),
            "cube_rebuilds": r["rebuilds"],
            "footprint": min(footprint),
            **extra,
        }
        if ss:
            t = time.perf_counter()
            row.update(
                {
                    k: (round(v, 6) if isinstance(v, float) else v)
                    for k, v in measure.errors(folder, r, scene, ss).items()
                }
            )
            row["ref_ss"] = ss
            row["error_s"] = round(time.perf_counter() - t, 2)
        self.rows.append(row)
        self.log(
            f"  {group:<8} {scene:<6} {row['triangles']:>7} {res:>5} {row['env']:<9} {row['aa']:<6} "
            f"{row['frame_ms']:8.1f} ms/frame  p99.9 {row.get('p999_int', float('nan')):.4f}"
        )
        return row

    # -------------------------------------------------------------- sweeps
    def sweep(self):
        q = self.quick
        res = 256 if q else 512
        level = 5 if q else 6
        nf = 3 if q else 6
        envs = [ENVS[1], ENVS[3], ENVS[6]] if q else ENVS
        aas = [AAS[0], AAS[2]] if q else AAS
        self.log(f"sphere sweep at {res}², level {level}")
        for env in envs:
            for aa in aas:
                self.row("sweep", "sphere", res, env, aa, nf, level=level, ss=3 if q else 4)
        if not q:
            self.log("tessellation")
            for lv in (2, 3, 4, 5, 7):
                self.row("tess", "sphere", 512, ENVS[3], AAS[0], nf, level=lv, ss=4)
            self.log("resolution")
            for r_, ss, n in ((256, 4, 6), (1024, 3, 6), (2048, 2, 4)):
                for env, aa in ((ENVS[3], AAS[0]), (ENVS[3], AAS[2]), (ENVS[6], AAS[0])):
                    self.row("res", "sphere", r_, env, aa, n, level=6, ss=ss)
        self.log("head mesh (ray-cast reference)")
        hres = 256 if q else 512
        for env in [ENVS[3]] if q else [ENVS[1], ENVS[3], ENVS[5], ENVS[6]]:
            for aa in [AAS[0]] if q else [AAS[0], AAS[2]]:
                self.row("head", "head", hres, env, aa, nf, ss=3)

    def defaults(self):
        """The bench's sphere and head at the defaults (env and AA auto), with the model of
        this run (after --fit-model's fit)."""
        q = self.quick
        res, level, nf = (256, 5, 3) if q else (512, 6, 6)
        self.log("defaults (env and AA auto, tolerance default)")
        for scene in ("sphere", "head"):
            # the head's cel terminator is a step at 512²: 3 x 3 reference samples would
            # carry more of its aliasing than SSAA 4 leaves
            ss = 8 if scene == "head" and not q else 3
            self.row("auto", scene, res, {"mode": "auto"}, {"mode": "auto"}, nf, level=level, ss=ss)

    def peers(self):
        """Tsuya, the floor and pyrender on one job, in interleaved rounds (5, or 1 when
        quick): each row carries its round, the report quotes medians and each round's ratios
        (on two cores a round's ratio to the floor ranged 1.02-1.56 within one run)."""
        q = self.quick
        res, level, nf = (256, 5, 6) if q else (1024, 6, 16)
        rounds = 1 if q else 5
        self.log(
            f"peers at {res}², level {level} (full method: cube 256, EXR half ZIP + PNG), {rounds} rounds"
        )
        folder = self.work / "peers"
        spec = workloads.job_spec(folder, "sphere", res, ENVS[3], AAS[0], nf, level=level)
        for k in range(rounds):
            ts = self.row(
                "peers",
                "sphere",
                res,
                ENVS[3],
                AAS[0],
                nf,
                level=level,
                ss=None,
                peer="tsuya",
                round=k,
            )
            base = {
                "group": "peers",
                "scene": "sphere",
                "triangles": ts["triangles"],
                "res": res,
                "aa": "-",
                "round": k,
            }
            fl = peers.floor_run(self.engine, folder, spec)
            self.rows.append(
                {
                    **base,
                    "env": "floor",
                    "peer": "floor",
                    "frames": fl["frames"],
                    "frame_ms": round(fl["frame_ms"], 3),
                    "draw_ms": round(fl["draw_ms"], 3),
                    "encode_ms": round(fl["encode_ms"], 3),
                    "fps": round(1e3 / fl["frame_ms"], 2),
                }
            )
            self.log(f"  floor {fl['frame_ms']:.1f} ms/frame")
            pr = peers.pyrender_run(folder, spec)
            if pr:
                self.rows.append(
                    {
                        **base,
                        "env": "pyrender",
                        "aa": "msaa4",
                        "peer": "pyrender",
                        "frames": pr["frames"],
                        "frame_ms": round(pr["frame_ms"], 3),
                        "draw_ms": round(pr["draw_ms"], 3),
                        "encode_ms": round(pr["encode_ms"], 3),
                        "fps": round(1e3 / pr["frame_ms"], 2),
                    }
                )
                self.log(f"  pyrender {pr['frame_ms']:.1f} ms/frame")

    def preview(self):
        """A warm 256² preview of a cached mesh (the 82k-triangle sphere), as the service's
        previewer makes it: `rendering.live.LiveRenderer.frame` + `encode_png`, new angles
        each request (no cache hit can help), the first request (build) excluded."""
        n = 10 if self.quick else 60
        self.log(f"preview: 256², {n} requests")
        folder = self.work / "preview"
        spec = workloads.job_spec(
            folder,
            "sphere",
            256,
            {"mode": "cube", "face_size": "auto"},
            AAS[0],
            1,
            level=6,
            exr=False,
        )
        job = parse_spec(spec, folder)
        angles = [
            FrameAngles(0, (-10.0 + k % 7, 20.0 + 3.0 * k), (-10.0, 80.0)) for k in range(n + 1)
        ]
        r = previews.timed(self.engine, job, angles)
        face = r.pop("face_size")
        self.rows.append(
            {
                "group": "preview",
                "scene": "sphere",
                "triangles": 20 * 4**6,  # the level-6 icosphere
                "res": 256,
                "env": f"auto{face}",
                "aa": "none",
                "frames": n,
                **r,
            }
        )
        self.log(f"  preview p50 {r['frame_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms")

    def scaling(self):
        self.log("scaling")
        for n in (10, 100, 1000):
            rss0 = _rss_mb()
            row = self.row("frames", "sphere", 256, ENVS[3], AAS[0], n, level=5, ss=None)
            row["rss_mb_after"] = round(_rss_mb(), 1)
            row["rss_growth_mb"] = round(row["rss_mb_after"] - rss0, 1)
        for lv in (3, 5, 7, 8):
            self.row("tris", "sphere", 1024, ENVS[3], AAS[0], 4, level=lv, ss=None)
        for r_ in (256, 4096):
            self.row(
                "scale_res", "sphere", r_, ENVS[3], AAS[0], 3 if r_ > 2048 else 6, level=6, ss=None
            )

    # -------------------------------------------------------------- error model
    def fit_model(self) -> tuple[dict, list[dict]]:
        """Measure the fit cases over the settings grid and fit quality.model to them."""
        self.log(f"error model fit: {len(accuracy.FIT_CASES)} scenes")
        rows, inputs_ = [], {}
        for case in accuracy.FIT_CASES:
            folder = self.work / "fit" / case.name
            for env, aa in accuracy.settings_grid(case):
                rows.append(accuracy.measure_case(self.engine, folder, case, env, aa))
            inputs_[case.name] = accuracy.case_inputs(folder, case)
            self.log(f"  fit {case.name}: {len(rows)} rows")
        model = accuracy.fit(rows, inputs_)
        coef = Coefficients(**model["coefficients"])
        for r, p in zip(rows, accuracy.predicted(rows, inputs_, coef)):
            r["predicted"] = round(float(p), 3)
        self.log(f"cel terminator fit: {len(cel_fit.CEL_CASES)} scenes")
        cel, cel_rows = cel_fit.run(self.engine, self.work / "cel", coef.a0, self.log)
        model["coefficients"]["a_cel"] = cel["a_cel"]
        model["cel_fit"] = {"ratio_predicted_over_measured": cel["ratio"], "rows": cel_rows}
        return model, rows

    def verify(self) -> list[dict]:
        """The automatic settings on the held-out cases (quick: two of them)."""
        cases = accuracy.VERIFY_CASES
        if self.quick:
            cases = [c for c in cases if c.name in ("glyph", "band_full")]
        tols = (None,) if self.quick else (None, 1.5 / 255, 8.0 / 255)
        self.log(f"held-out verification: {len(cases)} scenes")
        return accuracy.verify(
            self.engine,
            self.work / "verify",
            cases,
            tols,
            frames=3 if self.quick else 6,
            log=self.log,
            oracle=not self.quick,
        )


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def machine(engine: Engine) -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "os": platform.platform(),
        "gl": engine.info,
        "fingerprint": engine.fingerprint,
        "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "unset"),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def run(
    out: Path,
    quick: bool = False,
    fit: bool = False,
    fit_cost: bool = False,
    scaling: bool | None = None,
    log=print,
    model_path: Path = MODEL_FILE,
) -> dict:
    """Run the bench; writes REPORT.md (or benchmarks.md), bench.csv, pareto.png into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    b = Bench(out, quick, log)
    cost_used = dataclasses.asdict(load_cost())  # what orders this run's pilots
    try:
        info = machine(b.engine)
        b.sweep()
        b.peers()
        character.run(b)
        b.preview()
        previews.measure(b)
        editor_live.measure(b)
        b.rows += compare_speed.rows(b.work, quick, log)
        fit_rows = None
        if fit:
            model, fit_rows = b.fit_model()
            stored = json.loads(MODEL_FILE.read_text())
            model_path.write_text(json.dumps({**stored, **model}, indent=1) + "\n")
            load_model.cache_clear()
        model = json.loads(model_path.read_text())
        b.defaults()
        verify = b.verify()
        orc = oracle.sweep(b) if not quick else []
        cost_rows = cost_fit.rows(verify, orc)
        fitted = cost_fit.fit(cost_rows)
        if fit_cost and fitted:
            stored = json.loads(model_path.read_text())
            model_path.write_text(json.dumps({**stored, "cost": fitted["cost"]}, indent=1) + "\n")
        start = oracle.startup(b) if not quick else None
        if scaling if scaling is not None else not quick:
            b.scaling()
        elapsed = time.perf_counter() - t0
        result = {
            "machine": info,
            "quick": quick,
            "rows": b.rows,
            "model": model,
            "fit_rows": fit_rows,
            "verify": verify,
            "oracle": orc,
            "cost_fit": {
                "rows": cost_rows,
                "used": cost_used,
                "fitted": fitted,
                "written": bool(fit_cost and fitted),
            },
            "startup": start,
            "tolerances": {f"{k[0]}/{k[1]}": v for k, v in tolerances.TOLERANCES.items()},
            "seconds": round(elapsed, 1),
        }
        report.write(out, result)
        return result
    finally:
        b.close()


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="tsuya bench")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--fit-model", action="store_true")
    a = ap.parse_args(argv)
    run(Path(a.out), quick=a.quick, fit=a.fit_model)
    return 0


if __name__ == "__main__":
    sys.exit(main())
