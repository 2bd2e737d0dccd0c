"""The CLI's promise: bad input ends in one ``error:`` line and exit 2; warnings are one line."""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cowin.cli import app

CALIB = (
    "P2: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.728540e+02 2.163791e-01 "
    "0 0 1 2.745884e-03\n"
    "R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 "
    "-4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01\n"
    "Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 "
    "7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 "
    "-2.717806e-01\n"
)
CAR = "Car 0.00 0 -1.57 599.41 156.40 629.75 189.25 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59"
DONTCARE = "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10"


def _kitti(root: Path, points: np.ndarray | None = None) -> Path:
    training = root / "training"
    for folder in ("velodyne", "label_2", "calib"):
        (training / folder).mkdir(parents=True, exist_ok=True)
    if points is None:
        points = np.random.default_rng(0).uniform(0, 40, (200, 4))
    points.astype("<f4").tofile(training / "velodyne" / "000000.bin")
    (training / "label_2" / "000000.txt").write_text(CAR + "\n")
    (training / "calib" / "000000.txt").write_text(CALIB)
    return root


def _one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


@pytest.mark.parametrize(
    "args",
    [
        ["inspect", "--format", "nuscenes", "--root", ".", "--frame", "0"],
        ["inspect", "--format", "kitti", "--root", ".", "--frame", "0", "--cell-size", "0"],
        ["inspect", "--format", "kitti"],
        ["evaluate", "kitti", "--bogus"],
        ["bogus-command"],
    ],
)
def test_usage_errors_are_one_line(args: list[str]) -> None:
    line = _one_error_line(CliRunner().invoke(app, args))
    assert "--help" in line


def test_unreadable_config_is_one_line(tmp_path: Path) -> None:
    line = _one_error_line(CliRunner().invoke(app, ["model-info", "--config", str(tmp_path)]))
    assert str(tmp_path) in line


@pytest.mark.filterwarnings("default::cowin.errors.CowinDataWarning")
def test_nan_point_warning_is_one_line_naming_the_file(tmp_path: Path) -> None:
    points = np.random.default_rng(0).uniform(0, 40, (200, 4))
    points[:3, 0] = np.nan
    root = _kitti(tmp_path, points)
    args = ["inspect", "--format", "kitti", "--root", str(root), "--frame", "000000"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert result.stderr.strip().splitlines() == [
        f"warning: {root}/training/velodyne/000000.bin: dropped 3 points with NaN or Inf values"
    ]


@pytest.mark.filterwarnings("default::cowin.errors.CowinDataWarning")
def test_empty_scan_is_not_silent(tmp_path: Path) -> None:
    root = _kitti(tmp_path, np.zeros((0, 4)))
    args = ["inspect", "--format", "kitti", "--root", str(root), "--frame", "000000"]
    result = CliRunner().invoke(app, args)
    assert "empty point file (0 points)" in result.stderr


def _evaluate(root: Path, *extra: str):
    args = ["evaluate", "kitti", "--gt-root", str(root / "training"), "--pred-dir",
            str(root / "pred"), *extra]  # fmt: skip
    return CliRunner().invoke(app, args)


def test_header_counts_no_dontcare_and_no_gt_is_na(tmp_path: Path) -> None:
    root = _kitti(tmp_path)
    (root / "pred").mkdir()
    (root / "pred" / "000000.txt").write_text(f"{CAR} 0.9\n{DONTCARE} 0.1\n")
    result = _evaluate(root, "--classes", "Car,Pedestrian")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("1 frames, 1 detections\n")
    pedestrian = result.stdout.split("Pedestrian")[1]
    assert "n/a" in pedestrian and "0.00" not in pedestrian


def test_split_listing_a_frame_twice(tmp_path: Path) -> None:
    root = _kitti(tmp_path)
    (root / "pred").mkdir()
    split = tmp_path / "val.txt"
    split.write_text("000000\n000000\n")
    line = _one_error_line(_evaluate(root, "--split", str(split)))
    assert "frame '000000' is listed twice" in line


def test_missing_predictions_named_and_allowed(tmp_path: Path) -> None:
    root = _kitti(tmp_path)
    (root / "pred").mkdir()
    line = _one_error_line(_evaluate(root))
    assert "1 of 1 frames have no prediction file" in line
    result = _evaluate(root, "--allow-missing")
    assert result.exit_code == 0, result.output
    assert "(1 frames without a prediction file)" in result.stdout


def test_prediction_symlink_loop(tmp_path: Path) -> None:
    root = _kitti(tmp_path)
    (root / "pred").mkdir()
    (root / "pred" / "000000.txt").symlink_to(root / "pred" / "000000.txt")
    assert "cannot read" in _one_error_line(_evaluate(root, "--allow-missing"))
