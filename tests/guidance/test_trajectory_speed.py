"""The command generator's speed verification: the scalar-chain kernel against the 4x4
reference and finite differences of the forward kinematics, and hand streams the
hypothesis safety test found breaking the Cartesian speed limit.

The streams are stored as the float32 points the pipeline reads (``hands_from_points``
casts to float32), base64-encoded: (N, 3) world positions of the right hand's joints, NaN
rows untracked, 60 Hz.
"""

from __future__ import annotations

import base64

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import run_offline
from hgcli.guidance.safety import check_commands
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.speed import max_point_speeds, window_speed
from hgcli.robot import load_robot
from tests.guidance.streams import frame_times, hands_from_points

ROBOT = load_robot("kr5_arc")
Q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
CFG = GuideConfig()
ZONES = GuidanceSolver(ROBOT, np.eye(4), CFG, Q0).zones
ORIGINS = np.ascontiguousarray(ROBOT.segment_origins)
AXES = np.ascontiguousarray(ROBOT.axes)
PRISMATIC = np.ascontiguousarray(ROBOT.is_prismatic)


def _fd_speed(q: np.ndarray, dq: np.ndarray, h: float = 1e-6) -> float:
    """The fastest check point by central differences of the model's own FK."""
    def points(qq: np.ndarray) -> np.ndarray:
        seg = ROBOT.segment_frames(qq)[ZONES.check_segment]        # (P, 4, 4)
        return np.einsum("pij,pj->pi", seg[:, :3, :3], ZONES.check_points) + seg[:, :3, 3]
    v = (points(q + h * dq) - points(q - h * dq)) / (2 * h)
    return float(np.max(np.linalg.norm(v, axis=1)))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 8))
