"""The page's frame decoder: mapped as the WebXR importer maps, and no input crashes it
or lets a non-finite pose through (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hgcli.frames import convert_positions, convert_quaternions
from hgcli.live.web.protocol import MAX_FRAME_BYTES, FrameDecoder, encode_frame
from hgcli.session.formats.joints import WEBXR_JOINTS

from .captures import hand_joints_xr

HEAD = [0.0, 1.6, 0.0, 0.0, 0.0, 0.0, 1.0]


def _frame(seed: int = 0) -> tuple[bytes, np.ndarray]:
    joints = hand_joints_xr(np.array([0.8, 0.1, 1.0]), np.random.default_rng(seed))
    return encode_frame(1, 1000.0, HEAD, {1: joints}), joints


def test_a_frame_maps_as_the_importer_maps_and_a_permuted_page_by_name() -> None:
    data, joints = _frame()
    frame = FrameDecoder().decode(data, 0)
    assert frame is not None
    want_p = convert_positions(joints[:, :3], "yup_rh")
    want_q = convert_quaternions(joints[:, 3:7], "yup_rh")
    assert np.allclose(frame.position[1, 1:], want_p, atol=1e-6)
    assert np.allclose(frame.orientation[1, 1:], want_q, atol=1e-6)
    assert np.isnan(frame.position[0]).all() and (frame.flags[0] == 0).all()
    mc, px = WEBXR_JOINTS.index("middle-finger-metacarpal"), WEBXR_JOINTS.index(
        "middle-finger-phalanx-proximal")
    assert np.allclose(frame.position[1, 0], (want_p[mc] + want_p[px]) / 2, atol=1e-6)
    # A page sending its joints reversed, and saying so, gives the same frame.
    order = list(reversed(WEBXR_JOINTS))
    dec = FrameDecoder()
    assert dec.declare(order)
    other = dec.decode(encode_frame(1, 1000.0, HEAD, {1: joints[::-1]}), 0)
    assert other is not None and np.allclose(other.position, frame.position, equal_nan=True)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=MAX_FRAME_BYTES + 16))
def test_no_bytes_crash_the_decoder_or_pass_a_non_finite_pose(data: bytes) -> None:
    dec = FrameDecoder(max_rate_hz=0.0)
    frame = dec.decode(data, 0)
    assert dec.stats.messages == 1
    if frame is None:
        assert dec.stats.dropped == 1
    else:
        tracked = frame.flags != 0
        assert np.isfinite(frame.position[tracked]).all()
        assert np.isfinite(frame.head).all()


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 1643), st.integers(0, 255))
def test_a_corrupted_byte_is_dropped_or_still_a_sane_frame(at: int, value: int) -> None:
    data, _ = _frame()
    bad = bytearray(data)
    bad[at % len(data)] = value
    dec = FrameDecoder(max_rate_hz=0.0)
    frame = dec.decode(bytes(bad), 0)
    if frame is None:
        assert dec.stats.dropped == 1
        return
    tracked = frame.flags != 0
    assert np.isfinite(frame.position[tracked]).all()
    assert np.abs(frame.position[tracked]).max() <= 100.0 * 1.0001
    q = frame.orientation[tracked]
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=2e-2)


def test_the_warm_up_compiles_the_kernel_the_frames_use() -> None:
    # numba compiles one kernel per argument type; a warm-up on other types would leave
    # the first real frame to compile (seconds, with the server's event loop held). In a
    # fresh interpreter: after the warm-up, frames with one, two and no hands add none.
    import subprocess
    import sys

    script = """
import numpy as np
from hgcli.live.web.frame_kernel import check_and_map
from hgcli.live.web.protocol import FrameDecoder, encode_frame, warm
warm()
n = len(check_and_map.signatures)
hand = np.zeros((25, 8), np.float32); hand[:, 6] = 1.0
dec = FrameDecoder(max_rate_hz=0.0)
for k, hands in enumerate(({1: hand}, {0: hand, 1: hand}, {})):
    assert dec.decode(encode_frame(k, 10.0 * k, [0, 1.6, 0, 0, 0, 0, 1], hands), 0)
print(n, len(check_and_map.signatures))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[0] == out[1] == "1", out
