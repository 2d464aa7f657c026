"""The bones of an OpenXR 26-joint hand, for drawing skeletons (rerun, ROS markers, PNGs)."""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from hgcli.session.model import HAND_JOINTS


def _bones() -> tuple[tuple[int, int], ...]:
    idx = {name: i for i, name in enumerate(HAND_JOINTS)}
    pairs = [(idx["wrist"], idx["palm"])]
    fingers = {
        "thumb": ("metacarpal", "proximal", "distal", "tip"),
        "index": ("metacarpal", "proximal", "intermediate", "distal", "tip"),
        "middle": ("metacarpal", "proximal", "intermediate", "distal", "tip"),
        "ring": ("metacarpal", "proximal", "intermediate", "distal", "tip"),
        "little": ("metacarpal", "proximal", "intermediate", "distal", "tip"),
    }
    for finger, parts in fingers.items():
        chain = [idx["wrist"], *(idx[f"{finger}_{p}"] for p in parts)]
        pairs += list(itertools.pairwise(chain))
    return tuple(pairs)


#: 25 (parent, child) joint-index pairs: wrist-palm, then each finger from the wrist out.
HAND_BONES: tuple[tuple[int, int], ...] = _bones()
BONE_INDEX: NDArray[np.int64] = np.array(HAND_BONES, np.int64)
