"""`tsuya`: render jobs, inspect keys, write the schemas, make the demo assets.

Exit codes: 0 done, 2 bad input (spec, key file, mesh, image), 3 render failure (or a
missing optional package; `compare` has idiff's codes, 4 for that). Errors print one
line, `tsuya: error: FIELD: REASON`, never a traceback (`--log-level debug` logs it).
"""

from __future__ import annotations

import argparse
import errno
import functools
import importlib.util
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from .constants import COMPARE_FAIL, COMPARE_WARN
from .errors import MissingDependency, TsuyaError
from .version import __version__

log = logging.getLogger("tsuya.cli")

# Optional packages by import name: the extra that installs them.
EXTRAS = {
    "matplotlib": "farm",
    "flip_evaluator": "farm",
    "openjd": "farm",
    "fastapi": "service",
    "uvicorn": "service",
    "huey": "service",
    "redis": "service",
    "pydantic_settings": "service",
    "multipart": "service",
    "python_multipart": "service",
    "prometheus_client": "service",
    "starlette": "service",
    "embreex": "inspect",
    "rtree": "inspect",
}
# What each command needs beyond the base install, and the extra that brings it (any
# one module of a tuple will do).
NEEDS: dict[str, tuple[str, list[str | tuple[str, ...]]]] = {
    "assemble": ("farm", ["matplotlib"]),
    "compare --flip": ("farm", ["flip_evaluator"]),
    "serve": (
        "service",
        [
            "fastapi",
            "uvicorn",
            "huey",
            "pydantic_settings",
            "python_multipart",
            "prometheus_client",
        ],
    ),
    "bench": ("bench", ["matplotlib", ("embreex", "rtree")]),
    "inspect --sheet": ("inspect", [("embreex", "rtree")]),
}
NEEDS["worker"] = NEEDS["serve"]
# Set under Open Job Description (openjd-sessions sets it for every action it runs).
OPENJD_ENV = "OPENJD_SESSION_WORKING_DIR"


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a broken or blocked package is not usable either
        return False


def _require(command: str) -> None:
    """Raise MissingDependency (one line, exit 3) for the first module of NEEDS[command]
    that is not installed."""
    extra, modules = NEEDS[command]
    for m in modules:
        names = m if isinstance(m, tuple) else (m,)
        if not any(_installed(n) for n in names):
            raise MissingDependency(command, " or ".join(names), extra)


def _cmd_render(a) -> int:
    from .rendering.batch import render_job
    from .sequence import chunk_frames, parse_chunk, parse_frame_ranges
    from .spec import load_job

    job = load_job(a.job)
    n = job.spec.frame_count()
    first = job.spec.outputs.first_frame
    frames = parse_frame_ranges(a.frames, n, first) if a.frames else None
    if a.chunk:
        k, m = parse_chunk(a.chunk)
        every = list(range(first, first + n))
        frames = chunk_frames(frames if frames is not None else every, k, m)
        if not frames:
            print(f"chunk {a.chunk}: no frames (fewer frames than chunks)")
            return 0
    if (a.update or a.golden_scale != 1.0 or a.golden_files != "all") and not a.check:
        from .errors import SpecError

        raise SpecError("update", "--update (and --golden-scale, --golden-files) need --check DIR")
    if (a.golden_scale != 1.0 or a.golden_files != "all") and not a.update:
        from .errors import SpecError

        raise SpecError(
            "golden-scale", "--golden-scale and --golden-files shape new goldens: add --update"
        )
    picked = frames if frames is not None else list(range(first, first + n))
    log.info(
        "render %s: %d frames -> %s",
        job.spec.name,
        len(picked),
        job.out_dir(a.out),
        extra={"job": job.spec.name, "frames": len(picked)},
    )
    progress, close = _progress(a, job.spec.name, picked)
    try:
        manifest = render_job(job, frames=frames, out_dir=a.out, progress=progress)
    finally:
        close()
    run = manifest["last_run"]
    out = job.out_dir(a.out)
    print(
        f"{run['frames']} frames in {run['seconds']:.2f} s "
        f"({run['cube_rebuilds']} cube rebuilds) -> {out} [{manifest['fingerprint']}]"
    )
    log.info(
        "rendered %d frames in %.2f s",
        run["frames"],
        run["seconds"],
        extra={"seconds": run["seconds"], "fingerprint": manifest["fingerprint"]},
    )
    if a.check:
        from .farm import goldens

        if a.update:
            dest = goldens.update(a.check, manifest, out, a.golden_scale, a.golden_files)
            print(f"goldens updated: {dest}")
            return 0
        rep = goldens.check(a.check, manifest, out, frames=picked, diff_dir=out / "golden_diff")
        for line in rep.lines():
            print(line)
        return 0 if rep.ok else 1
    return 0


