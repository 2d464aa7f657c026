"""The RSI packets: a hand-written <Rob> as a KR C4 sends it, and <Sen> read back by
ElementTree (an independent XML reader); every malformed input is a ProtocolError."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hgcli.errors import LiveError
from hgcli.live.rsi.protocol import (
    ProtocolError,
    build_rob,
    build_sen,
    parse_rob,
    parse_sen,
)

# Laid out as the controller writes it with the ethernet configuration of the KRL examples
# (RIst, RSol, AIPos, ASPos, Delay, IPOC), written here by hand.
ROB = (b'<Rob TYPE="KUKA"><RIst X="445.0000" Y="-0.0001" Z="900.0000" A="0.0000" B="90.0000" '
       b'C="0.0000"/><RSol X="445.0000" Y="0.0000" Z="900.0000" A="0.0000" B="90.0000" '
       b'C="0.0000"/><AIPos A1="0.0012" A2="-90.0005" A3="90.0000" A4="-0.0003" A5="90.0001" '
       b'A6="12.5000"/><ASPos A1="0.0000" A2="-90.0000" A3="90.0000" A4="0.0000" A5="90.0000" '
       b'A6="12.5000"/><Delay D="3"/><IPOC>4208123456</IPOC></Rob>')


def test_parses_the_robots_packet() -> None:
    p = parse_rob(ROB)
    assert p.aipos == (0.0012, -90.0005, 90.0, -0.0003, 90.0001, 12.5)
    assert p.aspos == (0.0, -90.0, 90.0, 0.0, 90.0, 12.5)
    assert (p.delay, p.ipoc) == (3, 4208123456)


def test_attributes_in_any_order_and_spacing() -> None:
    text = (b'<?xml version="1.0"?>\n<Rob TYPE="KUKA">\n  <AIPos A6="6" A5="5" A4="4"  A3="3" '
            b'A2="2" A1="1" />\n  <IPOC> 17 </IPOC>\n</Rob>\n')
    p = parse_rob(text)
    assert p.aipos == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert p.aspos is None and p.delay == -1 and p.ipoc == 17


def test_answer_read_by_an_xml_parser() -> None:
    data = build_sen([0.5, -1.25, 2.0, 1e-6, -3.0, 179.999999], 4208123456, "ImFree")
    root = ET.fromstring(data)
    assert root.tag == "Sen" and root.get("Type") == "ImFree"
    ak = root.find("AK")
    assert ak is not None
    assert [float(ak.get(f"A{i}", "nan")) for i in range(1, 7)] == [
        0.5, -1.25, 2.0, 1e-6, -3.0, 179.999999]
    assert root.findtext("IPOC") == "4208123456"


@given(st.lists(st.floats(-400, 400), min_size=6, max_size=6),
       st.integers(0, 2**63 - 1))
def test_answer_round_trip(ak: list[float], ipoc: int) -> None:
    kind, back, got = parse_sen(build_sen(ak, ipoc))
    assert kind == "ImFree" and got == ipoc
    assert all(abs(a - b) <= 5e-7 for a, b in zip(ak, back, strict=True))
    root = ET.fromstring(build_rob(ak, ak, 0, ipoc))
    assert root.findtext("IPOC") == str(ipoc)


@pytest.mark.parametrize(("data", "kind"), [
    (b'<Rob TYPE="KUKA"></Rob>', "empty"),                       # RSI <= 2.3's first frame
    (b"", "empty"),
    (b"x" * 65536, "oversize"),                                  # a 64 KB datagram
    (ROB[:-6], "malformed"),                                     # cut off
    (b"<Rob>" + b"<AIPos A1='1'/>" * 20 + b"<Rob>", "malformed"),
    (ROB.replace(b"<IPOC>4208123456</IPOC>", b""), "no_ipoc"),
    (ROB.replace(b'A3="90.0000" A4="-0.0003"', b'A3="nan" A4="-0.0003"', 1), "bad_value"),
    (ROB.replace(b'A2="-90.0005"', b'A2="x"', 1), "bad_value"),
    (ROB.replace(b' A6="12.5000"/><ASPos', b"/><ASPos", 1), "bad_value"),
])
def test_bad_datagrams_are_protocol_errors(data: bytes, kind: str) -> None:
    with pytest.raises(ProtocolError) as err:
        parse_rob(data)
    assert err.value.kind == kind


def test_missing_aipos_is_not_an_error() -> None:
    p = parse_rob(ROB.replace(ROB[ROB.index(b"<AIPos"):ROB.index(b"<ASPos")], b""))
    assert p.aipos is None and p.aspos is not None and p.ipoc == 4208123456


def test_sentype_must_be_a_plain_name() -> None:
    with pytest.raises(LiveError):
        build_sen([0.0] * 6, 1, 'ImFree"><x')
