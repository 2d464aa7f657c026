"""Gesture scripts: what the person does, and when (built-in scenarios and TOML scripts).

A script is a list of gestures plus scripted faults. Each gesture has phases: reach from
the resting hand to the grasp (``reach_s``), keep still on it (``dwell_s``: the first
frames after engaging move nothing), move (``move_s``), keep still again (``dwell_s``),
leave (``leave_s``). The contact interval runs from the end of the reach to the start of
the leave. Kinds:

- ``push``: the hand grasps ``link`` and the robot turns ``joint`` by ``delta_deg`` (m for
  a prismatic joint), minimum-jerk; the hand rides on the moving link surface, so the hand
  path is a point path of the link;
- ``drag``: the hand grasps the last link (the flange) and drags it along ``path_m``,
  offsets (m, world) of the grasped point from where it was grasped; the robot follows by
  inverse kinematics with the tool's orientation kept;
- ``hold``: the hand grasps ``link`` and keeps it still for ``move_s``.

The TOML format (``--script FILE``) is documented in docs/simulate.md::

    duration_s = 20.0          # s
    hands = 1                  # 1 or 2
    joints_deg = [0, -90, 90, 0, 0, 0]   # optional joint state at seed time
    random_faults = true       # random dropouts and glitches at the configured rates

    [[gesture]]
    kind = "push"              # push | drag | hold
    hand = "right"             # left | right
    start_s = 1.0              # s, when the reach begins
    link = "link_1"
    joint = "joint_a1"
    delta_deg = 20.0
    move_s = 3.0               # optional: reach_s, dwell_s, leave_s too
    let_go = 1.0               # optional: < 1 lets go after that share of the move

    [[dropout]]                # the hand is not tracked
    hand = "right"
    start_s = 3.0
    duration_s = 0.5

    [[glitch]]                 # one frame where the hand jumps
    hand = "right"
    t_s = 4.0
    offset_m = [0.2, 0.0, 0.0]
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hgcli.arrays import F64
from hgcli.errors import SimulationError
from hgcli.robot import RobotModel
from hgcli.session.model import LEFT, RIGHT
from hgcli.sim.config import SimulateConfig

GestureKind = Literal["push", "drag", "hold"]
KR5_HOME_DEG = (0.0, -90.0, 90.0, 0.0, 0.0, 0.0)  # KUKA's usual home: A2 -90°, A3 +90°
HAND_NAMES = {"left": LEFT, "right": RIGHT}


@dataclass(frozen=True)
class Gesture:
    """One thing a hand does (times in s, angles in deg, offsets in m)."""

    kind: GestureKind
    hand: int
    start_s: float
    link: str = ""
    joint: str = ""
    delta_deg: float = 0.0
    path_m: tuple[tuple[float, float, float], ...] = ()
    move_s: float = 3.0
    reach_s: float = 1.0
    dwell_s: float = 0.4
    leave_s: float = 1.0
    let_go: float = 1.0      # share of the move after which the hand lets go (< 1: moving)

    @property
    def contact_s(self) -> float:
        return self.start_s + self.reach_s

    @property
    def move0_s(self) -> float:
        return self.contact_s + self.dwell_s

    @property
    def move1_s(self) -> float:
        return self.move0_s + self.move_s

    @property
    def release_s(self) -> float:
        if self.let_go < 1.0:    # lets go while the link moves: no dwell after
            return self.move0_s + self.let_go * self.move_s
        return self.move1_s + self.dwell_s

    @property
    def end_s(self) -> float:
        return self.release_s + self.leave_s


@dataclass(frozen=True)
class ScriptedDropout:
    """The hand is not tracked from ``start_s`` for ``duration_s`` seconds."""

    hand: int
    start_s: float
    duration_s: float


@dataclass(frozen=True)
class ScriptedGlitch:
    """At ``t_s`` the tracked hand jumps by ``offset_m`` (m, world) for one frame."""

    hand: int
    t_s: float
    offset_m: tuple[float, float, float]


@dataclass(frozen=True)
class Script:
    """A whole recording: gestures, faults and the settings they need."""

    name: str
    duration_s: float
    hands: int
    gestures: tuple[Gesture, ...]
    joints_deg: tuple[float, ...] = ()
    dropouts: tuple[ScriptedDropout, ...] = ()
    glitches: tuple[ScriptedGlitch, ...] = ()
    random_faults: bool = True
    fault_scale: float = 1.0
    extra: dict[str, Any] = field(default_factory=dict)


def seed_joints(cfg: SimulateConfig, robot: RobotModel) -> F64:
    """The joint state at seed time (rad / m): ``cfg.joints_deg``, the script's, or home."""
    given: tuple[float, ...] = cfg.joints_deg
    if not given and cfg.script:
        given = _read_script_file(Path(cfg.script)).get("joints_deg", ())
    if given:
        q = np.asarray(given, float)
        q = robot.check_joints(q, what="--joints-deg")
        out: F64 = np.where(robot.is_prismatic, q, np.radians(q))
        return out
    if robot.dof == 6:
        return np.clip(np.radians(KR5_HOME_DEG), robot.lower, robot.upper)
    return np.clip(np.zeros(robot.dof), robot.lower, robot.upper)


