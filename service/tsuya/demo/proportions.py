"""The demo avatar's proportions, shared by its geometry (avatar.py) and its rig
(rigging.py): the humanoid bones' rest positions, the head and the eyes on its face."""

from __future__ import annotations

import numpy as np

# humanoid bones: name -> (parent, position in +Z-facing model space)
BONES = {
    "hips": (None, (0.0, 0.80, 0.0)),
    "spine": ("hips", (0.0, 0.92, 0.0)),
    "chest": ("spine", (0.0, 1.06, 0.0)),
    "neck": ("chest", (0.0, 1.24, 0.0)),
    "head": ("neck", (0.0, 1.32, 0.0)),
    "leftEye": ("head", (0.04, 1.426, 0.08)),
    "rightEye": ("head", (-0.04, 1.426, 0.08)),
    "leftUpperLeg": ("hips", (0.08, 0.78, 0.0)),
    "leftLowerLeg": ("leftUpperLeg", (0.08, 0.43, 0.0)),
    "leftFoot": ("leftLowerLeg", (0.08, 0.07, 0.0)),
    "rightUpperLeg": ("hips", (-0.08, 0.78, 0.0)),
    "rightLowerLeg": ("rightUpperLeg", (-0.08, 0.43, 0.0)),
    "rightFoot": ("rightLowerLeg", (-0.08, 0.07, 0.0)),
    "leftUpperArm": ("chest", (0.15, 1.20, 0.0)),
    "leftLowerArm": ("leftUpperArm", (0.38, 1.20, 0.0)),
    "leftHand": ("leftLowerArm", (0.60, 1.20, 0.0)),
    "rightUpperArm": ("chest", (-0.15, 1.20, 0.0)),
    "rightLowerArm": ("rightUpperArm", (-0.38, 1.20, 0.0)),
    "rightHand": ("rightLowerArm", (-0.60, 1.20, 0.0)),
}

HEAD_C = np.array([0.0, 1.43, 0.0])
HEAD_R = 0.11
HEAD_SCALE = np.array([0.95, 1.05, 1.0])  # the head's radii, in HEAD_R
EYE_X, EYE_Y = 0.042, -0.004  # each eye's centre on the face, from HEAD_C (x: +-)
EYE_WHITE_RADII = np.array([0.026, 0.032, 0.006])  # across, up, deep
EYE_WHITE_OUT = 0.0015  # how far the eye white stands out of the face at its centre
EYE_GAP = 0.0015  # iris in front of the eye white (a few steps of a 24-bit depth buffer)
IRIS_R = 0.018


def _face_point(x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The point of the head's front surface at (x, y) from HEAD_C, and its outward unit
    normal: (3,), (3,) float64. Eyes sit there facing along it (a little outward and up),
    so neither the face nor the eye white cuts into the flat iris."""
    r = HEAD_R * HEAD_SCALE
    z = r[2] * np.sqrt(1.0 - (x / r[0]) ** 2 - (y / r[1]) ** 2)
    p = np.array([x, y, z])
    n = p / r**2
    return HEAD_C + p, n / np.linalg.norm(n)


def eye_frame(sgn: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(centre on the face, outward normal n, right, up) of the left (sgn 1, at +X) or
    right (-1) eye, facing +Z: (3,) float64 each."""
    s, n = _face_point(sgn * EYE_X, EYE_Y)
    right = np.cross((0.0, 1.0, 0.0), n)
    right /= np.linalg.norm(right)
    return s, n, right, np.cross(n, right)
