"""WebXR captures in the IWER ActionRecorder layout (immersive-web-emulation-runtime).

A JSON object ``{schema, frames}``, as JSON or as a JS module ``export const capture =
{...}`` (also minified: ``const e={schema:[...],frames:[...]};export{e as capture};``, bare
keys, ``!0``/``!1`` for true/false, ``.5`` for 0.5). ``schema`` is a list of ``[index,
{handedness, hasGrip, hasHand, jointSequence, hasGamepad, ...}]``. A frame is ``[t_ms,
head px py pz qx qy qz qw, input...]``; an input is ``[index, target-ray px py pz qx qy qz
qw, (grip: 7 numbers), (hand: 25 x 8 numbers px py pz qx qy qz qw radius, in
jointSequence order), (gamepad: list)]``, the bracketed lists present as the schema says.
Hand joints are relative to that input's target-ray pose (joint2world = targetray2world *
joint2targetray). Values are rounded to 1e-3, so quaternions are renormalised. WebXR
``local-floor`` space: right-handed, +y up, metres.
An input missing from a frame was not tracked in it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.session.formats.base import (
    Importer,
    Locator,
    RawHands,
    RawHead,
    ReadOptions,
    Recording,
    fail,
    json_outline,
    read_bytes,
    read_text,
    too_many,
    untracked_hands,
)
from hgcli.session.formats.joints import KNOWN_SETS, WEBXR_JOINTS, WEBXR_TO_OPENXR, derive_palm
from hgcli.session.model import ALL_VALID

_KEYS = re.compile(rb"""["']?schema["']?\s*:""")
_FRAMES = re.compile(rb"""["']?frames["']?\s*:""")
_BARE_KEY = re.compile(r"([{,]\s*)([A-Za-z_$][\w$]*)(\s*:)")
# ``export const capture = {...}``, ``export default {...}``, and what a minifier makes
# of them: ``const e={...};export{e as capture};`` on one line
_MODULE = re.compile(r"^\s*(?:export\s+default\s*|(?:export\s+)?(?:const|let|var)\s+"
                     r"[A-Za-z_$][\w$]*\s*=\s*)", re.S)
_MODULE_END = re.compile(r"\s*;?\s*(?:export\s*\{[^{}]*\}\s*;?\s*)?$")
# a minifier's spellings of true, false and numbers like 0.5 (.5), outside strings
_JS_BOOL = re.compile(r"(?<![\w$\"])!([01])(?![\w$])")
_JS_DOT = re.compile(r"(?<![\w.\"])(-?)\.(\d)")
N_WEBXR = len(WEBXR_JOINTS)
HANDEDNESS = {"left": 0, "right": 1}


def sniff(head: bytes, path: Path) -> bool:
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if not text.startswith((b"{", b"export", b"const", b"let", b"var")):
        return False
    return bool(_KEYS.search(head) and _FRAMES.search(head))


def _load(path: Path, options: ReadOptions) -> dict[str, Any]:
    depth, lists = json_outline(read_bytes(path))
    if depth > options.max_json_depth:
        raise fail(path, f"JSON nests {depth} deep, more than the limit of "
                   f"{options.max_json_depth}", hint="raise [ingest] max_json_depth in a "
                   "--config file if the file is right")
    if lists > options.max_frames:  # a frame is a list in 'frames' (schema entries count too)
        raise too_many(path, "frames", lists, options.max_frames, "max_frames")
    text = read_text(path)
    module = _MODULE.match(text)
    if module:
        text = _MODULE_END.sub("", text[module.end():])
        # a JS object literal: bare keys quoted, !0 / !1 and .5 spelled as JSON spells them
        # (the capture's strings are joint names and handedness: no colons or quotes)
        text = _BARE_KEY.sub(r'\1"\2"\3', text)
        text = _JS_BOOL.sub(lambda m: "true" if m.group(1) == "0" else "false", text)
        text = _JS_DOT.sub(r"\g<1>0.\2", text)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise fail(path, f"is not valid JSON: {err.msg}",
                   f"line {err.lineno} column {err.colno}") from None
    except RecursionError:
        raise fail(path, "JSON is nested too deeply") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("schema"), list) or not isinstance(
            doc.get("frames"), list):
        raise fail(path, "is not an IWER capture: expected an object with 'schema' and "
                   "'frames' lists")
    return doc