# ---- built-in scenarios ----------------------------------------------------------------
def _chain_link(robot: RobotModel, joint_index: int) -> str:
    """The first link with geometry that joint ``joint_index`` (0-based) moves."""
    seg = joint_index + 1
    for name in robot.link_names:
        if robot.link_segment[name] == seg and (robot.visuals.get(name)
                                                or robot.collisions.get(name)):
            return name
    for name in robot.link_names:
        if robot.link_segment[name] >= seg and robot.visuals.get(name):
            return name
    raise SimulationError(f"robot {robot.name!r}: joint {robot.joint_names[joint_index]} "
                          "moves no link with geometry")


def last_link(robot: RobotModel) -> str:
    """The outermost link with geometry (the flange link the hand drags)."""
    with_geom = [n for n in robot.link_names if robot.visuals.get(n) or robot.collisions.get(n)]
    return with_geom[-1]


def _push(hand: int, start: float, robot: RobotModel, j: int, delta: float, *,
          move_s: float = 3.0, reach_s: float = 1.0, dwell_s: float = 0.4,
          leave_s: float = 1.0, let_go: float = 1.0) -> Gesture:
    return Gesture("push", hand, start, _chain_link(robot, j), robot.joint_names[j], delta,
                   move_s=move_s, reach_s=reach_s, dwell_s=dwell_s, leave_s=leave_s,
                   let_go=let_go)


# Real hands (a Quest 3 capture of a seated user, 89 Hz) move at a median 0.1–0.35 m/s
# with peaks to about 1 m/s, and let go while still moving. A minimum-jerk push peaks at
# 1.875 times its mean speed; these pushes (joint, degrees, seconds) span that range on
# the KR 5's forearm and first axis.
FAST_PUSHES = ((2, -40.0, 1.6), (2, 40.0, 1.0), (2, -40.0, 0.7), (2, 35.0, 0.38),
               (0, 30.0, 0.6))
# Pushes let go of at 50–70 % of the move, with a quick pull away (0.3–0.4 s).
MOVING_RELEASES = ((2, -40.0, 1.2, 0.5, 0.35), (2, 40.0, 0.8, 0.6, 0.3),
                   (0, -30.0, 0.7, 0.5, 0.4), (2, -35.0, 0.6, 0.7, 0.3))


def builtin_script(name: str, cfg: SimulateConfig, robot: RobotModel) -> Script:
    """One of the built-in scenarios (hgcli.sim.config.SCENARIOS) for ``robot``."""
    n = robot.dof
    j3 = min(2, n - 1)
    flange = last_link(robot)
    g: tuple[Gesture, ...]
    if name == "push-a1":
        g = (_push(RIGHT, 1.0, robot, 0, 20.0), _push(RIGHT, 9.0, robot, 0, -20.0))
        return Script(name, 16.0, 1, g)
    if name == "push-a3-forearm":
        g = (_push(RIGHT, 1.0, robot, j3, -25.0), _push(RIGHT, 9.0, robot, j3, 25.0))
        return Script(name, 16.0, 1, g)
    if name == "drag-tool":
        g = (Gesture("drag", RIGHT, 1.0, flange, path_m=((0.0, 0.0, 0.0), (0.15, 0.0, 0.0),
                                                         (0.15, 0.15, 0.0),
                                                         (0.15, 0.15, -0.1)), move_s=5.0),
             Gesture("drag", RIGHT, 10.0, flange, path_m=((0.0, 0.0, 0.0),
                                                          (-0.15, -0.15, 0.1)), move_s=4.0))
        return Script(name, 18.0, 1, g)
    if name == "two-hands":
        g = (_push(LEFT, 1.0, robot, 0, 15.0),
             _push(RIGHT, 7.0, robot, j3, -20.0),
             Gesture("hold", LEFT, 13.0, _chain_link(robot, 1), move_s=4.6),
             _push(RIGHT, 13.3, robot, j3, 20.0, reach_s=1.1, move_s=3.0))
        return Script(name, 22.0, 2, g)
    if name == "dropouts":
        base = builtin_script("push-a1", cfg, robot)
        drops = (ScriptedDropout(RIGHT, 3.5, 0.1), ScriptedDropout(RIGHT, 11.5, 1.0),
                 ScriptedDropout(RIGHT, 7.5, 0.5))
        glitches = (ScriptedGlitch(RIGHT, 4.5, (0.25, 0.0, 0.05)),
                    ScriptedGlitch(RIGHT, 12.8, (0.0, -0.3, 0.0)))
        return replace(base, name=name, dropouts=drops, glitches=glitches)
    if name == "fast-push":
        g = tuple(_push(RIGHT, 1.0 + 4.0 * i, robot, min(j, n - 1), d, move_s=m)
                  for i, (j, d, m) in enumerate(FAST_PUSHES))
        return Script(name, 4.0 * len(g) + 2.0, 1, g)
    if name == "release-while-moving":
        g = tuple(_push(RIGHT, 1.0 + 4.0 * i, robot, min(j, n - 1), d, move_s=m, let_go=f,
                        leave_s=leave)
                  for i, (j, d, m, f, leave) in enumerate(MOVING_RELEASES))
        return Script(name, 4.0 * len(g) + 2.0, 1, g)
    if name == "stress":
        return _stress(cfg, robot)
    raise SimulationError(f"no built-in scenario {name!r}")


