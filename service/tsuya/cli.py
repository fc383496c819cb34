"""`tsuya`: render jobs, inspect keys, write the schemas, make the demo assets.

Exit codes: 0 done, 2 bad input (spec, key file, mesh, image), 3 render failure.
Errors print one line, `tsuya: error: FIELD: REASON`, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import TsuyaError


def _cmd_render(a) -> int:
    from tqdm import tqdm

    from .runner import render_job
    from .sequence import parse_frame_ranges
    from .spec import load_job

    job = load_job(a.job)
    n = job.spec.frame_count()
    frames = parse_frame_ranges(a.frames, n, job.spec.outputs.first_frame) if a.frames else None
    bar = tqdm(total=len(frames) if frames else n, unit="frame", disable=a.quiet or None,
               file=sys.stderr, desc=job.spec.name)
    manifest = render_job(job, frames=frames, out_dir=a.out,
                          progress=lambda k, total: bar.update(1))
    bar.close()
    run = manifest["last_run"]
    out = job.out_dir(a.out)
    print(f"{run['frames']} frames in {run['seconds']:.2f} s "
          f"({run['cube_rebuilds']} cube rebuilds) -> {out} [{manifest['fingerprint']}]")
    return 0


def _cmd_keys(a) -> int:
    from .errors import SpecError
    from .spec import load_keys

    kf = load_keys(Path(a.keys), "keys")
    try:  # the key file itself is the field here (spec.key_path would say "keys.keys")
        path = kf.path(tuple(a.fixed))
    except ValueError as e:  # KeyConflict and other bad key sets
        raise SpecError("keys", str(e)) from None
    from .method.angles import relative
    if a.relative is not None:
        rel = [tuple(a.relative)]
    else:
        rel = [relative((a.view[0], a.view[1]), (a.light[0], a.light[1]))]
    for drx, dry in rel:
        u, v = path.at(drx, dry)
        print(json.dumps({"drx": drx, "dry": dry, "u": round(u, 9), "v": round(v, 9),
                          "interpolation": kf.interpolation, "keys": len(kf.keys)}))
    return 0


def _cmd_schema(a) -> int:
    from .spec import json_schema, keys_schema

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "job.schema.json").write_text(json.dumps(json_schema(), indent=1) + "\n")
    (out / "keys.schema.json").write_text(json.dumps(keys_schema(), indent=1) + "\n")
    print(f"wrote {out / 'job.schema.json'} and {out / 'keys.schema.json'}")
    return 0


def _cmd_demo(a) -> int:
    from .demo import make_demo_assets

    for p in make_demo_assets(Path(a.out)):
        print(p)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `tsuya` command."""
    ap = argparse.ArgumentParser(prog="tsuya", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("render", help="render a job file to EXR/PNG frames and a manifest")
    r.add_argument("job", help="job spec (JSON)")
    r.add_argument("--frames", help="frame numbers, e.g. 1-10,20,30-40:2 (default: all)")
    r.add_argument("--out", help="output folder (default: the spec's outputs.dir)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(fn=_cmd_render)

    k = sub.add_parser("keys", help="print the interpolated highlight (u, v) of a key file")
    k.add_argument("keys", help="key file (JSON)")
    k.add_argument("--view", nargs=2, type=float, default=(0.0, 0.0), metavar=("RX", "RY"))
    k.add_argument("--light", nargs=2, type=float, default=(0.0, 0.0), metavar=("RX", "RY"))
    k.add_argument("--relative", nargs=2, type=float, metavar=("DRX", "DRY"),
                   help="give the relative rotation directly instead of view and light")
    k.add_argument("--fixed", nargs=2, type=float, default=(0.5, 0.5), metavar=("U", "V"),
                   help="position used when the key file has no keys")
    k.set_defaults(fn=_cmd_keys)

    s = sub.add_parser("schema", help="write the JSON Schemas of the job spec and key file")
    s.add_argument("--out", default="docs", help="folder (default: docs)")
    s.set_defaults(fn=_cmd_schema)

    d = sub.add_parser("demo", help="make the demo assets (head mesh, highlight textures)")
    d.add_argument("--out", default="jobs/assets", help="folder (default: jobs/assets)")
    d.set_defaults(fn=_cmd_demo)

    a = ap.parse_args(argv)
    try:
        return a.fn(a)
    except TsuyaError as e:
        print(f"tsuya: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("tsuya: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
