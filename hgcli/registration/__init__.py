"""Registration: find the robot base in the headset's spatial mesh (issue 5).

Entry points: :func:`register_session` (a session directory) and :func:`register_scan`
(a mesh, a robot, joints and a seed: for benchmarks). Heavy libraries load on use.
"""

from hgcli.registration.config import RegisterConfig
from hgcli.registration.pipeline import register_scan, register_session

__all__ = ["RegisterConfig", "register_scan", "register_session"]