def _stress(cfg: SimulateConfig, robot: RobotModel) -> Script:
    """Gestures back to back for the whole duration: random hands, links and amounts,
    with three times the configured fault rates."""
    duration = cfg.duration_s or 60.0
    rng = np.random.default_rng([cfg.seed_rng, 7])
    q = seed_joints(cfg, robot)
    lo = robot.lower + np.radians(5.0)
    hi = robot.upper - np.radians(5.0)
    if robot.dof == 6:
        # Keep the KR 5-like arm upright and clear of the floor and the table.
        lo[1:3] = np.maximum(lo[1:3], np.radians([-120.0, 50.0]))
        hi[1:3] = np.minimum(hi[1:3], np.radians([-60.0, 130.0]))
        lo[0], hi[0] = max(lo[0], np.radians(-60.0)), min(hi[0], np.radians(60.0))
    gestures: list[Gesture] = []
    t = 1.0
    flange = last_link(robot)
    joints = list(range(min(3, robot.dof)))
    while True:
        hand = int(rng.integers(0, 2))
        move = float(rng.uniform(1.5, 3.5))
        if rng.random() < 0.12:
            step = rng.uniform(-0.12, 0.12, 3)
            end = (float(step[0]), float(step[1]), float(step[2]))
            g = Gesture("drag", hand, t, flange, path_m=((0.0, 0.0, 0.0), end),
                        move_s=move, reach_s=0.8, dwell_s=0.3, leave_s=0.8)
        else:
            j = int(rng.choice(joints))
            amount = float(rng.uniform(8.0, 25.0)) * (1 if rng.random() < 0.5 else -1)
            target = q[j] + np.radians(amount)
            if not lo[j] <= target <= hi[j]:
                amount = -amount
                target = q[j] + np.radians(amount)
            if not lo[j] <= target <= hi[j]:
                amount = 0.0
                target = q[j]
            q[j] = target
            g = _push(hand, t, robot, j, amount, move_s=move, reach_s=0.8, dwell_s=0.3,
                      leave_s=0.8)
        if g.end_s > duration - 0.5:
            break
        gestures.append(g)
        t = g.end_s + float(rng.uniform(0.3, 1.5))
    return Script("stress", duration, 2, tuple(gestures), fault_scale=3.0,
                  extra={"lenient": True})


