"""PLY / PCD: write -> read roundtrips, hand-written headers, malformed files."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from covis.errors import InputError
from covis.io.pointcloud import lzf_decompress, read_pcd, read_ply, write_pcd, write_ply


def _cloud(n: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    pts = rng.normal(scale=10.0, size=(n, 3))
    rgb = rng.integers(0, 256, size=(n, 3)).astype(np.uint8)
    return pts, rgb


@pytest.mark.parametrize(("write", "read", "suffix"),
                         [(write_ply, read_ply, ".ply"), (write_pcd, read_pcd, ".pcd")])
def test_roundtrip_exact_for_float32_and_rgb(tmp_path: Path, write, read, suffix) -> None:  # type: ignore[no-untyped-def]
    pts, rgb = _cloud()
    path = tmp_path / f"cloud{suffix}"
    write(path, pts, rgb)
    back = read(path)
    np.testing.assert_array_equal(back.points_xyz, pts.astype(np.float32).astype(np.float64))
    assert back.colors_rgb is not None
    np.testing.assert_array_equal(back.colors_rgb, rgb)
    # Without colour; empty cloud; no temporary files left next to the output.
    write(path, pts)
    back = read(path)
    assert back.colors_rgb is None and back.n_points == len(pts)
    np.testing.assert_array_equal(back.points_xyz, pts.astype(np.float32))
    write(path, np.zeros((0, 3)))
    assert read(path).n_points == 0
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_binary_ply_size_and_header(tmp_path: Path) -> None:
    pts, rgb = _cloud(10)
    path = tmp_path / "c.ply"
    write_ply(path, pts, rgb)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in header
    assert b"element vertex 10" in header
    assert len(body) == 10 * (3 * 4 + 3)
    np.testing.assert_array_equal(np.frombuffer(body[:12], "<f4"), pts[0].astype(np.float32))


def test_hand_written_ascii_ply_with_extra_properties_and_faces(tmp_path: Path) -> None:
    text = """ply
format ascii 1.0
comment hand written
element vertex 3
property float x
property float y
property float z
property float nx
property uchar red
property uchar green
property uchar blue
element face 1
property list uchar int vertex_indices
end_header
0 0 0 1 255 0 0
1.5 -2 3.25 0 0 255 0
-1e-3 4 5 0 0 0 255
3 0 1 2
"""
    path = tmp_path / "a.ply"
    path.write_text(text)
    cloud = read_ply(path)
    # Declared float: the values are the float32 nearest to the text.
    expected = np.array([[0, 0, 0], [1.5, -2, 3.25], [-1e-3, 4, 5]], dtype=np.float32)
    np.testing.assert_array_equal(cloud.points_xyz, expected)
    assert cloud.colors_rgb is not None
    np.testing.assert_array_equal(cloud.colors_rgb, [[255, 0, 0], [0, 255, 0], [0, 0, 255]])


def test_big_endian_ply_with_double_coordinates(tmp_path: Path) -> None:
    pts = np.array([[1.0, 2.0, 3.0], [-4.5, 0.125, 1e6]])
    header = ("ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\n"
              "property double y\nproperty double z\nproperty int flags\nend_header\n")
    rec = np.zeros(2, dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("flags", ">i4")])
    for i, a in enumerate("xyz"):
        rec[a] = pts[:, i]
    path = tmp_path / "be.ply"
    path.write_bytes(header.encode() + rec.tobytes())
    np.testing.assert_array_equal(read_ply(path).points_xyz, pts)


def test_hand_written_ascii_pcd_with_packed_rgb(tmp_path: Path) -> None:
    # rgb packed as an unsigned integer 0x00RRGGBB (PCL also writes it as type F).
    text = """# .PCD v0.7
