"""The one file-opening path (`cowin.files`): OS errors, sizes and atomic writes (issue 12)."""

import errno
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cowin.data.calib import KittiCalib
from cowin.data.kitti import load_kitti_frame
from cowin.data.kitti_label import read_label_file
from cowin.data.pointfile import read_bin_points, write_bin_points
from cowin.data.semantickitti_io import read_calib, read_poses
from cowin.data.semantickitti_io import read_label_file as read_sk_labels
from cowin.errors import ConfigError, CowinDataWarning, DataFormatError
from cowin.eval.kitti import load_annos
from cowin.experiment import load_experiment
from cowin.files import (
    MAX_CONFIG_BYTES,
    check_file,
    read_text,
    relative_inside,
    require_finished,
    write_atomic,
    write_marker,
)
from cowin.records import read_frame


@pytest.fixture
def denied(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """A file whose opening fails with EACCES (monkeypatched: the tests may run as root)."""
    path = tmp_path / "denied.bin"
    path.write_bytes(b"\x00" * 32)
    real_open = Path.open

    def fake_open(self: Path, *args, **kwargs):
        if self.name == path.name:
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(Path, "open", fake_open)
    return path


@pytest.mark.parametrize(
    "read",
    [
        read_bin_points,
        read_label_file,
        KittiCalib.from_file,
        read_poses,
        read_calib,
        lambda p: read_sk_labels(p, 8),
        read_frame,
    ],
    ids=["bin", "kitti-label", "kitti-calib", "poses", "sk-calib", "sk-label", "npz"],
)
def test_unreadable_files_are_one_line(denied: Path, read) -> None:
    with pytest.raises(DataFormatError, match="Permission denied") as err:
        read(denied)
    assert str(denied) in str(err.value) and "\n" not in str(err.value)


def test_unreadable_config_is_a_config_error(denied: Path) -> None:
    with pytest.raises(ConfigError, match=r"denied\.bin: cannot read the config file"):
        load_experiment(denied)


def test_symlink_loop_and_folder(tmp_path: Path) -> None:
    loop = tmp_path / "loop.txt"
    loop.symlink_to(loop)
    with pytest.raises(DataFormatError, match="cannot read the label file"):
        read_label_file(loop)
    with pytest.raises(DataFormatError, match="not a regular file"):
        check_file(tmp_path, "point file")


def test_prediction_symlink_loop_is_not_no_detections(tmp_path: Path) -> None:
    """A looping prediction file used to read as "no detections"."""
    (tmp_path / "pred").mkdir()
    (tmp_path / "pred" / "000000.txt").symlink_to(tmp_path / "pred" / "000000.txt")
    with pytest.raises(DataFormatError, match=r"000000\.txt: cannot read"):
        load_annos(tmp_path / "pred", ["000000"], predictions=True)


def test_size_bound(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text("#" * (MAX_CONFIG_BYTES + 1))
    with pytest.raises(ConfigError, match="more than the 1048576 bytes a config file may hold"):
        load_experiment(path)


def test_non_utf8_text_is_replaced_not_raised(tmp_path: Path) -> None:
    path = tmp_path / "x.txt"
    path.write_bytes(b"Car \xff\xfe")
    assert "\ufffd" in read_text(path, "label file")


def test_empty_scan_warns(tmp_path: Path) -> None:
    path = tmp_path / "000000.bin"
    path.write_bytes(b"")
    with pytest.warns(CowinDataWarning, match="000000.bin: empty point file"):
        assert len(read_bin_points(path)) == 0


def test_write_atomic_leaves_old_or_new(tmp_path: Path) -> None:
    path = tmp_path / "a" / "scan.bin"
    write_bin_points(path, np.ones((4, 4), np.float32))
    write_atomic(path, b"\x00" * 32)
    assert path.read_bytes() == b"\x00" * 32
    assert [p.name for p in path.parent.iterdir()] == ["scan.bin"]  # no temporary left
    assert oct(path.stat().st_mode & 0o777) == "0o644"  # the default umask 022


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_get_the_mode_of_a_new_file(tmp_path: Path, umask: int) -> None:
    """Not mkstemp's 0600: what ``open`` would give under the process's umask."""
    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "a.txt", "x")
        (tmp_path / "plain.txt").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "a.txt").stat().st_mode == (tmp_path / "plain.txt").stat().st_mode


def test_killed_writer_leaves_no_prefix(tmp_path: Path) -> None:
    """SIGKILL in the middle of a large write: the target keeps its old content."""
    path = tmp_path / "scan.bin"
    path.write_bytes(b"old")
    code = (
        "import os, signal, sys\n"
        "from cowin import files\n"
        "real = os.replace\n"
        "def kill(*a):\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
        "os.replace = kill\n"
        f"files.write_atomic({str(path)!r}, b'x' * 10_000_000)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], check=False)
    assert run.returncode == -9
    assert path.read_bytes() == b"old"


def test_unfinished_marker_is_refused(tmp_path: Path) -> None:
    write_marker(tmp_path, finished=False, format="kitti")
    with pytest.raises(DataFormatError, match="did not finish"):
        require_finished(tmp_path)
    with pytest.raises(DataFormatError, match="did not finish"):
        load_kitti_frame(tmp_path, "000000")
    write_marker(tmp_path, finished=True, format="kitti")
    require_finished(tmp_path)
    (tmp_path / "cowin-generate.json").write_text("{garbage")
    with pytest.raises(DataFormatError, match="did not finish"):
        require_finished(tmp_path)
    os.remove(tmp_path / "cowin-generate.json")
    require_finished(tmp_path)  # a real dataset has no marker


def test_relative_inside_shortens_only_paths_under_the_root(tmp_path: Path) -> None:
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    assert relative_inside(root / "docs" / "a.json", root) == "docs/a.json"
    assert relative_inside(root / ".." / "repo" / "b.json", root) == "b.json"  # resolved first
    outside = tmp_path / "elsewhere" / "c.json"
    assert relative_inside(outside, root) == str(outside)  # as given
    assert relative_inside("relative/d.json", root) == "relative/d.json"  # the cwd is not the root
