"""``hgcli live OUT``: the headset page drives the real-time guidance, recorded as a session.

The steps: load the starting session once (robot, joint state, spatial mesh, registration:
the same setup and gates as ``hgcli guide``, a failed registration is refused), build the
hologram, serve the page, run :func:`hgcli.guidance.realtime.run_realtime` on what was
loaded, with the page as its frame feed (and the page's WebSocket as the command
display), then write OUT as a normal session:
the hands and head the page sent (exactly the frames the guidance saw), the spatial mesh
(the one WebXR mesh detection sent, else the starting session's), the last seed the user
placed, the registration it ran under and the trajectory commanded.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import GuidanceError
from hgcli.robot.model import F64, RobotModel

if TYPE_CHECKING:
    import ssl

    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.realtime import RealtimeOptions, RealtimeResult
    from hgcli.live.web.server import LiveRecording, PageServer


@dataclass(frozen=True)
class LiveResult:
    """The session written, the real-time report (with the page's counters under
    ``stream``) and the URL the page was served on."""

    session: Path
    report: dict[str, Any]
    url: str


def mesh_from_page(meshes: list[Any]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """WebXR detected meshes (``vertices`` flat xyz in the mesh's space, ``indices`` flat
    triangles, ``pose`` the mesh space's column-major 4×4 in ``local-floor``) merged into
    one world mesh (REP-103)."""
    from hgcli.live.web.hologram import xr2world

    verts: list[NDArray[np.float64]] = []
    faces: list[NDArray[np.int64]] = []
    count = 0
    for mesh in meshes:
        v = np.asarray(mesh["vertices"], np.float64).reshape(-1, 3)
        f = np.asarray(mesh["indices"], np.int64).reshape(-1, 3)
        pose = np.asarray(mesh["pose"], np.float64).reshape(4, 4).T
        if (not np.all(np.isfinite(v)) or not np.all(np.isfinite(pose)) or len(f) == 0
                or f.min() < 0 or f.max() >= len(v)):
            raise ValueError("a detected mesh is not finite or its indices are out of range")
        m2w = xr2world() @ pose
        verts.append(v @ m2w[:3, :3].T + m2w[:3, 3])
        faces.append(f + count)
        count += len(v)
    if not verts:
        raise ValueError("no mesh")
    return np.concatenate(verts), np.concatenate(faces)


def seed_from_page(base2xr: Any) -> F64:
    """The hologram's base pose the page sent (row-major 4×4 in ``local-floor``) in world."""
    from hgcli.frames import check_transform
    from hgcli.live.web.hologram import xr2world

    m = np.asarray(base2xr, np.float64).reshape(4, 4)
    return check_transform(xr2world() @ m, "the seed")


def run_live(out: Path | str, start: Path | str, cfg: GuideConfig, opts: RealtimeOptions,
             *, base2world: F64 | None = None, robot: RobotModel | None = None,
             host: str = "127.0.0.1", port: int = 0, ssl_context: ssl.SSLContext | None = None,
             on_ready: Callable[[str], None] | None = None,
             on_server: Callable[[PageServer], None] | None = None) -> LiveResult:
    """Serve the page, guide from it until the stream ends (Ctrl-C, ``opts.duration_s``,
    or the server's :meth:`~PageServer.end`), and write the session OUT.

    ``on_ready`` gets the page's URL once it is served and the guidance is warm;
    ``on_server`` the server itself (tests end it, read its counters)."""
    from hgcli.guidance.realtime import run_realtime
    from hgcli.guidance.setup import load_inputs
    from hgcli.live.web.hologram import robot_glb, robot_info
    from hgcli.live.web.server import PageAssets, PageServer
    from hgcli.session.artifacts import REGISTRATION

    out_dir = Path(out)
    src = Path(start)
    if out_dir.resolve() == src.resolve():
        raise GuidanceError(f"{out_dir}: the live session must go to a new folder, not the "
                            "starting session", hint="pass another OUT")
    if out_dir.exists() and any(out_dir.iterdir()):
        raise GuidanceError(f"{out_dir}: exists and is not empty",
                            hint="pass a new folder for the live session")
    # the drivers' one setup and gates, before the page is served; the guidance takes it
    # as loaded (in memory, as the real-time loop needs)
    inputs = load_inputs(src, cfg, base2world=base2world, robot=robot, need_hands=False,
                         mmap=False)
    session, model, q0, b2w = inputs.session, inputs.model, inputs.q0, inputs.base2world
    zones = inputs.solver.zones
    info = robot_info(model, zones, b2w)
    info["q"] = q0.tolist()

    def register(seed: F64) -> dict[str, Any]:
        return _register(server.recording, session.mesh, model, q0, seed)

    server = PageServer(PageAssets(robot_glb(model, zones), info), host=host, port=port,
                        ssl_context=ssl_context, max_rate_hz=opts.max_rate_hz,
                        mesh_to_world=mesh_from_page, seed_to_world=seed_from_page,
                        on_register=register)
    if on_server is not None:
        on_server(server)
    try:
        live_opts = replace(opts, source=f"page {server.url}")
        result = run_realtime(src, cfg, live_opts, inputs=inputs,
                              on_ready=(lambda _line: on_ready(server.url))
                              if on_ready is not None else None,
                              feed=server, on_command=server.on_command)
    finally:
        server.close()
    _write_session(out_dir, session, server.recording, result)
    if base2world is None:
        shutil.copyfile(src / REGISTRATION, out_dir / REGISTRATION)
    from hgcli.session.artifacts import save_trajectory

    save_trajectory(out_dir, result.trajectory)
    return LiveResult(out_dir, result.report, server.url)


def _register(rec: LiveRecording, start_mesh: Any, model: RobotModel, q0: F64,
              seed: F64) -> dict[str, Any]:
    """The page's register control: seeded registration against the session's spatial
    mesh (the detected one once the page sent it); the reply snaps the hologram."""
    from hgcli.config import load_section
    from hgcli.live.web.hologram import xr2world
    from hgcli.registration.config import RegisterConfig
    from hgcli.registration.pipeline import register_scan
    from hgcli.session.model import SpatialMesh

    mesh = start_mesh
    if rec.meshes:
        vertices, faces = rec.meshes[-1]
        mesh = SpatialMesh(vertices, faces)
    reg = register_scan(mesh, model, q0, seed, load_section(RegisterConfig, None, "register"))
    base2xr = np.linalg.inv(xr2world()) @ reg.robot_base2world
    return {"verdict": "ok" if reg.success else "failed",
            "confidence": float(reg.verdict.get("confidence", 0.0)),
            "reasons": [str(r) for r in reg.verdict.get("reasons", [])],
            "base2xr": base2xr.reshape(-1).tolist() if reg.success else None}


def _write_session(out: Path, start: Any, rec: LiveRecording, result: RealtimeResult) -> None:
    from hgcli import __version__
    from hgcli.session.model import HandTrack, HeadTrack, Session, SpatialMesh
    from hgcli.session.store import save_session

    frames = rec.frames
    if not frames:
        raise GuidanceError("the page sent no hand frame, so there is no session to write",
                            hint="open the URL on the headset and enter XR")
    t = np.array([f.t_ns for f in frames], np.int64)
    hands = HandTrack(t_ns=t, position=np.stack([f.position for f in frames]),
                      orientation=np.stack([f.orientation for f in frames]),
                      radius=np.stack([f.radius for f in frames]).astype(np.float32),
                      flags=np.stack([f.flags for f in frames]))
    head = np.stack([f.head for f in frames]).astype(np.float32)
    mesh = start.mesh
    warnings = list(start.manifest.warnings)
    if rec.meshes:
        vertices, faces = rec.meshes[-1]
        mesh = SpatialMesh(vertices, faces)
    else:
        warnings.append("no mesh came from the page's mesh detection: the spatial mesh is "
                        "the starting session's")
    rate = float((len(t) - 1) / ((t[-1] - t[0]) * 1e-9)) if len(t) > 1 and t[-1] > t[0] else 0.0
    man = replace(start.manifest, name=out.name, created_by="hgcli live",
                  hgcli_version=__version__, hand_rate_hz=rate, head_rate_hz=rate,
                  seed_base2world=rec.seeds[-1] if rec.seeds else start.manifest.seed_base2world,
                  sources=(), warnings=tuple(warnings))
    save_session(Session(man, mesh, hands, HeadTrack(t, head[:, :3].copy(),
                                                     head[:, 3:].copy())), out,
                 overwrite=out.exists())
