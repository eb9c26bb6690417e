"""UWB parsers against the documented formats (values written by hand from the docs)."""

from __future__ import annotations

import struct

import pytest

from covis.drivers.errors import UwbError
from covis.drivers.uwb.protocols import (
    LinePatternParser,
    ShellLecParser,
    TlvLocParser,
    normalize_address,
)

# The example line of the DWM1001 Firmware API Guide, shell command "lec".
GUIDE_LEC = (b"DIST,4,AN0,1151,5.00,8.00,2.25,6.44,AN1,0CA8,0.00,8.00,2.25,6.50,"
             b"AN2,111C,5.00,0.00,2.25,3.24,AN3,1150,0.00,0.00,2.25,3.19,POS,2.55,2.01,1.71,98\r\n")


def test_lec_guide_example_gives_four_anchor_distances() -> None:
    p = ShellLecParser()
    frames = p.feed(GUIDE_LEC)
    assert len(frames) == 1
    got = [(r.peer, r.distance_m) for r in frames[0].readings]
    assert got == [("1151", 6.44), ("0CA8", 6.50), ("111C", 3.24), ("1150", 3.19)]
    assert frames[0].position_m == (2.55, 2.01, 1.71)


def test_lec_split_across_reads_prompt_and_garbage() -> None:
    p = ShellLecParser()
    stream = b"dwm> lec\r\n" + GUIDE_LEC + b"\xff\xfe\x00garbage\r\n" + GUIDE_LEC
    frames = []
    for k in range(0, len(stream), 7):          # 7-byte reads: every line arrives in pieces
        frames += p.feed(stream[k : k + 7])
    assert len(frames) == 2
    assert p.stats.frames == 2 and p.stats.readings == 8
    assert p.stats.garbage_bytes > 0 or p.stats.other_lines >= 2


@pytest.mark.parametrize("line", [
    b"DIST,4,AN0,1151,5.00,8.00,2.25,6.44\r\n",                         # count says 4, one given
    b"DIST,2,AN0,0090,0.00,0.00,0.00,3.25,AN1,D91E,0.00,0,AN3,15BA,0.00,0.00\r\n",  # interleaved
    b"DIST,1,AN0,XYZW,0.00,0.00,0.00,3.25\r\n",                          # not a hex address
    b"DIST,1,AN0,1151,0.00,0.00,0.00,-1.00\r\n",                         # negative distance
    b"DIST,1,AN0,1151,0.00,0.00,0.00,nan\r\n",
])
def test_lec_rejects_malformed_lines_whole(line: bytes) -> None:
    p = ShellLecParser()
    assert p.feed(line) == []
    assert p.stats.rejected == 1


def test_lec_zero_anchors_is_a_valid_empty_frame() -> None:
    p = ShellLecParser()
    frames = p.feed(b"DIST,0\r\n")
    assert len(frames) == 1 and frames[0].readings == ()


def _tlv_tag_response(anchors: list[tuple[int, int, int]]) -> bytes:
    """Hand-packed dwm_loc_get response of a tag: (addr, dist_mm, quality) per anchor."""
    body = bytes([len(anchors)])
    for addr, dist_mm, q in anchors:
        body += struct.pack("<HIB", addr, dist_mm, q) + struct.pack("<iiiB", 0, 0, 0, 100)
    return (bytes([0x40, 1, 0, 0x41, 13]) + struct.pack("<iiiB", 1000, -2000, 300, 50)
            + bytes([0x49, len(body)]) + body)


def test_tlv_tag_response_with_garbage_and_byte_by_byte_reads() -> None:
    p = TlvLocParser()
    stream = (b"\x13\x40\x02" + _tlv_tag_response([(0x5C19, 2345, 90), (0x0CA8, 10, 5)])
              + bytes([0x40, 1, 2])                       # module error 2: no data, counted
              + _tlv_tag_response([]))
    frames = []
    for b in stream:
        frames += p.feed(bytes([b]))
    assert len(frames) == 2
    r = frames[0].readings
    assert [(x.peer, x.distance_m, x.quality) for x in r] == [("5C19", 2.345, 90),
                                                             ("0CA8", 0.010, 5)]
    assert frames[0].position_m == (1.0, -2.0, 0.3)
    assert frames[1].readings == ()
    assert p.stats.module_errors == 1
    assert p.stats.garbage_bytes == 3


def test_tlv_anchor_response_uses_low_16_bits_of_the_64_bit_address() -> None:
    body = bytes([1]) + struct.pack("<QIB", 0xDECA0000000C5C19, 7000, 77)
    frame = (bytes([0x40, 1, 0, 0x41, 13]) + struct.pack("<iiiB", 0, 0, 0, 0)
             + bytes([0x48, len(body)]) + body)
    (f,) = TlvLocParser().feed(frame)
    assert [(r.peer, r.distance_m, r.quality) for r in f.readings] == [("5C19", 7.0, 77)]


def test_tlv_length_inconsistent_with_count_is_not_a_frame() -> None:
    good = _tlv_tag_response([(1, 1000, 1)])
    bad = bytearray(good)
    bad[20] = 2                                             # count 2 but one entry
    p = TlvLocParser()
    assert p.feed(bytes(bad)) == []
    assert p.stats.rejected == 1
    assert len(p.feed(good)) == 1


def test_line_pattern_named_groups_and_scale() -> None:
    p = LinePatternParser(r"RANGE (?P<node>[0-9A-Fa-f]{4}) -> (?P<peer>[0-9A-Fa-f]{4}) : "
                          r"(?P<distance>\d+) mm", distance_scale_to_m=0.001)
    frames = p.feed(b"boot ok\r\nRANGE 1A2B -> 5c19 : 2500 mm\r\nRANGE 1A2B -> 0CA8 : x mm\r\n")
    assert len(frames) == 1
    (r,) = frames[0].readings
    assert (r.node, r.peer, r.distance_m) == ("1A2B", "5C19", 2.5)
    assert p.stats.other_lines == 2                # "boot ok" and the non-numeric line


@pytest.mark.parametrize("pattern", [r"(?P<peer>\w+)", r"(unclosed", r"(?P<distance>\d+)"])
def test_line_pattern_must_name_peer_and_distance(pattern: str) -> None:
    with pytest.raises(UwbError, match=r"uwb\.line_pattern"):
        LinePatternParser(pattern)


def test_normalize_address() -> None:
    assert normalize_address("5c19") == "5C19"
    assert normalize_address("c19") == "0C19"
    assert normalize_address("robot-3") == "robot-3"
