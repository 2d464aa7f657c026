"""Guidance: recorded hands → joint targets (the paper's decomposition) → safe commands.

Entry point of the stage: :func:`guide_session` (``hgcli guide``). Modules, one step each:

- ``config``        ``GuideConfig``, the ``[guide]`` section (validated).
- ``zones``         convex hull per link, inflated, as half-spaces in its segment frame;
                    the most distal link wins where zones overlap.
- ``filters``       One Euro filter, dead band, glitch test (numba kernels).
- ``engagement``    gating, touch/pinch with hysteresis, first frame makes no motion,
                    the two-hands rule.
- ``decomposition`` the paper's algorithm: displacement → rotations down the chain.
- ``solver``        ``GuidanceSolver``: the per-frame solver (one compiled kernel).
- ``speed``         link-point speeds: the Cartesian bound and its verification.
- ``trajectory``    ``CommandGenerator``: ruckig at the controller rate + speed limit.
- ``watchdog``      ``Watchdog``: no valid engaged hand too long → controlled stop.
- ``offline``       ``run_offline``: solver + generator + watchdog over a whole recording.
- ``safety``        the final check of every command against every limit.
- ``fidelity``      grasped point vs ground truth.
- ``pipeline``      ``guide_session``.

Interface for guidance beyond the paper (issue 7: ``ee_drag``, ``scaling``, ``collision``,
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

Issue 7 adds its settings to ``GuideConfig`` as new fields with defaults (for example a
nested ``ee: EeDragConfig`` table, ``[guide.ee]``), never changing existing ones.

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