# ---- TOML scripts ----------------------------------------------------------------------
def _read_script_file(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SimulationError(f"script {path} not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SimulationError(f"script {path} is not valid TOML: {err}") from None


def _hand(value: Any, where: str) -> int:
    if value not in HAND_NAMES:
        raise SimulationError(f"{where}: hand must be 'left' or 'right', got {value!r}")
    return HAND_NAMES[value]


def _number(d: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise SimulationError(f"{where}: {key!r} is missing")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise SimulationError(f"{where}: {key!r} must be a finite number, got {v!r}")
    return float(v)


def _vector(value: Any, where: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        raise SimulationError(f"{where}: expected [x, y, z] in metres, got {value!r}") from None
    return (x, y, z)


_GESTURE_KEYS = {"kind", "hand", "start_s", "link", "joint", "delta_deg", "path_m", "move_s",
                 "reach_s", "dwell_s", "leave_s", "let_go"}


def parse_script(doc: dict[str, Any], robot: RobotModel, where: str) -> Script:
    """A Script from a parsed TOML document, every key checked."""
    known = {"duration_s", "hands", "joints_deg", "random_faults", "gesture", "dropout",
             "glitch", "name"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise SimulationError(f"{where}: unknown key {unknown[0]!r} "
                              f"(known: {', '.join(sorted(known))})")
    gestures = []
    for i, g in enumerate(doc.get("gesture", [])):
        w = f"{where} [[gesture]] {i + 1}"
        bad = sorted(set(g) - _GESTURE_KEYS)
        if bad:
            raise SimulationError(f"{w}: unknown key {bad[0]!r}")
        kind = g.get("kind", "push")
        if kind not in ("push", "drag", "hold"):
            raise SimulationError(f"{w}: kind must be push, drag or hold, got {kind!r}")
        link = str(g.get("link", last_link(robot) if kind == "drag" else ""))
        if link not in robot.link_segment:
            raise SimulationError(f"{w}: robot {robot.name!r} has no link {link!r}")
        joint = str(g.get("joint", ""))
        if kind == "push" and joint not in robot.joint_names:
            raise SimulationError(f"{w}: robot {robot.name!r} has no joint {joint!r} "
                                  f"(joints: {', '.join(robot.joint_names)})")
        if kind == "push" and robot.joint_names.index(joint) >= robot.link_segment[link]:
            raise SimulationError(f"{w}: joint {joint} does not move link {link}")
        path = tuple(_vector(p, w) for p in g.get("path_m", ()))
        if kind == "drag" and len(path) < 2:
            raise SimulationError(f"{w}: a drag needs path_m with at least two [x, y, z] "
                                  "points")
        gestures.append(Gesture(
            kind=kind, hand=_hand(g.get("hand", "right"), w),
            start_s=_number(g, "start_s", w), link=link, joint=joint,
            delta_deg=_number(g, "delta_deg", w, 0.0),
            path_m=path,
            move_s=_number(g, "move_s", w, 3.0), reach_s=_number(g, "reach_s", w, 1.0),
            dwell_s=_number(g, "dwell_s", w, 0.4), leave_s=_number(g, "leave_s", w, 1.0),
            let_go=_number(g, "let_go", w, 1.0)))
        if not 0.0 < gestures[-1].let_go <= 1.0:
            raise SimulationError(f"{w}: let_go must be in (0, 1] (the share of the move "
                                  f"after which the hand lets go), got {gestures[-1].let_go}")
    drops = tuple(ScriptedDropout(_hand(d.get("hand", "right"), f"{where} [[dropout]]"),
                                  _number(d, "start_s", f"{where} [[dropout]]"),
                                  _number(d, "duration_s", f"{where} [[dropout]]"))
                  for d in doc.get("dropout", []))
    glitches = tuple(ScriptedGlitch(_hand(d.get("hand", "right"), f"{where} [[glitch]]"),
                                    _number(d, "t_s", f"{where} [[glitch]]"),
                                    _vector(d.get("offset_m", (0.2, 0.0, 0.0)),
                                            f"{where} [[glitch]]"))
                     for d in doc.get("glitch", []))
    end = max([g.end_s for g in gestures] + [0.0])
    hands = int(doc.get("hands", 2 if any(g.hand == LEFT for g in gestures) else 1))
    if hands not in (1, 2):
        raise SimulationError(f"{where}: hands must be 1 or 2")
    if hands == 1 and any(g.hand == LEFT for g in gestures):
        raise SimulationError(f"{where}: hands = 1 tracks only the right hand, but a gesture "
                              "uses the left")
    return Script(name=str(doc.get("name", Path(where).stem)),
                  duration_s=_number(doc, "duration_s", where, end + 1.0), hands=hands,
                  gestures=tuple(gestures),
                  joints_deg=tuple(float(v) for v in doc.get("joints_deg", ())),
                  dropouts=drops, glitches=glitches,
                  random_faults=bool(doc.get("random_faults", True)))


def load_script(cfg: SimulateConfig, robot: RobotModel) -> Script:
    """The script ``cfg`` asks for (``--script`` file, else the built-in scenario), with
    ``cfg.duration_s`` and ``cfg.hands`` applied."""
    if cfg.script:
        path = Path(cfg.script)
        script = parse_script(_read_script_file(path), robot, str(path))
    else:
        script = builtin_script(cfg.scenario, cfg, robot)
    if cfg.duration_s > 0:
        script = replace(script, duration_s=cfg.duration_s)
    if cfg.hands:
        if cfg.hands == 1 and any(g.hand == LEFT for g in script.gestures):
            raise SimulationError(f"scenario {script.name!r} uses both hands",
                                  hint="drop --hands 1")
        script = replace(script, hands=cfg.hands)
    for g in script.gestures:
        if g.end_s > script.duration_s:
            raise SimulationError(f"scenario {script.name!r}: a gesture ends at "
                                  f"{g.end_s:.1f} s, after the recording ({script.duration_s} s)",
                                  hint="raise --duration-s")
    return script
