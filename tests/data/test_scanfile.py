"""Raw scan readers against files written by hand here (headers as PCL, Open3D, numpy write)."""

from pathlib import Path

import numpy as np
import pytest

from cowin.data.scanfile import (
    lzf_decompress,
    read_scan,
    read_transform,
    scan_files,
    transform_points,
)
from cowin.errors import CowinDataWarning, DataFormatError

POINTS = np.array(
    [[1.5, -2.25, 0.125, 0.5], [10.0, 3.0, -1.5, 0.0], [-4.0, 0.5, 2.0, 1.0]], dtype=np.float32
)

PCD_HEADER = """# .PCD v0.7 - Point Cloud Data file format
VERSION 0.7
FIELDS x y z intensity ring _
SIZE 4 4 4 4 2 1
TYPE F F F F U U
COUNT 1 1 1 1 1 2
WIDTH 3
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS 3
DATA {mode}
"""

PLY_HEADER = """ply
format {mode} 1.0
comment written by hand, as Open3D writes a point cloud
element vertex 3
property float x
property float y
property float z
property uchar red
property float intensity
element face 0
property list uchar int vertex_indices
end_header
"""


def test_bin(tmp_path: Path) -> None:
    path = tmp_path / "000001.bin"
    POINTS.astype("<f4").tofile(path)
    np.testing.assert_array_equal(read_scan(path), POINTS)


def test_pcd_binary_with_padding_and_extra_fields(tmp_path: Path) -> None:
    record = np.dtype(
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<f4"), ("ring", "<u2"), ("pad", "u1", 2)]
    )
    rows = np.zeros(3, dtype=record)
    for k, name in enumerate("xyzi"):
        rows[name] = POINTS[:, k]
    rows["ring"] = [3, 7, 9]
    path = tmp_path / "scan.pcd"
    path.write_bytes(PCD_HEADER.format(mode="binary").encode() + rows.tobytes())
    np.testing.assert_array_equal(read_scan(path), POINTS)


def test_pcd_ascii_drops_nan_rows(tmp_path: Path) -> None:
    body = "".join(" ".join(f"{v:g}" for v in row) + " 3 0 0\n" for row in POINTS)
    body += "nan nan nan 0 0 0 0\n"
    header = PCD_HEADER.format(mode="ascii").replace("POINTS 3", "POINTS 4")
    path = tmp_path / "scan.pcd"
    path.write_text(header.replace("WIDTH 3", "WIDTH 4") + body)
    with pytest.warns(CowinDataWarning, match="dropped 1 points"):
        points = read_scan(path)
    np.testing.assert_array_equal(points, POINTS)


def test_lzf_literals_and_back_references() -> None:
    assert lzf_decompress(b"\x02abc\x20\x02", 6) == b"abcabc"  # 3 bytes from 3 back
    assert lzf_decompress(b"\x00a\x60\x00", 6) == b"aaaaaa"  # overlapping: 5 bytes from 1 back
    with pytest.raises(ValueError, match="header says"):
        lzf_decompress(b"\x00a", 2)


def test_pcd_binary_compressed(tmp_path: Path) -> None:
    header = "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
    header += "WIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary_compressed\n"
    raw = np.ascontiguousarray(POINTS.T).tobytes()  # PCL stores the fields one after another
    packed = b"".join(bytes([len(raw[k : k + 32]) - 1]) + raw[k : k + 32] for k in range(0, 48, 32))
    sizes = np.array([len(packed), len(raw)], dtype="<u4").tobytes()
    path = tmp_path / "scan.pcd"
    path.write_bytes(header.encode() + sizes + packed)
    np.testing.assert_array_equal(read_scan(path), POINTS)


