"""Guidance: recorded hands → joint targets (the paper's decomposition) → safe commands.

Entry point of the stage: :func:`guide_session` (``hgcli guide``). The modules, in four
layers, each importing only its own layer and those below (tests/test_imports.py checks
it; docs/guidance-map.md is the map):

- **vocabulary**: ``config`` (every ``[guide*]`` section, validated), ``types`` (status
  codes, event kinds, hook protocols, frame results), ``kinematics`` (compiled chain FK),
  ``_jit``.
- **the paper's steps**: ``filters`` (One Euro, dead band, glitch test), ``engagement``
  (gating, touch/pinch, the two-hands rule), ``zones`` (inflated link hulls),
  ``decomposition`` (displacement → rotations down the chain), ``speed`` (link-point
  speeds), ``stop`` (verified brakes), ``scaling`` (online gain), ``watchdog``.
- **features**: ``solver`` (``GuidanceSolver``, one compiled kernel per block),
  ``trajectory`` (``CommandGenerator``: ruckig + the Cartesian limit), ``safety`` (the
  final check of every command), ``collision`` (+ ``collision_scene``,
  ``collision_scaler``, ``collision_kernels``), ``ee_drag`` +
  ``ee_kernels``, ``hooks`` (builds the hooks a config asks for).
- **drivers**: ``setup`` (``load_inputs``: the one setup and its gates, for every
  driver), ``offline`` + ``pipeline`` + ``fidelity`` + ``report`` (``guide``),
  ``realtime`` (``guide --realtime``, built from ``realtime_loop``, ``realtime_sources``
  (the frame-source seam), ``realtime_clock`` (the cycle-clock seam), ``realtime_report``)
  and ``stream`` (live hand lines).

Interface for guidance beyond the paper (``ee_drag``, ``scaling``, ``collision``,
``realtime``, ``stream``)::

    solver = GuidanceSolver(robot, base2world, cfg, q0, gain=provider, ee=hook)
    result = solver.step(t_ns, position, flags, orientation)    # one hand frame
    #   position (2, 26, 3) world float32, flags (2, 26) uint8, orientation (2, 26, 4)|None
    #   -> FrameResult(t_ns, target_q (n,), engaged_link (2,) zone index or -1,
    #                  status ST_*, grasp_local (2, 3), events tuple[Event])
    batch = solver.run(t_ns, position, flags, orientation)     # a block: (F, ...) arrays
    solver.reset(q)                  # after a watchdog stop: q, hands released, filters reset
    solver.zones                     # ZoneSet; zone k is link solver.zones.link_names[k]
    solver.tool_zone                 # zone index of the tool (the tip's segment), or -1

    gen = CommandGenerator(robot, cfg, q0, solver.zones)
    q, dq, ddq = gen.update(target_q, speed_scale=1.0)          # one controller cycle
    #   or in pieces: gen.set_target(q), gen.set_speed_scale(s), gen.brake(), gen.step()
    #   gen.moving, gen.braking, gen.dt, gen.replans, gen.braking_time_bound()

    dog = Watchdog(cfg.watchdog_s); dog.feed(t_ns, status); dog.expired(now_ns) -> bool

    res = run_offline(robot, base2world, cfg, hands, q0, gain=provider, ee=hook,
                      speed_scaler=scaler)                      # a whole session, fast

Hooks:

- **End-effector drag** (``ee``: an ``EeHook``, ``(EeRequest) -> (q_new (n,), events)``).
  With ``cfg.mode == "ee"`` every engaged hand's motion, with ``"auto"`` the motion of a
  hand on ``solver.tool_zone``, goes to the hook instead of the decomposition: the kernel
  stops at that frame after gating, filtering and engagement, the hook returns the new
  joint values (clamped to the limits), and the kernel resumes. The frame a hand engages
  still makes no motion; a joint-mode motion of the other hand in that frame is skipped.
- **Gain** (``gain``: a ``GainProvider``, ``(t_ns (N,), position (N, 2, 26, 3), flags
  (N, 2, 26)) -> gain (N,)``), called once per block (once per frame by ``step``);
  without it the gain is ``cfg.gain``. The gain in force is recorded per command.
- **Speed scaling** (``speed_scaler``: ``(t_ns, q, dq, ddq, target) -> factor in [0, 1]``)
  called once per controller cycle; it multiplies the velocity limits (0 brakes to rest)
  before the command generator plans, so collision slow-downs respect every other limit
  too.

A feature adds its settings to ``GuideConfig`` (in ``config``) as new fields with
defaults (for example a nested ``ee: EeDragConfig`` table, ``[guide.ee]``), never changing
existing ones.

Importing this package is light: numba, ruckig and trimesh load with the modules that
need them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hgcli.guidance.config import GuideConfig

if TYPE_CHECKING:
    from hgcli.guidance.pipeline import guide_session

__all__ = ["GuideConfig", "guide_session"]


def __getattr__(name: str) -> Any:
    if name == "guide_session":
        from hgcli.guidance.pipeline import guide_session

        return guide_session
    raise AttributeError(name)
