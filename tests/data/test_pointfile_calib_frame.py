"""Point files, the KITTI calibration and the Frame container."""

from pathlib import Path

import numpy as np
import pytest

from cowin.data.calib import KittiCalib
from cowin.data.frame import Frame, Instance
from cowin.data.pointfile import read_bin_points, write_bin_points
from cowin.errors import CowinDataWarning, DataFormatError

CALIB_ROWS = {  # KITTI object frame 000000's calibration, as distributed
    "P0": "7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.728540e+02 0 0 0 1 0",
    "P1": "7.215377e+02 0 6.095593e+02 -3.875744e+02 0 7.215377e+02 1.728540e+02 0 0 0 1 0",
    "P2": "7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 "
    "0 0 1 2.745884e-03",
    "P3": "7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.728540e+02 2.199936e+00 "
    "0 0 1 2.729905e-03",
    "R0_rect": "9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 "
    "-4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01",
    "Tr_velo_to_cam": "7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 "
    "7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01",
    "Tr_imu_to_velo": "9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 "
    "9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01",
}
CALIB_TEXT = "".join(f"{key}: {values}\n" for key, values in CALIB_ROWS.items())


def test_bin_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    points = rng.normal(size=(100, 4)).astype(np.float32)
    write_bin_points(tmp_path / "a.bin", points)
    assert (tmp_path / "a.bin").stat().st_size == 1600
    assert np.array_equal(read_bin_points(tmp_path / "a.bin"), points)


def test_bin_size_not_multiple_of_16(tmp_path: Path) -> None:
    path = tmp_path / "bad.bin"
    path.write_bytes(b"\0" * 20)
    with pytest.raises(DataFormatError, match=r"bad\.bin: size 20 bytes is not a multiple of 16"):
        read_bin_points(path)
    with pytest.raises(DataFormatError, match="not found"):
        read_bin_points(tmp_path / "missing.bin")


def test_non_finite_points_dropped_with_count(tmp_path: Path) -> None:
    points = np.ones((5, 4), dtype=np.float32)
    points[1, 0] = np.nan
    points[3, 2] = np.inf
    write_bin_points(tmp_path / "nan.bin", points)
    with pytest.warns(CowinDataWarning, match="dropped 2 points"):
        kept = read_bin_points(tmp_path / "nan.bin")
    assert len(kept) == 3
    assert len(read_bin_points(tmp_path / "nan.bin", drop_non_finite=False)) == 5


def test_calib_parse_project_and_invert(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(CALIB_TEXT)
    calib = KittiCalib.from_file(path)
    points = rng.uniform(5, 30, (20, 3))
    assert np.allclose(calib.rect_to_lidar(calib.lidar_to_rect(points)), points)
    # LiDAR x forward becomes camera z (depth); LiDAR y left becomes camera -x.
    rect = calib.lidar_to_rect(np.array([[10.0, 0, 0], [10.0, 1.0, 0]]))
    assert rect[0, 2] == pytest.approx(10.0, abs=0.4) and rect[1, 0] < rect[0, 0]
    uv, depth = calib.lidar_to_image(np.array([[10.0, 0, 0]]))
    assert depth[0] > 0 and 0 < uv[0, 0] < 1242 and 0 < uv[0, 1] < 375
    path.write_text(calib.to_text())
    again = KittiCalib.from_file(path)
    assert np.allclose(again.P2, calib.P2) and np.allclose(again.extra["P0"], calib.extra["P0"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("P2: 1 2 3\n", "P2 needs 12 finite values"),
        ("Foo: 1\n", "unknown calibration entry"),
        ("P2: " + "x " * 12 + "\n", "non-number"),
        ("P2: " + "1 " * 12 + "\n", "missing calibration entries R0_rect, Tr_velo_to_cam"),
    ],
)
def test_calib_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=message):
        KittiCalib.from_file(path)


def test_calib_that_is_not_text(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_bytes(b"\xb5\xff\x00\x01")  # not UTF-8: a DataFormatError, not UnicodeDecodeError
    with pytest.raises(DataFormatError, match="line 1: unknown calibration entry"):
        KittiCalib.from_file(path)


def test_instance_visibility_and_frame_boxes() -> None:
    square = np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]])
    half = np.array([[0.0, 0], [2, 0], [2, 1], [0, 1]])
    inst = Instance(
        class_name="Car",
        box=np.array([1.0, 1, 0, 2, 2, 1.5, 0]),
        footprint=square,
        footprint_kind="complete",
        point_indices=np.arange(3),
        observed_footprint=half,
    )
    assert inst.visibility == pytest.approx(0.5) and inst.num_points == 3
    frame = Frame(frame_id="0", points=np.zeros((0, 4), dtype=np.float32), instances=(inst,))
    assert frame.boxes.shape == (1, 7)
    assert Frame(frame_id="1", points=np.zeros((0, 4), dtype=np.float32)).boxes.shape == (0, 7)
