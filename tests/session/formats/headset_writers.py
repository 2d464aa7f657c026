"""Writers for headset recordings in their published layouts, written for the tests from
the specification (headset-formats.md), independently of hgcli's readers: plain
``struct``/text output, no shared code with ``hgcli.session.formats``.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

WEBXR_NAMES = (
    "wrist", "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal",
    "thumb-tip", "index-finger-metacarpal", "index-finger-phalanx-proximal",
    "index-finger-phalanx-intermediate", "index-finger-phalanx-distal", "index-finger-tip",
    "middle-finger-metacarpal", "middle-finger-phalanx-proximal",
    "middle-finger-phalanx-intermediate", "middle-finger-phalanx-distal",
    "middle-finger-tip", "ring-finger-metacarpal", "ring-finger-phalanx-proximal",
    "ring-finger-phalanx-intermediate", "ring-finger-phalanx-distal", "ring-finger-tip",
    "pinky-finger-metacarpal", "pinky-finger-phalanx-proximal",
    "pinky-finger-phalanx-intermediate", "pinky-finger-phalanx-distal", "pinky-finger-tip",
)
OPENXR_NAMES = (
    "palm", "wrist", "thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip",
    "index_metacarpal", "index_proximal", "index_intermediate", "index_distal", "index_tip",
    "middle_metacarpal", "middle_proximal", "middle_intermediate", "middle_distal",
    "middle_tip", "ring_metacarpal", "ring_proximal", "ring_intermediate", "ring_distal",
    "ring_tip", "little_metacarpal", "little_proximal", "little_intermediate",
    "little_distal", "little_tip",
)


# ---- hl2ss ----------------------------------------------------------------------------
def write_hl2ss_si(path: Path, ticks: np.ndarray, valid: np.ndarray, head: np.ndarray,
                   eye: np.ndarray, joints: np.ndarray, accuracy: np.ndarray, *,
                   magic: bytes = b"HL2SSV23", port: int = 3812, user: bytes = b"") -> None:
    """An hl2ss spatial-input file, packet by packet with ``struct``.

    ticks (N,) 100 ns; valid (N,) mask; head (N, 9) position, forward, up; eye (N, 6);
    joints (N, 2, 26, 8): qx qy qz qw px py pz radius; accuracy (N, 2, 26) int.
    """
    out = bytearray(struct.pack("<8sHI", magic, port, len(user)) + user)
    for k in range(len(ticks)):
        payload = bytearray(struct.pack("<I", int(valid[k])))
        payload += struct.pack("<9f", *head[k])
        payload += struct.pack("<6f", *eye[k])
        for h in range(2):
            for j in range(26):
                payload += struct.pack("<8f", *joints[k, h, j])
                payload += struct.pack("<i", int(accuracy[k, h, j]))
        out += struct.pack("<QI", int(ticks[k]), len(payload)) + payload
    path.write_bytes(bytes(out))


# ---- Device Portal OBJ ----------------------------------------------------------------
def write_device_portal_obj(path: Path, objects: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """A Device Portal export: one ``o Object.N`` block per surface, ``f a//a`` faces
    (1-based, counting vertices of all earlier blocks), a normal per vertex."""
    lines: list[str] = []
    base = 0
    for n, (verts, faces) in enumerate(objects):
        lines.append(f"o Object.{n + 1}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
        lines += ["vn 0.000000 1.000000 0.000000" for _ in verts]
        lines += ["f " + " ".join(f"{base + i + 1}//{base + i + 1}" for i in face)
                  for face in faces]
        base += len(verts)
    path.write_text("\n".join(lines) + "\n")


# ---- IWER -----------------------------------------------------------------------------
def iwer_schema(hands: tuple[str, ...] = ("left", "right"), grip: bool = True,
                gamepad: bool = False) -> list:
    """The schema list of an ActionRecorder capture with one hand input per handedness."""
    schema = []
    for i, handedness in enumerate(hands):
        info = {"handedness": handedness, "targetRayMode": "tracked-pointer",
                "profiles": ["generic-hand"], "hasGrip": grip, "hasHand": True,
                "jointSequence": list(WEBXR_NAMES), "hasGamepad": gamepad}
        if gamepad:
            info.update({"mapping": "", "numButtons": 1, "numAxes": 0})
        schema.append([i, info])
    return schema


def iwer_frame(t_ms: float, head: np.ndarray, inputs: list[tuple[int, np.ndarray, np.ndarray]],
               grip: bool = True, gamepad: bool = False) -> list:
    """A compressed frame: inputs as (index, target ray (7,), joints (25, 8) relative to
    the ray), values rounded to 1e-3 as the recorder does."""
    frame: list = [round(t_ms, 1), *[round(float(v), 3) for v in head]]
    for index, ray, joints in inputs:
        inp: list = [index, *[round(float(v), 3) for v in ray]]
        if grip:
            inp.append([round(float(v), 3) for v in ray])
        inp.append([round(float(v), 3) for v in joints.reshape(-1)])
        if gamepad:
            inp.append([[0, 0, 0.0]])
        frame.append(inp)
    return frame


def write_iwer(path: Path, schema: list, frames: list, module: bool = False) -> None:
    text = json.dumps({"schema": schema, "frames": frames})
    path.write_text(f"export const capture = {text};\n" if module else text)


# ---- hgcli CSV ------------------------------------------------------------------------
def write_csv(path: Path, t_s: np.ndarray, head: np.ndarray | None,
              hands: dict[str, np.ndarray], *, units: str = "m", frame: str = "yup_rh",
              names: tuple[str, ...] = OPENXR_NAMES, time_col: str = "t_s",
              time_scale: float = 1.0) -> None:
    """The documented wide CSV: head (N, 7) px py pz qx qy qz qw; hands side -> (N, J, 8)
    px py pz qx qy qz qw radius for the joints ``names`` (NaN written as an empty cell)."""
    cols = [time_col]
    if head is not None:
        cols += [f"head_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    for side in hands:
        for name in names:
            cols += [f"{side}_{name}_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw",
                                                    "radius")]
    rows = [f"# units: {units}", f"# frame: {frame}", ",".join(cols)]
    for k in range(len(t_s)):
        cells = [repr(float(t_s[k] * time_scale)) if time_col != "t_ns"
                 else str(round(t_s[k] * 1e9))]
        values: list[float] = []
        if head is not None:
            values += list(head[k])
        for arr in hands.values():
            values += list(arr[k].reshape(-1))
        cells += ["" if not np.isfinite(v) else repr(float(v)) for v in values]
        rows.append(",".join(cells))
    path.write_text("\n".join(rows) + "\n")
