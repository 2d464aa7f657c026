"""The RSI protocol in one place: the robot's ``<Rob>`` packet and the PC's ``<Sen>`` answer.

Facts from KUKA's RSI set-up as ``kuka_rsi_hw_interface`` (ros-industrial/kuka_experimental)
configures it: each RSI cycle (4 ms with IPO_FAST) the controller sends one UDP datagram::

    <Rob TYPE="KUKA"><RIst X=".." Y=".." Z=".." A=".." B=".." C=".."/><RSol ../>
     <AIPos A1=".." .. A6=".."/><ASPos A1=".." .. A6=".."/><Delay D="n"/><IPOC>n</IPOC></Rob>

AIPos holds the measured axis positions, ASPos the setpoints (with ``RSI_ON(#ABSOLUTE)``
those of the start), both in degrees; Delay counts the late answers; IPOC is the cycle's time
stamp. The PC answers in the same cycle with ``<Sen Type="SENTYPE"><AK A1=".." .. A6=".."/>
<IPOC>n</IPOC></Sen>``, echoing the IPOC: AK is the *absolute* axis correction in degrees,
the commanded position minus ASPos as read at connection. With RSI 2.3 and older the first
datagram may be an empty frame (under 100 bytes), which is skipped.

Parsing is a few precompiled byte regular expressions over the datagram (no DOM per packet:
a packet is parsed and its answer built in a few microseconds); whatever is not a complete
``<Rob>`` packet with an IPOC raises :class:`ProtocolError` naming the kind of fault, so the
endpoint can count it and carry on. The simulated controller (:mod:`hgcli.live.rsi.sim`) uses
the other half of this module: it builds ``<Rob>`` and parses ``<Sen>``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Literal

from hgcli.errors import LiveError

AXES = 6
EMPTY_PACKET_BYTES = 100     # RSI <= 2.3 may open with an empty frame shorter than this
MAX_PACKET_BYTES = 4096      # a real <Rob> packet is under 1 kB; anything this big is not one
DEFAULT_SENTYPE = "ImFree"   # the SENTYPE of the KRL examples' ros_rsi_ethernet.xml

FaultKind = Literal["empty", "oversize", "malformed", "no_ipoc", "bad_value"]

_ROB = re.compile(rb"^\s*(?:<\?xml[^>]*\?>\s*)?<Rob\b[^>]*>(.*)</Rob>\s*$", re.S)
_SEN = re.compile(rb"^\s*<Sen\s+Type\s*=\s*\"([^\"]*)\"\s*>(.*)</Sen>\s*$", re.S)
_IPOC = re.compile(rb"<IPOC>\s*([0-9]{1,20})\s*</IPOC>")
_DELAY = re.compile(rb"<Delay\s+D\s*=\s*\"([0-9]{1,12})\"")
_ATTR = re.compile(rb"(A[1-6])\s*=\s*\"([^\"]*)\"")
_TAGS = {name: re.compile(rb"<" + name.encode() + rb"\s([^>]*?)/?>")
         for name in ("AIPos", "ASPos", "AK")}
# The order KUKA writes the attributes in: one match and six floats (the general form,
# any order and spacing, is the fallback).
_ORDERED = {name: re.compile(rb"<" + name.encode() + rb"\s+" + rb"\s+".join(
    b'A%d="([^"]*)"' % (i + 1) for i in range(AXES)) + rb"\s*/?>")
    for name in ("AIPos", "ASPos", "AK")}
# A whole packet as KUKA writes it (AIPos, then ASPos, Delay and IPOC): one match instead of
# four searches, which matters most when the answering thread wakes cache-cold each cycle.
_AXES_ORDERED = rb"\s+".join(b'A%d="([^"]*)"' % (i + 1) for i in range(AXES))
_CANONICAL = re.compile(rb"<AIPos\s+" + _AXES_ORDERED + rb"\s*/>\s*<ASPos\s+" + _AXES_ORDERED
                        + rb'\s*/>\s*<Delay\s+D="([0-9]{1,12})"\s*/>\s*'
                        rb"<IPOC>\s*([0-9]{1,20})\s*</IPOC>\s*$")
_SENTYPE = re.compile(r"^[A-Za-z0-9_]{1,32}$")


class ProtocolError(LiveError):
    """A datagram that is not a usable RSI packet; ``kind`` says why."""

    def __init__(self, kind: FaultKind, message: str) -> None:
        super().__init__(message)
        self.kind: FaultKind = kind


class RobPacket:
    """One packet from the robot: ``aipos`` and ``aspos`` six angles in degrees (None when
    the packet has none), ``delay`` the late-answer counter (-1 when absent), ``ipoc``."""

    __slots__ = ("aipos", "aspos", "delay", "ipoc")

    def __init__(self, aipos: tuple[float, ...] | None, aspos: tuple[float, ...] | None,
                 delay: int, ipoc: int) -> None:
        self.aipos = aipos
        self.aspos = aspos
        self.delay = delay
        self.ipoc = ipoc


def _numbers(raw: Sequence[bytes], tag: str) -> tuple[float, ...]:
    """The values of one tag's six axes, each a finite number, else :class:`ProtocolError`."""
    try:
        out = tuple(map(float, raw))
    except ValueError:
        raise ProtocolError("bad_value", f"<{tag}> holds a value that is not a number") from None
    if not math.isfinite(sum(out)):
        raise ProtocolError("bad_value", f"<{tag}> holds a value that is not finite")
    return out