def _progress_mode(a) -> str:
    """The progress form: --quiet is none; auto is openjd under Open Job Description, a
    bar on a terminal, else lines."""
    mode = getattr(a, "progress", "auto")
    if getattr(a, "quiet", False):
        return "none"
    if mode == "auto":
        if os.environ.get(OPENJD_ENV):
            return "openjd"
        json_logs = getattr(a, "log_format", "text") == "json"
        return "bar" if sys.stderr.isatty() and not json_logs else "lines"
    return mode


def _progress(a, name: str, picked: list[int]):
    """Progress: a tqdm bar on a terminal; on a pipe or log file (a farm), or with
    --log-format json, one line per frame on stderr, `tsuya: frame K/N done (frame F)` (a
    JSON object with `done`, `total` and `frame` under --log-format json); under Open Job
    Description its `openjd_progress: PERCENT` and `openjd_status: TEXT` lines on stdout;
    nothing with --quiet."""
    mode = _progress_mode(a)
    if mode == "openjd":
        print(f"openjd_status: rendering {len(picked)} frames of {name}", flush=True)

        def report(k, total):
            print(f"openjd_progress: {100.0 * k / total:.1f}", flush=True)
            print(
                f"openjd_status: frame {k}/{total} done (frame {picked[k - 1]})",
                flush=True,
            )

        return report, lambda: None
    if mode == "bar":
        from tqdm import tqdm

        bar = tqdm(total=len(picked), unit="frame", file=sys.stderr, desc=name)
        return (lambda k, total: bar.update(1)), bar.close
    if mode == "lines":
        from .logs import console

        def line(k, total):
            what = f"frame {k}/{total} done (frame {picked[k - 1]})"
            console(
                f"tsuya: {what}",
                logger="tsuya.progress",
                msg=what,
                done=k,
                total=total,
                frame=picked[k - 1],
            )

        return line, lambda: None
    return None, lambda: None


def _cmd_compare(a) -> int:
    from .farm import compare as cmp

    if a.flip or a.flipfail is not None:
        _require("compare --flip")

    th = cmp.Thresholds(
        fail=a.fail,
        failrelative=a.failrelative,
        failpercent=a.failpercent,
        hardfail=a.hardfail,
        allowfailures=a.allowfailures,
        warn=a.warn,
        warnrelative=a.warnrelative,
        warnpercent=a.warnpercent,
        hardwarn=a.hardwarn,
    )
    return cmp.run(
        a.a,
        a.b,
        th,
        pad=a.pad,
        aovs=a.aov,
        flip=a.flip,
        flipfail=a.flipfail,
        diff=a.diff,
        idiff_out=a.o,
        absolute=a.abs,
        scale=a.scale,
        json_path=a.json,
        quiet=a.q,
    )


def _cmd_assemble(a) -> int:
    _require("assemble")
    from .farm.pictures import assemble
    from .spec import load_job

    job = load_job(a.job)
    frames = None
    if a.frames:
        from .sequence import parse_frame_ranges

        sp = job.spec
        frames = parse_frame_ranges(a.frames, sp.frame_count(), sp.outputs.first_frame)
    for p in assemble(job, a.out, require_complete=not a.pictures_only, frames=frames):
        print(p)
    return 0


AIM_OPTIONS = ("layer", "frame", "pixel", "point", "piece", "bone", "write")


def _cmd_keys(a) -> int:
    from .errors import SpecError
    from .spec import _read_json

    if a.keys == "aim":
        return _cmd_keys_aim(a)
    for opt in AIM_OPTIONS[1:] + ("job",):
        if getattr(a, opt) not in (None, False):
            raise SpecError(opt, f"--{opt} is for `tsuya keys aim JOB ...`")
    data = _read_json(Path(a.keys), "keys")
    if isinstance(data, dict) and "mesh" in data:
        return _keys_of_job(a)
    if a.layer is not None:
        raise SpecError("layer", "--layer is for a job file: this is a key file")
    from .spec import load_keys

    kf = load_keys(Path(a.keys), "keys")
    aimed = [i for i, k in enumerate(kf.keys) if k.aim is not None]
    if aimed:
        raise SpecError(
            f"keys.keys[{aimed[0]}].aim",
            "an aimed key is solved against the mesh: give the job and the layer "
            "(tsuya keys JOB --layer NAME)",
        )
    try:  # the key file itself is the field here (spec.key_path would say "keys.keys")
        path = kf.path(tuple(a.fixed))
    except ValueError as e:  # KeyConflict and other bad key sets
        raise SpecError("keys", str(e)) from None
    from .method.angles import relative

    if a.relative is not None:
        rel = [(float(a.relative[0]), float(a.relative[1]))]
    else:
        rel = [relative(_pair(a.view), _pair(a.light))]
    for drx, dry in rel:
        pl = path.placement(drx, dry)
        out = {"drx": drx, "dry": dry, "u": round(pl.u, 9), "v": round(pl.v, 9)}
        if path.shaped:
            out.update(pl.record())
        print(json.dumps({**out, "interpolation": kf.interpolation, "keys": len(kf.keys)}))
    return 0