VERSION 0.7
FIELDS x y z rgb intensity
SIZE 4 4 4 4 4
TYPE F F F U F
COUNT 1 1 1 1 1
WIDTH 2
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS 2
DATA ascii
1 2 3 16711680 0.5
-0.25 0 7.5 255 1.0
"""
    path = tmp_path / "a.pcd"
    path.write_text(text)
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points_xyz, [[1, 2, 3], [-0.25, 0, 7.5]])
    assert cloud.colors_rgb is not None
    np.testing.assert_array_equal(cloud.colors_rgb, [[255, 0, 0], [0, 0, 255]])


def test_pcd_binary_layout_and_float_rgb(tmp_path: Path) -> None:
    path = tmp_path / "c.pcd"
    write_pcd(path, np.array([[1.0, 2.0, 3.0]]), np.array([[1, 2, 3]], dtype=np.uint8))
    header, body = path.read_bytes().split(b"DATA binary\n", 1)
    assert b"FIELDS x y z rgb" in header and b"TYPE F F F F" in header
    assert len(body) == 16
    assert np.frombuffer(body[12:], "<u4")[0] == (1 << 16) | (2 << 8) | 3


PLY_BAD = {
    "magic": b"plx\nformat ascii 1.0\nelement vertex 0\nend_header\n",
    "format": b"ply\nformat binary_middle_endian 1.0\nelement vertex 0\nend_header\n",
    "x": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float y\nproperty float z\n"
         b"end_header\n1 2\n",
    "element vertex": b"ply\nformat binary_little_endian 1.0\nelement vertex 5\n"
                      b"property float x\nproperty float y\nproperty float z\nend_header\n1234",
    "property": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
    "header": b"ply\nformat ascii 1.0\nelement vertex 1\n",
}


@pytest.mark.parametrize("field", sorted(PLY_BAD))
def test_malformed_ply_raises_input_error_naming_file_and_field(tmp_path: Path, field: str
                                                                ) -> None:
    path = tmp_path / "bad.ply"
    path.write_bytes(PLY_BAD[field])
    with pytest.raises(InputError) as err:
        read_ply(path)
    assert err.value.source == str(path) and err.value.field == field
    assert str(path) in str(err.value)


_PCD_HEAD = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
PCD_BAD = {
    "FIELDS": "VERSION 0.7\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n1 2 3\n",
    "TYPE": "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F\nWIDTH 1\nHEIGHT 1\nDATA ascii\n",
    "DATA": _PCD_HEAD + "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary_zipped\n",
    "POINTS": _PCD_HEAD + "WIDTH 2\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\n4 5 6\n",
    "WIDTH": _PCD_HEAD + "WIDTH -1\nHEIGHT 1\nDATA ascii\n",
    "z": _PCD_HEAD + "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 abc\n",
}


@pytest.mark.parametrize("field", sorted(PCD_BAD))
def test_malformed_pcd_raises_input_error_naming_file_and_field(tmp_path: Path, field: str
                                                                ) -> None:
    path = tmp_path / "bad.pcd"
    path.write_text(PCD_BAD[field])
    with pytest.raises(InputError) as err:
        read_pcd(path)
    assert err.value.source == str(path) and err.value.field == field


def test_truncated_binary_pcd_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "t.pcd"
    write_pcd(path, np.ones((4, 3)))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(InputError, match="truncated"):
        read_pcd(path)
    with pytest.raises(InputError, match="cannot read"):
        read_ply(tmp_path / "missing.ply")


def test_writer_rejects_bad_arrays(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        write_ply(tmp_path / "x.ply", np.zeros((3, 2)))
    with pytest.raises(InputError):
        write_pcd(tmp_path / "x.pcd", np.zeros((3, 3)), np.full((3, 3), 300))
    assert not any(tmp_path.iterdir())


@settings(max_examples=40, deadline=None)
@given(pts=arrays(np.float32, st.tuples(st.integers(0, 50), st.just(3)),
                  elements=st.floats(width=32, allow_nan=True, allow_infinity=True)),
       seed=st.integers(0, 2**32 - 1), with_rgb=st.booleans())
def test_roundtrip_property_any_float32(pts: np.ndarray, seed: int, with_rgb: bool) -> None:
    rgb = (np.random.default_rng(seed).integers(0, 256, size=pts.shape).astype(np.uint8)
           if with_rgb else None)
    with tempfile.TemporaryDirectory() as tmp:
        for write, read, name in ((write_ply, read_ply, "c.ply"), (write_pcd, read_pcd, "c.pcd")):
            path = Path(tmp) / name
            write(path, pts, rgb)
            back = read(path)
            # Exact values, signed zeros, infinities and NaN positions included.
            np.testing.assert_array_equal(back.points_xyz, pts.astype(np.float64))
            np.testing.assert_array_equal(np.signbit(back.points_xyz), np.signbit(pts))
            if rgb is None:
                assert back.colors_rgb is None
            else:
                assert back.colors_rgb is not None
                np.testing.assert_array_equal(back.colors_rgb, rgb)


def test_lzf_decompress_hand_assembled_stream() -> None:
    # Literal "abcd"; back reference of 6 bytes from 4 back (overlapping copy); a long
    # back reference (7 + 3 + 2 = 12 bytes) repeating the last byte (offset 1).
    blob = bytes([3]) + b"abcd" + bytes([(4 << 5) | 0, 3]) + bytes([7 << 5, 3, 0])
    assert lzf_decompress(blob, 22) == b"abcdabcdab" + b"b" * 12
    with pytest.raises(ValueError):
        lzf_decompress(blob, 30)                       # shorter than announced
    with pytest.raises(ValueError):
        lzf_decompress(bytes([0x20, 9]), 3)              # reference before the start


def _lzf_literals(raw: bytes) -> bytes:
    """A valid LZF stream made of literal runs only (at most 32 bytes each)."""
    out = bytearray()
    for k in range(0, len(raw), 32):
        chunk = raw[k : k + 32]
        out += bytes([len(chunk) - 1]) + chunk
    return bytes(out)


def test_pcd_binary_compressed_field_major(tmp_path: Path) -> None:
    pts = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, 6.25], [7.0, -8.0, 0.5]], dtype=np.float32)
    rgb = np.array([[255, 0, 0], [0, 255, 0], [1, 2, 3]], dtype=np.uint8)
    packed = ((rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8)
              | rgb[:, 2]).astype("<u4")
    raw = pts[:, 0].tobytes() + pts[:, 1].tobytes() + pts[:, 2].tobytes() + packed.tobytes()
    comp = _lzf_literals(raw)
    header = ("VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
              "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA binary_compressed\n")
    path = tmp_path / "c.pcd"
    path.write_bytes(header.encode() + np.array([len(comp), len(raw)], "<u4").tobytes() + comp)
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points_xyz, pts)
    assert cloud.colors_rgb is not None
    np.testing.assert_array_equal(cloud.colors_rgb, rgb)
    # A corrupt stream is an input error naming the DATA section.
    path.write_bytes(header.encode() + np.array([2, len(raw)], "<u4").tobytes() + bytes([0x20, 9]))
    with pytest.raises(InputError) as err:
        read_pcd(path)
    assert err.value.field == "DATA"