def _schema(path: Path, schema: list[Any]) -> dict[int, dict[str, Any]]:
    out: dict[int, dict[str, Any]] = {}
    for k, entry in enumerate(schema):
        if (not isinstance(entry, list) or len(entry) != 2 or not isinstance(entry[0], int)
                or not isinstance(entry[1], dict)):
            raise fail(path, "schema entry is not [index, {...}]", f"schema entry {k}")
        index, info = entry
        if info.get("hasHand"):
            seq = info.get("jointSequence", list(WEBXR_JOINTS))
            if not isinstance(seq, list) or len(seq) != N_WEBXR:
                count = len(seq) if isinstance(seq, list) else "no"
                raise fail(path, f"hand input {index} has {count} joints, which fits no known "
                           f"set ({KNOWN_SETS})", f"schema entry {k}")
            unknown = [j for j in seq if not isinstance(j, str) or j not in WEBXR_TO_OPENXR]
            if unknown:
                raise fail(path, f"hand input {index} names an unknown WebXR joint "
                           f"{unknown[0]!r}", f"schema entry {k}")
            if len(set(seq)) != N_WEBXR:
                raise fail(path, f"hand input {index} names a joint twice", f"schema entry {k}")
            if not isinstance(info.get("handedness"), str) or info["handedness"] not in HANDEDNESS:
                raise fail(path, f"hand input {index} has handedness "
                           f"{info.get('handedness')!r} (expected left or right)",
                           f"schema entry {k}")
        out[index] = info
    return out


def _numbers(path: Path, values: Any, count: int, what: str, k: int) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (count,):
        raise fail(path, f"{what} is not a list of {count} numbers", f"frame {k}")
    return arr


def read(path: Path, options: ReadOptions) -> Recording:
    doc = _load(path, options)
    schema = _schema(path, doc["schema"])
    frames = doc["frames"]
    n = len(frames)
    if n == 0:
        raise fail(path, "holds no frames (an empty capture)")
    t_ms = np.empty(n)
    head = np.empty((n, 7))
    ray = np.full((n, 2, 7), np.nan)
    joints = np.full((n, 2, N_WEBXR, 8), np.nan)
    controller = np.zeros((n, 2), bool)
    orders = {i: np.array([WEBXR_TO_OPENXR[j] - 1 for j in s.get("jointSequence", WEBXR_JOINTS)])
              for i, s in schema.items() if s.get("hasHand")}
    for k, frame in enumerate(frames):
        if not isinstance(frame, list) or len(frame) < 8:
            raise fail(path, "frame is not [t_ms, head pose (7 numbers), inputs...]",
                       f"frame {k}")
        values = _numbers(path, frame[:8], 8, "time and head pose", k)
        t_ms[k] = values[0]
        head[k] = values[1:]
        for inp in frame[8:]:
            if not isinstance(inp, list) or len(inp) < 8 or not isinstance(inp[0], int):
                raise fail(path, "input is not [index, target-ray pose (7 numbers), ...]",
                           f"frame {k}")
            info = schema.get(inp[0])
            if info is None:
                raise fail(path, f"input {inp[0]} is not in the schema", f"frame {k}")
            if not info.get("hasHand"):
                # a controller held in that hand (WebXR tells them apart): counted, so
                # the stretch is reported as controllers, not as a hand lost
                holder = HANDEDNESS.get(str(info.get("handedness")))
                if holder is not None:
                    controller[k, holder] = True
                continue
            pos = 8 + (1 if info.get("hasGrip") else 0)
            if len(inp) <= pos:
                raise fail(path, f"hand input {inp[0]} has no joint list", f"frame {k}")
            h = HANDEDNESS[info["handedness"]]
            ray[k, h] = _numbers(path, inp[1:8], 7, f"target ray of input {inp[0]}", k)
            flat = _numbers(path, inp[pos], N_WEBXR * 8, f"joints of input {inp[0]}", k)
            joints[k, h, orders[inp[0]]] = flat.reshape(N_WEBXR, 8)
    # Beyond 9.2e12 ms the clock overflows int64 nanoseconds.
    bad = ~np.isfinite(t_ms) | (np.abs(t_ms) > 9.2e12) | ~np.all(np.isfinite(head), axis=1)
    if bad.any():
        raise fail(path, "time or head pose is not a finite number (or out of range)",
                   f"frame {int(np.argmax(bad))}")
    t_ns = np.rint(t_ms * 1e6).astype(np.int64)
    warnings: list[str] = []
    hands = _hands(path, t_ns, ray, joints, warnings)
    head_q = _unit(path, head[:, 3:], "head orientation")
    held = controller & ~np.isfinite(ray[:, :, 0])       # a controller, and no hand
    shares = {side: float(held[:, h].mean()) for side, h in HANDEDNESS.items()}
    for side, share in shares.items():
        if share > 0.0:
            warnings.append(f"the {side} input was a controller, not a hand, in "
                            f"{100 * share:.0f} % of the frames: no hand to guide by "
                            "there (not a tracking dropout)")
    return Recording(
        source_frame="yup_rh", units_m=1.0, hands=hands,
        head=RawHead(t_ns=t_ns, position=head[:, :3], orientation=head_q,
                     where=Locator("frame")),
        warnings=tuple(warnings),
        details={"frames": n, "inputs": len(schema),
                 "controller_share": shares,
                 "controller_frames": {side: int(held[:, h].sum())
                                       for side, h in HANDEDNESS.items()}},
    )


