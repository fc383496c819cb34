"""A job's frames: view and light angles per frame, from the spec's sequence."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SpecError
from .method.angles import angles as to_angles
from .spec import Angles, FrameList, JobSpec, LightSweep, Still, Turntable


@dataclass(frozen=True)
class FrameAngles:
    """One frame's camera and light angles (degrees)."""

    index: int  # 0-based frame index within the job
    view: tuple[float, float]
    light: tuple[float, float]


def _steps(start: float, degrees: float, n: int, endpoint: bool) -> np.ndarray:
    if n == 1:
        return np.array([start])
    return start + degrees * np.arange(n) / (n - 1 if endpoint else n)


def _angles(a, prev_ry, field) -> tuple[float, float]:
    if isinstance(a, Angles):
        return (a.rx, a.ry)
    try:
        return to_angles(np.asarray(a, dtype=np.float64), prev_ry)
    except ValueError as e:
        raise SpecError(field, str(e)) from None


def frames(spec: JobSpec) -> list[FrameAngles]:
    """All frames of the job, in order."""
    cam = spec.camera
    view0 = (
        _angles(cam.vector, None, "camera.vector") if cam.vector is not None else (cam.rx, cam.ry)
    )
    lt = spec.light
    light0 = _angles(lt.vector, None, "light.vector") if lt.vector is not None else (lt.rx, lt.ry)
    s = spec.sequence
    if isinstance(s, Still):
        return [FrameAngles(0, view0, light0)]
    if isinstance(s, Turntable):
        return [
            FrameAngles(i, (view0[0], float(ry)), light0)
            for i, ry in enumerate(_steps(s.start, s.degrees, s.frames, s.endpoint))
        ]
    if isinstance(s, LightSweep):
        out = []
        for i, a in enumerate(_steps(s.start, s.degrees, s.frames, s.endpoint)):
            light = (float(a), light0[1]) if s.axis == "rx" else (light0[0], float(a))
            out.append(FrameAngles(i, view0, light))
        return out
    assert isinstance(s, FrameList)
    out, prev_v, prev_l = [], None, None
    for i, f in enumerate(s.frames):
        v = _angles(f.view, prev_v, f"sequence.frames[{i}].view")
        li = _angles(f.light, prev_l, f"sequence.frames[{i}].light")
        prev_v, prev_l = v[1], li[1]
        out.append(FrameAngles(i, v, li))
    return out


def parse_frame_ranges(text: str, count: int, first: int) -> list[int]:
    """Frame numbers from `1-10,20,30-40:2` (inclusive ranges, optional step), sorted and
    each once, of a job of `count` frames numbered from `first`."""
    picked: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            rng, _, step = part.partition(":")
            a, sep, b = rng.partition("-")
            lo = int(a)
            hi = int(b) if sep else lo
            st = int(step) if step else 1
        except ValueError:
            raise SpecError(
                "frames", f"cannot read {part!r}: use forms like 1-10, 20, 30-40:2"
            ) from None
        if st <= 0 or hi < lo:
            raise SpecError("frames", f"{part!r} is an empty range")
        for n in range(lo, hi + 1, st):
            _check_number(n, count, first)
            picked.append(n)
    if not picked:
        raise SpecError("frames", "no frames selected")
    return sorted(set(picked))


def _check_number(n: int, count: int, first: int) -> None:
    if not first <= n < first + count:
        raise SpecError(
            "frames", f"frame {n} is outside the job's frames {first}-{first + count - 1}"
        )


def pick_frames(frames, count: int, first: int) -> list[int] | None:
    """Frame numbers (from `first`, `outputs.first_frame`, as the CLI numbers them and
    the files are named), sorted, of `frames`: None (all), a range text (`"1-8,12"`) or
    numbers (`[1, 12]`)."""
    if frames is None:
        return None
    if isinstance(frames, int):
        frames = [frames]
    if not isinstance(frames, str):
        frames = ",".join(str(int(n)) for n in frames)
    return parse_frame_ranges(frames, count, first)


def select(spec: JobSpec, numbers: list[int] | None) -> list[FrameAngles]:
    """The frames with these frame numbers (from `outputs.first_frame`), in the order
    given; None: every frame. A number outside the job is a SpecError ("frames")."""
    every = frames(spec)
    if numbers is None:
        return every
    first = spec.outputs.first_frame
    for n in numbers:
        _check_number(int(n), len(every), first)
    return [every[int(n) - first] for n in numbers]


def parse_chunk(text: str) -> tuple[int, int]:
    """`K/N` (1-based chunk K of N) as (k, n)."""
    try:
        k_s, sep, n_s = text.partition("/")
        if not sep:
            raise ValueError
        k, n = int(k_s), int(n_s)
    except ValueError:
        raise SpecError(
            "chunk", f"cannot read {text!r}: use K/N, e.g. 3/8 (chunk 3 of 8)"
        ) from None
    if n < 1 or not 1 <= k <= n:
        raise SpecError("chunk", f"{text!r}: K must be in 1..N and N at least 1")
    return k, n


def chunk_frames(picked: list[int], k: int, n: int) -> list[int]:
    """Chunk k (1-based) of n of the frames `picked`: contiguous runs, in order, whose sizes
    differ by at most one; the n chunks together are `picked`, each frame in exactly one.
    A chunk may be empty when n exceeds the number of frames."""
    m = len(picked)
    return picked[(k - 1) * m // n : k * m // n]
