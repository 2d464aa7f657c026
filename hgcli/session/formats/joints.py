"""Hand joint sets and their mapping onto the OpenXR 26 (reference: headset-formats.md).

Known sets: OpenXR / HoloLens 2 (26 joints, palm first) and WebXR (25 joints, no palm);
MRTK 2's names (its 26 joints without ``None``, wrist before palm) map by name too.
A WebXR hand gets its palm derived: the midpoint of the middle metacarpal and the middle
proximal joint (where OpenXR puts the palm centre), with the middle metacarpal's
orientation and radius, valid only where both source joints are.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32
from hgcli.session.model import HAND_JOINTS, PALM

WEBXR_JOINTS: tuple[str, ...] = (
    "wrist",
    "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    "index-finger-metacarpal", "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate", "index-finger-phalanx-distal", "index-finger-tip",
    "middle-finger-metacarpal", "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate", "middle-finger-phalanx-distal", "middle-finger-tip",
    "ring-finger-metacarpal", "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate", "ring-finger-phalanx-distal", "ring-finger-tip",
    "pinky-finger-metacarpal", "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate", "pinky-finger-phalanx-distal", "pinky-finger-tip",
)
#: WebXR joint i is OpenXR joint i + 1 (same order, OpenXR adds the palm in front).
WEBXR_TO_OPENXR: dict[str, int] = {name: i + 1 for i, name in enumerate(WEBXR_JOINTS)}
OPENXR_INDEX: dict[str, int] = {name: i for i, name in enumerate(HAND_JOINTS)}

def _mrtk_names() -> dict[str, int]:
    """MRTK 2 ``TrackedHandJoint`` names (lower case) to OpenXR indices: Knuckle is the
    proximal joint, MiddleJoint the intermediate, DistalJoint the distal, Pinky little."""
    out = {"wrist": OPENXR_INDEX["wrist"], "palm": OPENXR_INDEX["palm"],
           "thumbmetacarpaljoint": OPENXR_INDEX["thumb_metacarpal"],
           "thumbproximaljoint": OPENXR_INDEX["thumb_proximal"],
           "thumbdistaljoint": OPENXR_INDEX["thumb_distal"],
           "thumbtip": OPENXR_INDEX["thumb_tip"]}
    parts = {"metacarpal": "metacarpal", "knuckle": "proximal", "middlejoint": "intermediate",
             "distaljoint": "distal", "tip": "tip"}
    for mrtk, finger in (("index", "index"), ("middle", "middle"), ("ring", "ring"),
                         ("pinky", "little")):
        for suffix, part in parts.items():
            out[mrtk + suffix] = OPENXR_INDEX[f"{finger}_{part}"]
    return out


MRTK_TO_OPENXR: dict[str, int] = _mrtk_names()
MIDDLE_METACARPAL = OPENXR_INDEX["middle_metacarpal"]
MIDDLE_PROXIMAL = OPENXR_INDEX["middle_proximal"]
KNOWN_SETS = "26 (OpenXR / HoloLens 2, palm first) or 25 (WebXR, no palm)"


def openxr_index(name: str) -> int | None:
    """The OpenXR index of a joint named in OpenXR (``index_tip``), WebXR
    (``index-finger-tip``) or MRTK 2 (``IndexTip``) spelling, or None for an unknown name."""
    key = name.strip().lower()
    for names in (OPENXR_INDEX, WEBXR_TO_OPENXR, MRTK_TO_OPENXR):
        if key in names:
            return names[key]
    return None


def derive_palm(position: F32, orientation: F32, radius: F32,
                flags: NDArray[np.uint8]) -> None:
    """Fill the palm (index 0) in place from the middle metacarpal and proximal joints.

    Arrays have the joint axis second to last (position (..., 26, 3), orientation
    (..., 26, 4), radius and flags (..., 26)).
    """
    a = position[..., MIDDLE_METACARPAL, :]
    b = position[..., MIDDLE_PROXIMAL, :]
    position[..., PALM, :] = 0.5 * (a + b)
    orientation[..., PALM, :] = orientation[..., MIDDLE_METACARPAL, :]
    radius[..., PALM] = radius[..., MIDDLE_METACARPAL]
    flags[..., PALM] = flags[..., MIDDLE_METACARPAL] & flags[..., MIDDLE_PROXIMAL]