def _keys_of_job(a) -> int:
    """`tsuya keys JOB --layer NAME`: the layer's path with its aimed keys and pin solved
    against the job's scene, at --view and --light (default: the job's first frame)."""
    from . import aim
    from .camera import make_camera
    from .errors import SpecError
    from .method.angles import relative
    from .scene import build_scene
    from .sequence import FrameAngles
    from .sequence import frames as job_frames
    from .spec import load_job

    job = load_job(a.keys)
    scene = build_scene(job)
    names = [h.name for h in job.spec.highlights]
    if a.layer is None and len(names) != 1:
        raise SpecError("layer", f"give --layer: the job's layers are {', '.join(names) or 'none'}")
    i = aim.layer_index(scene, a.layer if a.layer is not None else 0)
    first = job_frames(job.spec)[0]
    if a.relative is not None:
        if scene.pins[i] is not None:
            raise SpecError(
                "relative", "a pinned layer's position depends on the camera: give --view, --light"
            )
        view, light = (0.0, 0.0), (0.0, 0.0)
        drx, dry = a.relative
    else:
        view = tuple(a.view) if a.view is not None else first.view
        light = tuple(a.light) if a.light is not None else first.light
        drx, dry = relative(view, light)
    cam = make_camera(job, FrameAngles(0, view, light), scene.fit)
    keyed = [p.placement(drx, dry) for p in scene.paths]
    pins = aim.pinned(scene, cam)
    pl = aim.placements_for_frame(scene, cam, keyed, pins)[i]
    path, kf = scene.paths[i], job.keys[i]
    out = {"layer": names[i], "drx": drx, "dry": dry, "u": round(pl.u, 9), "v": round(pl.v, 9)}
    if path.shaped or path.fades:
        out.update(pl.record())
    pin = pins[i]
    if pin is not None:
        out["pin"] = pin.record()
    out |= {"interpolation": kf.interpolation if kf else None, "keys": len(kf.keys) if kf else 0}
    if scene.aims[i] is not None:
        out["aims"] = scene.aims[i]
    print(json.dumps(out))
    return 0


def _cmd_keys_aim(a) -> int:
    """`tsuya keys aim JOB --layer NAME --frame N (--pixel X Y | --point X Y Z)`."""
    from . import aim
    from .camera import make_camera
    from .errors import SpecError
    from .io import keyfile
    from .scene import build_scene
    from .sequence import frames as job_frames
    from .spec import Aim, Angles, Key, load_job, parse_spec, resolve_path

    if a.job is None:
        raise SpecError("job", "give the job: tsuya keys aim JOB --layer NAME --frame N ...")
    for opt in ("layer", "frame"):
        if getattr(a, opt) is None:
            raise SpecError(opt, f"--{opt} is needed")
    if (a.pixel is None) == (a.point is None):
        raise SpecError("aim", "give --pixel X Y or --point X Y Z (one of them)")
    if a.pixel is not None and (a.piece is not None or a.bone is not None):
        raise SpecError("piece", "--piece and --bone say which surface a --point is on")
    job = load_job(a.job)
    scene = build_scene(job)
    i = aim.layer_index(scene, a.layer)
    all_frames = job_frames(job.spec)
    first = job.spec.outputs.first_frame
    if not first <= a.frame < first + len(all_frames):
        raise SpecError(
            "frame", f"no frame {a.frame}: the job's are {first}..{first + len(all_frames) - 1}"
        )
    f = all_frames[a.frame - first]
    cam = make_camera(job, f, scene.fit)
    got = aim.aim_at(scene, i, cam, a.pixel, a.point, a.piece, a.bone)
    if not got.seen:
        raise SpecError("aim", f"the point is hidden at frame {a.frame}")
    # the key aims at the surface point it found (stable when the camera or resolution
    # change), not at the pixel
    p = got.target.p
    point = (round(float(p[0]), 7), round(float(p[1]), 7), round(float(p[2]), 7))
    key = Key(
        view=Angles(rx=f.view[0], ry=f.view[1]),
        light=Angles(rx=f.light[0], ry=f.light[1]),
        aim=Aim(point=point, piece=got.target.piece),
    )
    out = {"layer": scene.layers[i].spec.name, "frame": a.frame,
           "key": key.model_dump(mode="json", exclude_none=True), **got.record(),
           "seen": got.seen}  # fmt: skip
    if a.write:
        h = job.spec.highlights[i]
        if not isinstance(h.keys, str):
            raise SpecError(
                f"highlights[{i}].keys",
                "--write adds to the layer's key file, and its keys are "
                + ("inline in the job" if h.keys is not None else "not given")
                + ': give it one (keys: "keys/NAME.json")',
            )
        target = resolve_path(job.base, h.keys, f"highlights[{i}].keys", sandbox=False)
        kf = job.keys[i]
        assert kf is not None  # a layer's key file path is loaded by spec.Job
        new = keyfile.with_key(kf, key)
        d = job.spec.model_dump(mode="json")
        d["highlights"][i]["keys"] = new.model_dump(mode="json", exclude_none=True)
        aim.resolve(scene, parse_spec(d, job.base, sandbox=False))  # solves, or says why not
        keyfile.write(target, new)
        out["written"] = str(target)
    print(json.dumps(out))
    return 0