def test_window_kernel_is_the_exact_speed(seed: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(ROBOT.lower, ROBOT.upper, (m, ROBOT.dof))
    dq = rng.normal(0.0, 0.5, (m, ROBOT.dof)) * (rng.random((m, ROBOT.dof)) < 0.8)
    samples = np.stack([q, dq, np.zeros_like(q)], axis=1)          # (m, 3, n)
    fast = window_speed(samples, ORIGINS, AXES, PRISMATIC, ZONES.check_points,
                        ZONES.check_segment, 1.0 / ROBOT.max_jerk)   # at rest: no stop
    ref = max_point_speeds(q, dq, ORIGINS, AXES, PRISMATIC, ZONES.check_points,
                           ZONES.check_segment)
    assert fast == pytest.approx(float(ref.max()), rel=1e-12, abs=1e-15)
    fd = max(_fd_speed(q[i], dq[i]) for i in range(m))
    assert fast == pytest.approx(fd, rel=1e-6, abs=1e-9)


def _stream(b64: str, rows: int) -> np.ndarray:
    pts = np.frombuffer(base64.b64decode(b64), np.float32).reshape(rows, 3)
    return pts.astype(np.float64)


def _violations(pts: np.ndarray) -> dict[str, float | int]:
    hands = hands_from_points(frame_times(len(pts)), pts)
    res = run_offline(ROBOT, np.eye(4), CFG, hands, Q0)
    report = check_commands(ROBOT, ZONES, CFG, res.position.copy(), res.velocity,
                            res.acceleration)
    return report.to_dict()


# A push into a dropout, then a watchdog brake: the brake, verified only over its first
# cycles, rose above the limit later; brakes are now verified at every cycle to rest.
WATCHDOG_BRAKE = (
    "ZynGPjUkj7yeqn0/TtrGPrkdlLx0y30/NovHPj4XmbxJ7H0/HTzIPscQnrwfDX4/Be3IPkwKo7z1LX4/7J3JPtUD"
    "qLzLTn4/1E7KPln9rLygb34/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "TF3VPsOV/Lx+PoA/Mw7WPqPHAL3pToA/Gr/WPmhEA71UX4A/AnDXPirBBb2/b4A/6SDYPuw9CL0qgIA/0dHYPrG6"
    "Cr2UkIA/uILZPnM3Db3/oIA/oDPaPji0D71qsYA/h+TaPvowEr3VwYA/b5XbPr+tFL1A0oA/VkbcPoEqF72r4oA/"
    "PvfcPkOnGb0W84A/JajdPggkHL2AA4E/DVnePsqgHr3rE4E/9AnfPo8dIb1WJIE/27rfPlGaI73BNIE/w2vgPhMX"
    "Jr0sRYE/qxzhPtiTKL2XVYE/ks3hPpoQK70CZoE/eX7iPl+NLb1tdoE/YS/jPiEKML3XhoE/SODjPuaGMr1Cl4E/"
    "MJHkPqgDNb2tp4E/F0LlPmqAN70YuIE///LlPi/9Ob2DyIE/5qPmPvF5PL3u2IE/zlTnPrb2Pr1Z6YE/tQXoPnhz"
    "Qb3D+YE/nbboPjrwQ70uCoI/hGfpPv9sRr2ZGoI/bBjqPsHpSL0EK4I/U8nqPoZmS71vO4I/O3rrPkjjTb3aS4I/"
    "IivsPg1gUL1FXII/CtzsPs/cUr2wbII/8YztPpFZVb0afYI/2T3uPlbWV72FjYI/wO7uPhhTWr3wnYI/"
)

# A fast approach: an accepted plan peaked 5 cycles after its window, between the old far
# samples; the window now also samples 3 and 6 cycles on.
PEAK_AFTER_WINDOW = (
    "HFHHPkgHmrx+AH8/4APOPle7nLy8t34/dgjRPr2HEb2MmX4/T+/LPnh6Or09lYA/AzDVPteDTL1ndIM/uc7VPoys"
    "LL2bn4M/7XfNPt+CUL2aBIM/vuDIPsoqaL3vrYM/QDrFPiK9kb1zJoE/F0q5PvwflL0tdYI/jRW/PuuFm70vJIE/"
    "tljDPgLMYr03IIA/SO3OPjPkob3V5n8/DcbPPtmMo71f8H4/HgXPPphxpb1jH34/FrHWPoWE2r1N0n0/ElzVPsCt"
    "772qFX0/ZH3RPmTHCb7zTX4/7d7VPjhTDL5TXYA/z3bTPvwtE776TX8/MyLTPhCgGb71wXs/8D7TPjPmCr7Bh30/"
    "7v/SPusOA74yc30/YvnPPqjc373KWHs/xu7JPuf96b2reYA/omDLPpsUyb09SoE/EUfMPpqwpr0OJ34/Z3TJPly3"
    "h73PoHo/iEzEPnMRhL04LIA/SXTHPtGdgb0XsXw/HqLTPg4Qnr34TYA/jp3WPqvlm71nB4I/+fLSPgvEbL3JQoE/"
    "LTPUPpLDmr0DJYI/qOXSPtvLe71NA4M/uFvYPs9VhL051IM/5qDVPpQddr0CtIM/oOPXPkC2i72A7oQ/NNbQPiIg"
    "gr3dXIY/lOXIPklMXL0ImIU/bMrIPpflR70aLIg/VlvGPrPGOL3T/Yg/T8XJPsvzP70t/Yk/52XMPuCsaL3fzog/"
    "t8zPPjuxlb01VYs/9t/OPpPjlL0oZYs/er3CPlNqiL1iuoo/iH/CPmV6i73fSIw/lLi/PgTHl72KYIw/Hoy3PvZQ"
    "kr1BYYw/pIG7Pkyon72nfYk/3v63Ppx5nb1i/Yc/mkG5PkJcp722kIU/ve+xPgo+hb1NMYQ/rZetPnlonr0KX4U/"
    "v6m3PliHs72eZoQ/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/Pmy5Pj8tF75xuH8/pDG9PvbcG74dEoA/HMu7PlJLIL5al38/"
    "22K9PlMUD75DmoE/4h25PsuPGb5lIIA/Pqq8PtYFFr6d3YA/iVa3PoEtEb56OX8/XabAPiecCL4/w3w/UMe/PoNM"
    "C75S6Hw/H1C+Pq7IBb65J30/v3XDPisy8L0t23o/g6vGPhG/570Q03w/eiHFPtsF+70DsH8/1RDHPkULEr4sy30/"
    "iUbDPh/IFb7t24A/WznFPnyWCb5esoI/vmDCPtACD777U4I/w9K+PnNwCr7ImYI/rU2xPjMLD76454E/YyysPoh5"
    "9b3Hr4I/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/EiazPmZJBL56rYM/q8G6Pg9P+L3VnoI/ZVa7Psx47r1d6YM/Ivm4PtJy"
    "zr35UYM/muSzPhiK172ujYQ/BG23Pn9K6r0OtYM/NrG4PlbE8L1TaYI/XlOwPoCN373tMoA/O1yzPghl0L3ZcoE/"
    "ELC6PuMe0b3jWoE/AcS/Pk2k8b27b34/JnPBPuBl373TxXc/"
)

# The plan accepted before the watchdog fires was accelerating so hard that neither it nor
# ruckig's brakes stayed under the limit (0.25002 m/s for one cycle). Now every command
# sent is verified with the collinear stop that can follow it (hgcli.guidance.stop).
ACCELERATING_INTO_STOP = (
    "ZynGPjUkj7yeqn0/l9HDPqomi7zNSX0/yHnBPh8ph7z96Hw/+SG/PpQrg7wsiHw/Kcq8PhFcfrxcJ3w//tzCPiQF"
    "+jw/7Z8/L4XAPrAC/jzXvJ8/Xy2+Ph0AAT1ujJ8/kNW7PuP+Aj0GXJ8/wH25Pqn9BD2eK58/8SW3Pm78Bj02+54/"
    "Is60PjT7CD3Nyp4/UnayPvn5Cj1lmp4/gx6wPr/4DD39aZ4/s8atPoX3Dj2UOZ4/5G6rPkr2ED0sCZ4/FBepPhD1"
    "Ej3E2J0/Rb+mPtXzFD1cqJ0/dmekPpjyFj3zd50/pg+iPl7xGD2LR50/17efPiPwGj0jF50/B2CdPunuHD275pw/"
    "OAibPq/tHj1Stpw/abCYPnTsID3qhZw/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/"
    "AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAAwH8AAMB/AADAfwAA"
    "wH8AAMB/x7TcPL50iL7zmus/0De3POY0iL6Laus/2LqRPA31h74iOus/wntYPDS1h766Ces/"
)


@pytest.mark.parametrize(("b64", "rows"), [(WATCHDOG_BRAKE, 60), (PEAK_AFTER_WINDOW, 113)])
def test_found_streams_stay_under_the_speed_limit(b64: str, rows: int) -> None:
    report = _violations(_stream(b64, rows))
    assert report["speed_violations"] == 0, report
    assert report["position_violations"] + report["velocity_violations"] \
        + report["acceleration_violations"] == 0, report


def test_accelerating_into_a_watchdog_stop() -> None:
    report = _violations(_stream(ACCELERATING_INTO_STOP, 54))
    assert report["speed_violations"] == 0, report