def test_ply_binary_little_endian_and_ascii(tmp_path: Path) -> None:
    record = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("i", "<f4")])
    rows = np.zeros(3, dtype=record)
    for k, name in enumerate("xyz"):
        rows[name] = POINTS[:, k]
    rows["i"] = POINTS[:, 3]
    binary = tmp_path / "scan.ply"
    binary.write_bytes(PLY_HEADER.format(mode="binary_little_endian").encode() + rows.tobytes())
    np.testing.assert_array_equal(read_scan(binary), POINTS)
    ascii_file = tmp_path / "scan_ascii.ply"
    body = "".join(f"{x:g} {y:g} {z:g} 200 {i:g}\n" for x, y, z, i in POINTS)
    ascii_file.write_text(PLY_HEADER.format(mode="ascii") + body)
    np.testing.assert_array_equal(read_scan(ascii_file), POINTS)


def test_npy_plain_wide_and_structured(tmp_path: Path) -> None:
    np.save(tmp_path / "three.npy", POINTS[:, :3].astype(np.float64))
    xyz = read_scan(tmp_path / "three.npy")
    np.testing.assert_array_equal(xyz[:, :3], POINTS[:, :3])
    assert (xyz[:, 3] == 0).all()  # no intensity stored
    np.save(tmp_path / "five.npy", np.concatenate([POINTS, np.ones((3, 1), np.float32)], axis=1))
    np.testing.assert_array_equal(read_scan(tmp_path / "five.npy"), POINTS)
    structured = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
    for k, name in enumerate(("x", "y", "z", "intensity")):
        structured[name] = POINTS[:, k]
    np.save(tmp_path / "named.npy", structured)
    np.testing.assert_array_equal(read_scan(tmp_path / "named.npy"), POINTS)


@pytest.mark.parametrize(
    ("name", "content", "problem"),
    [
        ("a.xyz", b"1 2 3", "unknown scan format"),
        ("a.bin", b"\0" * 15, "not a multiple of 16"),
        ("a.npy", b"not numpy", "not a readable .npy"),
        ("a.pcd", b"VERSION 0.7\nFIELDS x y z\n", "no 'data' line"),
        ("b.pcd", PCD_HEADER.format(mode="binary").encode() + b"\0" * 10, "binary data holds"),
        ("c.pcd", PCD_HEADER.format(mode="binary_compressed").encode(), "no size words"),
        ("d.pcd", PCD_HEADER.format(mode="ascii").encode() + b"1 2 3\n", "ascii data has 1 rows"),
        ("e.pcd", b"FIELDS a b\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n", "no x/y/z field"),
        ("a.ply", b"ply\nformat binary_middle_endian 1.0\nend_header\n", "PLY format"),
        ("b.ply", b"plx\nend_header\n", "not a PLY file"),
        ("c.ply", PLY_HEADER.format(mode="binary_little_endian").encode(), "too short"),
    ],
)
def test_bad_files_are_one_line(tmp_path: Path, name: str, content: bytes, problem: str) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DataFormatError, match=problem) as caught:
        read_scan(path)
    assert "\n" not in str(caught.value) and str(path) in str(caught.value)


def test_scan_folder_and_transform(tmp_path: Path) -> None:
    POINTS.tofile(tmp_path / "b.bin")
    np.save(tmp_path / "a.npy", POINTS)
    (tmp_path / "notes.txt").write_text("not a scan")
    assert [p.name for p in scan_files(tmp_path)] == ["a.npy", "b.bin"]
    matrix_file = tmp_path / "T.txt"
    matrix_file.write_text("0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n")  # +90 deg about z, then shift
    moved = transform_points(POINTS, read_transform(matrix_file))
    np.testing.assert_allclose(moved[0], [1 + 2.25, 2 + 1.5, 3.125, 0.5])
    matrix_file.write_text("1 0 0\n0 1 0\n")
    with pytest.raises(DataFormatError, match="16 finite numbers"):
        read_transform(matrix_file)
    matrix_file.write_text("")
    with pytest.raises(DataFormatError, match="empty"):
        read_transform(matrix_file)