def _axes(body: bytes, tag: str) -> tuple[float, ...] | None:
    ordered = _ORDERED[tag].search(body)
    if ordered is not None:
        return _numbers(ordered.groups(), tag)
    found = _TAGS[tag].search(body)
    if found is None:
        return None
    values = dict(_ATTR.findall(found.group(1)))
    if len(values) != AXES:
        raise ProtocolError("bad_value", f"<{tag}> has {len(values)} of the axes A1..A6")
    return _numbers([values[b"A%d" % (i + 1)] for i in range(AXES)], tag)


def parse_rob(data: bytes) -> RobPacket:
    """Parse the robot's datagram; raises :class:`ProtocolError` for anything else."""
    size = len(data)
    if size > MAX_PACKET_BYTES:
        raise ProtocolError("oversize", f"a {size}-byte datagram (RSI packets are under "
                                        f"{MAX_PACKET_BYTES})")
    whole = _ROB.match(data)
    if whole is None:
        if size < EMPTY_PACKET_BYTES:
            raise ProtocolError("empty", f"an empty {size}-byte frame")
        raise ProtocolError("malformed", "not a complete <Rob> packet")
    body = whole.group(1)
    fast = _CANONICAL.search(body)
    if fast is not None:
        groups = fast.groups()
        return RobPacket(_numbers(groups[:AXES], "AIPos"),
                         _numbers(groups[AXES:2 * AXES], "ASPos"),
                         int(fast.group(13)), int(fast.group(14)))
    ipoc = _IPOC.search(body)
    if ipoc is None:
        if size < EMPTY_PACKET_BYTES:
            raise ProtocolError("empty", f"an empty {size}-byte frame")
        raise ProtocolError("no_ipoc", "a <Rob> packet without <IPOC>")
    delay = _DELAY.search(body)
    return RobPacket(_axes(body, "AIPos"), _axes(body, "ASPos"),
                     int(delay.group(1)) if delay else -1, int(ipoc.group(1)))


def check_sentype(sentype: str) -> str:
    """The SENTYPE as it must appear in ``<Sen Type="..">`` (letters, digits, ``_``)."""
    if not _SENTYPE.match(sentype):
        raise LiveError(f"SENTYPE {sentype!r} is not a plain name",
                        hint="use the SENTYPE of the robot's ros_rsi_ethernet.xml, e.g. ImFree")
    return sentype


def sen_template(sentype: str = DEFAULT_SENTYPE) -> bytes:
    """The answer as a ``%`` template for six AK values (degrees) and the IPOC; 6 decimals
    (a micro-degree, as the ROS driver sends)."""
    axes = b" ".join(b'A%d="%%.6f"' % (i + 1) for i in range(AXES))
    return (b'<Sen Type="' + check_sentype(sentype).encode() + b'"><AK ' + axes
            + b"/><IPOC>%d</IPOC></Sen>")


def build_sen(ak_deg: Sequence[float], ipoc: int, sentype: str = DEFAULT_SENTYPE) -> bytes:
    """The answer to the packet stamped ``ipoc``: AK ``ak_deg`` (6,) degrees."""
    return sen_template(sentype) % (*ak_deg, ipoc)


# ---- the robot's side (for the simulated controller and for tests) -------------------------
def build_rob(aipos_deg: Sequence[float], aspos_deg: Sequence[float], delay: int, ipoc: int,
              rist: Sequence[float] = (0.0,) * 6, precision: int = 4) -> bytes:
    """A ``<Rob>`` packet as a KR C4 sends it; values with ``precision`` decimals (the
    ETHERNET object's Precision parameter)."""
    f = f"%.{int(precision)}f"

    def axes(values: Sequence[float]) -> str:
        return " ".join(f'A{i + 1}="{f % v}"' for i, v in enumerate(values))

    cart = " ".join(f'{k}="{f % v}"' for k, v in zip("XYZABC", rist, strict=True))
    return (f'<Rob TYPE="KUKA"><RIst {cart}/><RSol {cart}/><AIPos {axes(aipos_deg)}/>'
            f'<ASPos {axes(aspos_deg)}/><Delay D="{int(delay)}"/><IPOC>{int(ipoc)}</IPOC>'
            "</Rob>").encode()


def parse_sen(data: bytes) -> tuple[str, tuple[float, ...], int]:
    """The PC's answer: (Type, AK (6,) degrees, IPOC); raises :class:`ProtocolError`."""
    if len(data) > MAX_PACKET_BYTES:
        raise ProtocolError("oversize", f"a {len(data)}-byte answer")
    whole = _SEN.match(data)
    if whole is None:
        raise ProtocolError("malformed", "not a complete <Sen> answer")
    ipoc = _IPOC.search(whole.group(2))
    if ipoc is None:
        raise ProtocolError("no_ipoc", "a <Sen> answer without <IPOC>")
    ak = _axes(whole.group(2), "AK")
    if ak is None:
        raise ProtocolError("bad_value", "a <Sen> answer without <AK>")
    return whole.group(1).decode("ascii", "replace"), ak, int(ipoc.group(1))
