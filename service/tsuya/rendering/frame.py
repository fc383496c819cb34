"""The frame step: what one frame of a job draws, from its angles.

`frame_inputs(job, scene, angles)` gives the frame's camera (tsuya.camera: the job's
camera spec over the scene's framing), the light's world direction and each highlight
layer's placement: its key path read at the relative rotation of the light against the
view (method.angles.relative), with aimed keys solved (`Scene.paths`, tsuya.aim) and a
pinned layer's offset moved onto its pin as this frame's camera sees it
(`aim.placements_for_frame`). The batch, live previews, the key
editor, the bench and the error model's sample of frames (`model_frames`) all take their
frames from here, so they draw the same frame from the same angles.

`job` is the job as asked for now and `scene` the resolved scene it is drawn on: the
live renderer keeps a scene built for an earlier job that differs only in what is per
frame (angles, camera distance, target and fov, keys, positions), so the camera and keys
are read from `job` (aimed keys solved on `scene` when `job` is not the scene's own), the
framing and pins from `scene`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..aim import PinnedAt, pinned, placements_for_frame, resolve
from ..camera import make_camera
from ..method.angles import direction, relative
from ..method.frame import Camera
from ..method.keys import Placement
from ..quality.inputs import frame_sample
from ..scene import Scene
from ..sequence import FrameAngles
from ..sequence import frames as job_frames
from ..spec import Job


@dataclass(frozen=True)
class FrameInputs:
    """One frame's camera, light (3,) world unit vector toward the light, each layer's
    placement on its lat-long, the relative rotation (drx, dry) the keys were read at
    (degrees), and each pinned layer's pin at this frame (aim.PinnedAt; None where a layer
    is not pinned)."""

    camera: Camera
    light: np.ndarray
    placements: list[Placement]
    relative: tuple[float, float]
    pins: list[PinnedAt | None]


def frame_inputs(
    job: Job,
    scene: Scene,
    angles: FrameAngles,
    overrides: Sequence[tuple[float, float] | None] | None = None,
) -> FrameInputs:
    """The frame of `job` at `angles` on `scene`. overrides: per layer a (u, v) that moves
    its highlight there instead of the keyed position (None keeps the keyed one); the
    keyed shape (scale, rotation, opacity) stays."""
    drx, dry = relative(angles.view, angles.light)
    camera = make_camera(job, angles, scene.fit)
    paths = scene.paths if job is scene.job else resolve(scene, job).paths
    pins = pinned(scene, camera)
    places = placements_for_frame(scene, camera, [p.placement(drx, dry) for p in paths], pins)
    if overrides is not None:
        places = [
            k if o is None else replace(k, u=float(o[0]), v=float(o[1]))
            for k, o in zip(places, overrides)
        ]
    return FrameInputs(camera, direction(*angles.light), places, (drx, dry), pins)


def model_frames(job: Job, scene: Scene) -> list[FrameInputs]:
    """The frames the error model looks at (quality.inputs.frame_sample of the job's
    frames), through the frame step."""
    frames = job_frames(job.spec)
    return [frame_inputs(job, scene, frames[i]) for i in frame_sample(len(frames))]