def _cmd_schema(a) -> int:
    from .io.atomic import write_text
    from .spec import json_schema, keys_schema

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "job.schema.json", json.dumps(json_schema(), indent=1) + "\n")
    write_text(out / "keys.schema.json", json.dumps(keys_schema(), indent=1) + "\n")
    wrote = [out / "job.schema.json", out / "keys.schema.json"]
    if _installed("fastapi"):  # the service's HTTP API, with the service extra
        from .server import service_schema

        write_text(out / "openapi.json", json.dumps(service_schema(), indent=1) + "\n")
        wrote.append(out / "openapi.json")
    print("wrote " + ", ".join(str(p) for p in wrote))
    return 0


def _cmd_bench(a) -> int:
    _require("bench")
    from .bench.run import MODEL_FILE, run

    out = Path(a.out or ("docs" if not a.quick else "bench-out"))
    model = _model_path(out) if a.fit_model or a.fit_cost else None
    res = run(
        out,
        quick=a.quick,
        fit=a.fit_model,
        fit_cost=a.fit_cost,
        log=(lambda *x: None) if a.quiet else print,
        model_path=model or MODEL_FILE,
    )
    if model:
        print(
            f"{'error' if a.fit_model else ''}{' and ' if a.fit_model and a.fit_cost else ''}"
            f"{'cost' if a.fit_cost else ''} model -> {model}"
        )
    name = "bench-quick" if a.quick else "benchmarks"
    print(
        f"{len(res['rows'])} rows in {res['seconds']:.0f} s -> {out / (name + '.md')}, .csv, .png"
    )
    return 0


def _cmd_inspect(a) -> int:
    if a.sheet:
        _require("inspect --sheet")
    from .io.meshes import load_mesh
    from .meshinfo import describe, text

    mesh = load_mesh(
        Path(a.mesh),
        field="mesh",
        turn="auto" if a.turn is None else a.turn,
    )
    if a.pose or a.expression:
        mesh = _posed_for_inspect(mesh, a)
    from .io.pieces import split_piece

    extra = {k: getattr(a, k) for k in ("angle", "tolerance") if getattr(a, k) is not None}
    splits = [split_piece(mesh, p, a.by, field=f"split {p}", **extra) for p in a.split or []]
    info = describe(mesh, splits)
    if a.sheet:
        from .sheet import write_sheet

        info["sheet"] = str(write_sheet(mesh, Path(a.sheet), splits=splits)[0])
    if a.json:
        print(json.dumps(info, indent=1))
    else:
        print(text(info))
        if a.sheet:
            print(f"sheet: {info['sheet']}")
    return 0


def _posed_for_inspect(mesh, a):
    """`tsuya inspect --pose/--expression`: the mesh posed as a job would pose it."""
    from pydantic import ValidationError

    from .errors import SpecError
    from .posing import PoseRequest, pose_mesh
    from .spec import PoseSpec, _raise_validation

    pose, vrma = {}, None
    if a.pose:
        text = a.pose.strip()
        if text.startswith("{"):
            try:
                pose = json.loads(text)
            except ValueError as e:
                raise SpecError("pose", f"not valid JSON ({e})") from None
        elif text.lower().endswith(".vrma"):
            pose = {"vrma": text, "time": a.time}
        else:
            pose = {"preset": text}
    expressions = {}
    for item in a.expression or []:
        name, sep, w = item.partition("=")
        try:
            expressions[name] = float(w) if sep else 1.0
        except ValueError:
            raise SpecError(f"expressions.{name}", f"{w!r} is not a weight") from None
    try:
        spec = PoseSpec.model_validate(pose)
    except ValidationError as e:
        _raise_validation(e, "pose")
    if spec.vrma is not None:
        vrma = Path(spec.vrma)
        if not vrma.is_file():
            raise SpecError("pose.vrma", f"file not found: {spec.vrma}")
    return pose_mesh(mesh, PoseRequest(spec, expressions, None, vrma))