def _unit(path: Path, q: np.ndarray, what: str) -> np.ndarray:
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    bad = np.isfinite(norm[..., 0]) & (norm[..., 0] < 0.5)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise fail(path, f"{what} is not a unit quaternion", f"frame {k}")
    out: np.ndarray = q / norm
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a * b of xyzw quaternions (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) rotated by unit xyzw quaternions q (..., 4)."""
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    out: np.ndarray = v + w * t + np.cross(u, t)
    return out


def _hands(path: Path, t_ns: np.ndarray, ray: np.ndarray, joints: np.ndarray,
           warnings: list[str]) -> RawHands:
    n = len(t_ns)
    given = ~np.all(np.isnan(ray), axis=-1)
    present = np.all(np.isfinite(ray), axis=-1) & np.all(np.isfinite(joints), axis=(-1, -2))
    partial = int(np.count_nonzero(given & ~present))
    if partial:
        warnings.append(f"{path}: {partial} hand poses had missing (null) values and are "
                        "taken as untracked")
    ray_q = _unit(path, np.where(present[..., None], ray[..., 3:], [0.0, 0.0, 0.0, 1.0]),
                  "target-ray orientation")
    joint_q = _unit(path, np.where(present[..., None, None], joints[..., 3:7],
                                   [0.0, 0.0, 0.0, 1.0]), "joint orientation")
    world_p = _rotate(ray_q[:, :, None, :], joints[..., :3]) + ray[:, :, None, :3]
    world_q = _quat_mul(ray_q[:, :, None, :], joint_q)
    position, orientation, radius, flags = untracked_hands(n)
    position[:, :, 1:] = np.where(present[..., None, None], world_p, np.nan)
    orientation[:, :, 1:] = np.where(present[..., None, None], world_q, np.nan)
    radius[:, :, 1:] = np.where(present[..., None], joints[..., 7], 0.0)
    flags[:, :, 1:] = np.where(present[..., None], ALL_VALID, 0)
    derive_palm(position, orientation, radius, flags)
    return RawHands(t_ns=t_ns, position=position, orientation=orientation, radius=radius,
                    flags=flags, where=Locator("frame"))


IMPORTER = Importer(
    name="webxr-iwer",
    description="WebXR capture, IWER ActionRecorder layout (JSON or JS module): head, hands",
    provides=frozenset({"hands", "head"}),
    suffixes=(".json", ".js", ".mjs"),
    sniff=sniff,
    read=read,
)
