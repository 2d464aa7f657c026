"""A live rerun view of ``guide --realtime``: the cell once, the robot's links as they move.

Connects to a running viewer over gRPC (``rerun+http://127.0.0.1:9876/proxy``, what
``rerun`` prints when it starts). The link meshes and the spatial mesh are logged once;
link transforms follow at most ``rate_hz`` (30 Hz by default) on the ``time`` timeline
(seconds from the start of the recording), plus one scalar per joint.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.errors import ReplayError
from hgcli.robot.model import F64, RobotModel

TIMELINE = "time"


class LiveRerun:
    """Send commanded joint positions to a rerun viewer as they are made."""

    def __init__(self, url: str, robot: RobotModel, base2world: F64, mesh: Any = None, *,
                 rate_hz: float = 30.0) -> None:
        import rerun as rr

        from hgcli.robot.meshes import link_meshes

        self.rr = rr
        self.robot = robot
        self.base2world = np.asarray(base2world, np.float64)
        self.every_ns = int(1e9 / rate_hz)
        self._last = -(1 << 62)
        self._t0: int | None = None
        try:
            self.rec = rr.RecordingStream("hgcli_live")
            self.rec.set_sinks(rr.GrpcSink(url))
        except (RuntimeError, ValueError) as err:
            raise ReplayError(f"rerun: cannot connect to {url}: {err}",
                              hint="start the viewer ('rerun') or check --connect") from None
        for name, m in link_meshes(robot, "visual").items():
            self.rec.log(f"world/robot/{name}", rr.Mesh3D(
                vertex_positions=np.asarray(m.vertices, np.float32),
                triangle_indices=np.asarray(m.faces, np.uint32)), static=True)
        if mesh is not None and len(mesh.faces):
            self.rec.log("world/spatial_mesh", rr.Mesh3D(
                vertex_positions=np.asarray(mesh.vertices, np.float32),
                triangle_indices=np.asarray(mesh.faces, np.uint32)), static=True)

    def log(self, t_ns: NDArray[np.int64], q: F64) -> None:
        """Commands at times ``t_ns`` (M,) with positions (M, n); thinned to the rate."""
        from hgcli.frames import matrix_to_quat_xyzw

        rr = self.rr
        for k in range(len(t_ns)):
            t = int(t_ns[k])
            if self._t0 is None:
                self._t0 = t
            if t - self._last < self.every_ns:
                continue
            self._last = t
            self.rec.set_time(TIMELINE, duration=(t - self._t0) * 1e-9)
            for name, pose in self.robot.link_poses(q[k]).items():
                p = self.base2world @ pose
                self.rec.log(f"world/robot/{name}", rr.Transform3D(
                    translation=p[:3, 3], quaternion=matrix_to_quat_xyzw(p[:3, :3])))
            for j, name in enumerate(self.robot.joint_names):
                self.rec.log(f"joints/{name}", rr.Scalars(float(q[k, j])))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