def _pair(v: Sequence[float] | None) -> tuple[float, float]:
    """An option's two numbers (rx, ry), (0, 0) when not given."""
    return (float(v[0]), float(v[1])) if v else (0.0, 0.0)


def _model_path(out: Path) -> Path:
    """Where `bench --fit-model` writes the error model (tsuya.quality): into the source tree of a
    checkout (an editable install, where the package reads it), else into the report
    folder, never into an installed package."""
    from .quality.model import MODEL_FILE

    installed = any(p in ("site-packages", "dist-packages") for p in MODEL_FILE.parts)
    return out / MODEL_FILE.name if installed else MODEL_FILE


def _cmd_demo(a) -> int:
    from .demo import make_demo_assets, write_sample_jobs

    out = a.out or (Path(a.jobs) / "assets" if a.jobs else Path("jobs/assets"))
    paths = make_demo_assets(Path(out))
    skipped: list[str] = []
    if a.jobs:
        jobs, skipped = write_sample_jobs(Path(a.jobs))
        paths += jobs
    for p in paths:
        print(p)
    for line in skipped:
        print(line, file=sys.stderr)
    return 0


def _service_settings(a):
    from .settings import load_settings

    keys = ("storage", "host", "port", "workers", "redis_url", "database_url", "work_dir")
    s = load_settings(a.config, **{k: getattr(a, k, None) for k in keys})
    storage = Path(s.storage)
    try:
        storage.mkdir(parents=True, exist_ok=True)
        writable = os.access(storage, os.W_OK | os.X_OK)
    except PermissionError:
        writable = False
    if not writable:
        from .errors import SpecError

        raise SpecError("storage", _whose(storage))
    for k, v in s.env().items():  # so a recycled worker (re-exec) and spawned workers get the same
        os.environ[k] = v
    return s


def _cmd_serve(a) -> int:
    _require("serve")
    from .supervisor import serve

    return serve(_service_settings(a), ["--log-level", a.log_level, "--log-format", a.log_format])


def _cmd_worker(a) -> int:
    _require("worker")
    from .supervisor import worker

    return worker(_service_settings(a))


def _version(verbose: bool) -> str:
    """`tsuya --version`: the version; with -v also Python, the libraries and the renderer
    fingerprint (this machine's GL, as every manifest records it)."""
    lines = [f"tsuya {__version__}"]
    if not verbose:
        return lines[0]
    import platform

    import moderngl
    import numpy
    import OpenImageIO

    lines.append(f"python {platform.python_version()} ({sys.executable})")
    lines.append(
        f"numpy {numpy.__version__}, OpenImageIO {OpenImageIO.__version__}, "
        f"moderngl {moderngl.__version__}"  # type: ignore[attr-defined]  # not in moderngl's stub
    )
    try:
        from .rendering.engine import shared

        r = shared().open()
        lines.append(f"renderer: {r.fingerprint}")
        lines.append(f"GL: {r.info.get('GL_VERSION', '?')} ({r.info.get('backend', '?')})")
    except TsuyaError as e:
        lines.append(f"renderer: unavailable ({e})")
    return "\n".join(lines)


def _global_options(p: argparse.ArgumentParser, top: bool) -> None:
    """--log-level and --log-format, accepted before or after the command."""
    d = (lambda v: v) if top else (lambda v: argparse.SUPPRESS)
    p.add_argument(
        "--log-level",
        choices=("debug", "info", "warning", "error"),
        default=d(None),
        help="log level (default: info for serve and worker, else warning); debug also logs "
        "an error's traceback",
    )
    p.add_argument(
        "--log-format",
        choices=("text", "json"),
        default=d("text"),
        help="log lines on stderr as text (default) or JSON objects",
    )


def _whose(folder) -> str:
    """The hint for a folder this process may not write (in a container: a host folder
    mounted in, owned by another uid): which uid tried, and how to give it the folder."""
    uid = f"uid {os.getuid()} (gid {os.getgid()})" if hasattr(os, "getuid") else "this user"
    return (
        f"{folder} is not writable by {uid}, the user tsuya runs as: make it writable for "
        'that uid, or run the container as the folder\'s owner (docker run --user "$(id -u):$(id -g)")'
    )


