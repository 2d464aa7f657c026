"""The headset page in a real browser: Debian's headless chromium with IWER in place of a
headset, replaying a capture through `hgcli live`, with a room for mesh detection."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hgcli.frames import axes_to_rep103
from hgcli.guidance import guide_session
from hgcli.guidance.safety import check_commands
from hgcli.guidance.zones import build_zones
from hgcli.session.artifacts import load_trajectory
from hgcli.session.formats import webxr
from hgcli.session.formats.base import ReadOptions
from hgcli.session.store import load_session

from .captures import KR5, capture, start_session, write_capture
from .harness import CFG, LiveRun, drive_page, room_scene

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    tmp = tmp_path_factory.mktemp("page")
    start, t, right = start_session(tmp / "start")
    cap = capture(t, right)
    room = trimesh.creation.box(extents=[4.0, 3.0, 5.0])
    room.apply_translation([0.0, 1.5, 0.0])
    scene = room_scene(np.asarray(room.vertices), np.asarray(room.faces), [0.4, 0.0, -1.2],
                       0.5)
    run = LiveRun(tmp / "out", start)
    page = drive_page(run.url, cap, tmp, room=scene, screenshot=tmp / "page.png")
    result = run.finish()
    return cap, page, result, room, tmp


def test_every_frame_sent_is_received_and_equals_the_webxr_importers_reading(live_run) -> None:  # type: ignore[no-untyped-def]
    cap, page, result, _, tmp = live_run
    n = len(cap["frames"])
    stream = result.report["stream"]
    assert page["status"]["framesSent"] == n
    assert stream["frames"] == n and stream["dropped"] == 0, stream
    assert result.report["frames"] == n            # the guidance took every one
    # An independent reading of the same capture: the WebXR importer (float64, its own
    # composition of target ray and joint), mapped to world as ingest does.
    rec = webxr.read(write_capture(tmp / "cap.json", cap), ReadOptions())
    want = rec.hands.position[:, 1] @ axes_to_rep103("yup_rh").T
    got = load_session(result.session).hands.position[:, 1]
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 2e-4        # float32 in IWER and on the wire


def test_commands_are_within_limits_and_the_hologram_shows_them(live_run) -> None:  # type: ignore[no-untyped-def]
    _, page, result, _, _ = live_run
    st = page["status"]
    assert result.report["safety"]["position_violations"] == 0
    traj = load_trajectory(result.session)
    zones = build_zones(KR5, CFG.zone_margin_m)
    safety = check_commands(KR5, zones, CFG, traj.position.copy(), traj.velocity,
                            traj.acceleration)
    assert sum(v for k, v in safety.to_dict().items() if k.endswith("violations")) == 0
    assert np.all(np.array(st["qMin"]) >= KR5.lower - 1e-9)
    assert np.all(np.array(st["qMax"]) <= KR5.upper + 1e-9)
    # The hand pushed the tool: the robot moved, and the page's hologram is posed at the
    # last command, which is where the trajectory came to rest.
    assert np.abs(traj.position[-1] - traj.position[0]).max() > 0.05
    assert np.allclose(page["angles"], st["lastCommand"]["q"], atol=1e-9)
    assert np.allclose(st["lastCommand"]["q"], traj.position[-1], atol=1e-6)
    assert st["commands"] >= len(traj.frame_t_ns)


def test_commands_come_through_the_worker_and_pose_from_shared_memory(live_run) -> None:  # type: ignore[no-untyped-def]
    _, page, result, _, _ = live_run
    st = page["status"]
    # hgcli's headers make the page cross-origin isolated, so the worker can share the
    # newest command with the XR frame loop (else every command would wait for a task on
    # the page's busy main thread); the frames go out from the XR frame itself
    assert st["link"] == "frames: main thread, commands: worker" and st["isolated"] is True
    assert result.report["stream"]["connections"] == 2
    assert result.report["stream"]["refused_messages"] == 0
    posed = [r for r in st["stages"] if r["posed"] is not None]
    assert len(posed) > 0.5 * len(st["stages"]) > 0
    # each frame was sent (ws.send returned after it was handed over: the same thread),
    # its command came in after it was sent, and the hologram was posed after that (the
    # worker's clock moved onto the page's by their time origins: to within 20 µs). Not
    # "came in after ws.send returned": on a busy machine the page's thread can be held
    # past the moment its frame left, longer than the round trip takes.
    bad = [r for r in posed if not (r["sent"] <= r["linkSent"]
                                    and r["sent"] < r["received"] <= r["posed"] + 0.02)]
    assert not bad, str(bad[:5])
    assert st["commands"] >= len(st["stages"])


def test_offline_guide_on_the_recorded_session_gives_the_live_joint_targets(live_run) -> None:  # type: ignore[no-untyped-def]
    _, _, result, _, _ = live_run
    live = load_trajectory(result.session)
    assert not [e for e in live.events if e.kind == "watchdog_stop"
                and e.t_ns < live.frame_t_ns[-1]], "a stall stopped the live run"
    offline = guide_session(result.session, CFG)
    assert not CFG.collision.enabled
    assert offline.frame_target.shape == live.frame_target.shape
    # Exactly alike up to the first re-anchoring or stop of either run: the lead bound
    # pulls a target back toward the command of that moment, which live is the wall
    # clock's, and a stop resets the solver at a cycle the wall clock picks.
    cut = min((e.t_ns for e in (*live.events, *offline.events)
               if e.kind in ("reanchor", "release_stop", "watchdog_stop")), default=2**62)
    m = int(np.count_nonzero(live.frame_t_ns < cut))
    assert np.ptp(live.frame_target[:m], axis=0).max() > np.radians(2.0)   # it moved
    assert np.abs(offline.frame_target[:m] - live.frame_target[:m]).max() < 1e-9


def test_the_room_from_mesh_detection_becomes_the_sessions_spatial_mesh(live_run) -> None:  # type: ignore[no-untyped-def]
    _, page, result, room, _ = live_run
    assert page["status"]["meshesSent"] >= 1
    yaw = 0.5
    r = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    in_xr = np.asarray(room.vertices) @ r.T + [0.4, 0.0, -1.2]
    want = in_xr @ axes_to_rep103("yup_rh").T
    mesh = load_session(result.session).mesh
    assert len(mesh.faces) == len(room.faces)
    assert np.abs(np.sort(mesh.vertices, axis=0) - np.sort(want, axis=0)).max() < 1e-4