def _io_message(e: OSError) -> str:
    """One line for an OSError; a permission error says whose write was refused."""
    if e.errno in (errno.EACCES, errno.EPERM) and getattr(e, "filename", None):
        return f"io: {e.strerror}: {_whose(e.filename)}"
    where = f" ({e.filename})" if getattr(e, "filename", None) else ""
    return f"io: {e.strerror or e}{where}"


def _missing(e: ModuleNotFoundError, cmd: str) -> MissingDependency:
    top = (e.name or "").split(".")[0]
    return MissingDependency(cmd or "tsuya", top or str(e), EXTRAS.get(top, "all"))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `tsuya` command."""
    common = argparse.ArgumentParser(add_help=False)
    _global_options(common, top=False)
    ap = argparse.ArgumentParser(prog="tsuya", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--version", action="store_true", help="print the version (with -v: the renderer too)"
    )
    ap.add_argument("-v", "--verbose", action="store_true", help="with --version: more detail")
    _global_options(ap, top=True)
    sub = ap.add_subparsers(dest="cmd", metavar="COMMAND")
    # every command also takes the global options after its name (a later definition of
    # the same option in a command wins)
    command = functools.partial(sub.add_parser, parents=[common], conflict_handler="resolve")

    r = command("render", help="render a job file to EXR/PNG frames and a manifest")
    r.add_argument("job", help="job spec (JSON)")
    r.add_argument("--frames", help="frame numbers, e.g. 1-10,20,30-40:2 (default: all)")
    r.add_argument("--out", help="output folder (default: the spec's outputs.dir)")
    r.add_argument(
        "--chunk",
        metavar="K/N",
        help="render only chunk K of N (contiguous, of --frames or all frames), for farms",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")
    r.add_argument(
        "--progress",
        choices=("auto", "bar", "lines", "openjd", "none"),
        default="auto",
        help="auto (default): openjd under Open Job Description, a bar on a terminal, "
        "else one line per frame on stderr",
    )
    r.add_argument(
        "--check",
        metavar="GOLDEN_DIR",
        help="compare the frames with the goldens there (exact on the same renderer "
        "fingerprint, thresholds elsewhere); exit 1 on a mismatch",
    )
    r.add_argument(
        "--update",
        action="store_true",
        help="with --check: rewrite the goldens of this renderer fingerprint instead",
    )
    r.add_argument(
        "--golden-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="with --update: keep the goldens box-filtered to S of their size (1/k: 0.5, 0.25)",
    )
    r.add_argument(
        "--golden-files",
        choices=("all", "png", "half-exr"),
        default="all",
        help="with --update: keep every file (default), only the PNGs, or only the EXRs in half",
    )
    r.set_defaults(fn=_cmd_render)

    c = command(
        "compare",
        help="compare images or sequences as idiff does (exit 0 pass, "
        "1 warn, 2 fail, 3 size/channel mismatch, 4 file error)",
    )
    c.add_argument("a", help="image, folder, or sequence pattern (name.####.exr, name.%%04d.png)")
    c.add_argument("b", help="image, folder, or sequence pattern")
    for opt, default, what in (
        ("fail", COMPARE_FAIL, "failure absolute difference threshold"),
        ("failrelative", 0.0, "failure relative threshold"),
        ("failpercent", 0.0, "allow this percentage of pixels to fail"),
        ("hardfail", float("inf"), "fail if any one value exceeds this error"),
        ("warn", COMPARE_WARN, "warning absolute difference threshold"),
        ("warnrelative", 0.0, "warning relative threshold"),
        ("warnpercent", 0.0, "allow this percentage of pixels to warn"),
        ("hardwarn", float("inf"), "warn if any one value exceeds this error"),
    ):
        c.add_argument(
            f"--{opt}",
            f"-{opt}",
            type=float,
            default=default,
            metavar="VAL",
            help=f"{what} (default {default:g})",
        )
    c.add_argument(
        "--allowfailures",
        "-allowfailures",
        type=int,
        default=0,
        metavar="N",
        help="pass if at most N pixels fail (default 0)",
    )
    c.add_argument(
        "--aov",
        action="append",
        metavar="NAME",
        help="compare only this AOV (beauty, diffuse, highlight, N, Nb, Z); repeatable",
    )
    c.add_argument(
        "--pad",
        action="store_true",
        help="compare different sizes/channels over their union, missing values black (idiff 2.x)",
    )
    c.add_argument(
        "--diff", metavar="PATH", help="write |A - B| x scale (PNG or EXR; a folder for sequences)"
    )
    c.add_argument(
        "-o",
        metavar="PATH",
        help="as idiff: write the difference image (A - B) x scale (a folder for sequences)",
    )
    c.add_argument("-abs", action="store_true", help="with -o: the absolute difference, as idiff")
    c.add_argument(
        "--scale", "-scale", type=float, default=1.0, help="diff image scale (default 1)"
    )
    c.add_argument(
        "--flip", action="store_true", help="report the mean FLIP error (LDR for PNG, HDR for EXR)"
    )
    c.add_argument(
        "--flipfail", type=float, metavar="VAL", help="fail when the mean FLIP error is over VAL"
    )
    c.add_argument("--json", metavar="PATH", help="write a JSON report")
    c.add_argument("-q", action="store_true", help="print only what did not pass, and the summary")
    c.set_defaults(fn=_cmd_compare)

    m = command(
        "assemble",
        help="after all chunks: check the manifest is complete, write the "
        "contact sheet and key-space map",
    )
    m.add_argument("job", help="job spec (JSON)")
    m.add_argument("--out", help="output folder (default: the spec's outputs.dir)")
    m.add_argument(
        "--frames",
        help="the frames the sequence must hold and the contact sheet shows, e.g. 1-4 "
        "(default: all; what the farm rendered)",
    )
    m.add_argument("--pictures-only", action="store_true", help="do not require every frame")
    m.set_defaults(fn=_cmd_assemble)

    k = command(
        "keys",
        help="print the interpolated highlight (u, v) of a key file, or of a job's layer "
        "with its aimed keys and pin solved; `keys aim` solves a key from a pixel or point",
        description="tsuya keys KEYS | JOB --layer NAME [--view RX RY --light RX RY]: the "
        "highlight (u, v) at a view and light. tsuya keys aim JOB --layer NAME --frame N "
        "(--pixel X Y | --point X Y Z [--piece ID | --bone NAME]) [--write]: the key that "
        "puts the layer's highlight centre on that pixel of frame N (x right, y down, pixel "
        "centres at i + 0.5) or surface point; --write adds it to the layer's key file, "
        "aimed at the surface point it found (so it stays on that spot when the camera or "
        "resolution change).",
    )
    k.add_argument("keys", help="key file or job file (JSON), or `aim`")
    k.add_argument("job", nargs="?", help="with `aim`: the job file")
    k.add_argument("--layer", help="a job's highlight layer (its name)")
    k.add_argument("--frame", type=int, help="aim: the frame number whose view and light key")
    k.add_argument("--pixel", nargs=2, type=float, metavar=("X", "Y"), help="aim at a pixel")
    k.add_argument(
        "--point", nargs=3, type=float, metavar=("X", "Y", "Z"), help="aim at a surface point"
    )
    k.add_argument("--piece", type=int, help="aim: the piece the --point is on")
    k.add_argument("--bone", help="aim: the bone whose nearest piece the --point is on")
    k.add_argument("--write", action="store_true", help="aim: add the key to the key file")
    for angles in ("--view", "--light"):
        k.add_argument(
            angles, nargs=2, type=float, metavar=("RX", "RY"), help="default 0 0 (a job: frame 1's)"
        )
    k.add_argument(
        "--relative",
        nargs=2,
        type=float,
        metavar=("DRX", "DRY"),
        help="give the relative rotation directly instead of view and light",
    )
    k.add_argument(
        "--fixed",
        nargs=2,
        type=float,
        default=(0.5, 0.5),
        metavar=("U", "V"),
        help="position used when the key file has no keys",
    )
    k.set_defaults(fn=_cmd_keys)

    s = command(
        "schema",
        help="write the JSON Schemas of the job spec and key file (and the service's OpenAPI)",
    )
    s.add_argument("--out", default="docs", help="folder (default: docs)")
    s.set_defaults(fn=_cmd_schema)

    b = command("bench", help="speed against error: sweep, peers (pyrender, floor), report")
    b.add_argument("--quick", action="store_true", help="the CI smoke run (256², under a minute)")
    b.add_argument("--out", help="report folder (default: docs, or bench-out with --quick)")
    b.add_argument(
        "--fit-model",
        action="store_true",
        help="also fit the error model behind the auto settings (tsuya.quality): into the "
        "source tree of a checkout, else into the report folder (--out)",
    )
    b.add_argument(
        "--fit-cost",
        action="store_true",
        help="also fit the frame-time model the pilot orders its candidates by (model.json "
        "cost) to this run's sweeps: written as --fit-model writes",
    )
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.set_defaults(fn=_cmd_bench)

    i = command(
        "inspect",
        help="list a mesh's parts, materials, connected pieces, bones and VRM meta "
        "(what masks can name); --sheet draws the pieces numbered",
    )
    i.add_argument("mesh", help="mesh file (glTF, GLB, VRM, OBJ, ...)")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.add_argument(
        "--sheet", metavar="PNG", help="write front, side and back views, pieces numbered"
    )
    i.add_argument(
        "--turn", type=float, metavar="DEG", help="turn about +Y (default: auto, as jobs do)"
    )
    i.add_argument(
        "--pose",
        metavar="POSE",
        help="pose the avatar first: a preset (a, relaxed), a .vrma file, or a job's pose as JSON",
    )
    i.add_argument("--time", type=float, default=0.0, metavar="SEC", help="the .vrma's time")
    i.add_argument(
        "--expression", action="append", metavar="NAME[=W]", help="an expression (repeatable)"
    )
    i.add_argument(
        "--split",
        type=int,
        action="append",
        metavar="PIECE",
        help="list (and draw, with --sheet) the regions of this piece, as a mask's `regions` "
        "names them (repeatable)",
    )
    i.add_argument(
        "--by",
        choices=("crease", "uv", "color"),
        default="crease",
        help="with --split: cut at creases (default), UV seams or colour edges",
    )
    i.add_argument("--angle", type=float, help="with --by crease: degrees (default 30)")
    i.add_argument("--tolerance", type=float, help="with --by color: linear (default 0.1)")
    i.set_defaults(fn=_cmd_inspect)

    d = command(
        "demo",
        help="make the demo assets (head, avatar, highlight textures) and the sample jobs",
    )
    d.add_argument(
        "--out", help="folder for the assets (default: jobs/assets, or JOBS/assets with --jobs)"
    )
    d.add_argument(
        "--jobs",
        metavar="DIR",
        help="also write the sample jobs, key files and OpenJD template into DIR",
    )
    d.set_defaults(fn=_cmd_demo)

    for name, helptext in (
        ("serve", "the HTTP job service: API plus embedded worker processes"),
        ("worker", "a render worker (more on this machine, or others with --redis)"),
    ):
        w = command(name, help=helptext)
        w.add_argument("--config", help="TOML settings file (else TSUYA_CONFIG)")
        w.add_argument("--storage", help="storage folder: assets, jobs, job table (TSUYA_STORAGE)")
        w.add_argument(
            "--redis",
            dest="redis_url",
            metavar="URL",
            help="Redis URL for the queue (default: SQLite in the storage folder)",
        )
        w.add_argument(
            "--database-url",
            metavar="URL",
            help="postgresql://USER@HOST:PORT/DB for the job table (TSUYA_DATABASE_URL; "
            "default: SQLite in the storage folder)",
        )
        if name == "worker":
            w.add_argument(
                "--work-dir",
                help="this host's scratch folder for chunks in progress (default STORAGE/work)",
            )
        if name == "serve":
            w.add_argument("--host", help="bind address (default 127.0.0.1)")
            w.add_argument("--port", type=int, help="port (default 8600)")
            w.add_argument("--workers", type=int, help="embedded worker processes (default 1)")
        w.set_defaults(fn=_cmd_serve if name == "serve" else _cmd_worker)

    a = ap.parse_args(argv)
    if a.version:
        print(_version(a.verbose))
        return 0
    if a.cmd is None:
        ap.print_usage(sys.stderr)
        print("tsuya: error: a command is needed (tsuya --help lists them)", file=sys.stderr)
        return 2
    from . import logs

    if a.log_level is None:
        a.log_level = "info" if a.cmd in ("serve", "worker") else "warning"
    logs.setup(a.log_level, a.log_format)
    openjd = bool(os.environ.get(OPENJD_ENV)) or getattr(a, "progress", None) == "openjd"

    def fail(e, code: int) -> int:
        log.debug("%s failed", a.cmd, exc_info=True)
        fields = {"field": e.field, "reason": e.reason} if isinstance(e, TsuyaError) else {}
        logs.console(f"tsuya: error: {e}", "error", msg=str(e), exit_code=code, **fields)
        if openjd:
            print(f"openjd_fail: {e}", flush=True)
        return code

    try:
        return a.fn(a)
    except MissingDependency as e:
        return fail(e, 4 if a.cmd == "compare" else e.exit_code)
    except ModuleNotFoundError as e:  # an optional package a command reached for
        return fail(_missing(e, a.cmd), 4 if a.cmd == "compare" else 3)
    except TsuyaError as e:
        return fail(e, e.exit_code)
    except __import__("pydantic").ValidationError as e:
        lines = str(e).splitlines()
        return fail(f"settings: {lines[0]} {' '.join(lines[1:3])}", 2)
    except OSError as e:  # disk full, permissions, a path that is a file: one line, exit 3
        return fail(_io_message(e), 3)
    except KeyboardInterrupt:
        logs.console("tsuya: interrupted", "error", msg="interrupted", exit_code=130)
        return 130


if __name__ == "__main__":
    sys.exit(main())
