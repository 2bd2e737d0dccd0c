"""A completion cache entry is validated after its signature and rebuilt on failure (issue 12)."""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from cowin.data.completion_cache import load_completion
from cowin.data.semantickitti import write_calib, write_poses
from cowin.data.semantickitti_io import camera_poses, write_scan
from cowin.errors import CowinDataWarning

TR = np.array([[0.0, -1, 0, 0.01], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1]])


def _sequence(root: Path) -> None:
    """Two scans of one parked car (class 10, instance 7) on a ground patch."""
    seq = root / "sequences" / "00"
    rng = np.random.default_rng(0)
    for i in range(2):
        car = rng.normal([8.0, 2.0, -1.0], [1.0, 0.5, 0.3], (60, 3))
        ground = rng.uniform([-10, -10, -2], [10, 10, -1.8], (60, 3))
        points = np.c_[np.concatenate([car, ground]), rng.uniform(0, 1, 120)]
        labels = (np.r_[np.full(60, 7), np.zeros(60)].astype(np.uint32) << 16) | np.r_[
            np.full(60, 10), np.full(60, 40)
        ].astype(np.uint32)
        write_scan(seq, f"{i:06d}", points.astype(np.float32), labels)
    write_poses(seq / "poses.txt", camera_poses(np.stack([np.eye(4)] * 2), TR))
    write_calib(seq / "calib.txt", {"P0": np.eye(4), "Tr": TR})


@pytest.fixture
def cached(tmp_path: Path) -> tuple[Path, Path]:
    _sequence(tmp_path / "data")
    load_completion(tmp_path / "data", "00", cache_dir=tmp_path / "cache")
    (path,) = (tmp_path / "cache").glob("00-*.npz")
    return tmp_path / "data", path


def _rewrite(path: Path, **changes: np.ndarray) -> None:
    with np.load(path) as npz:
        arrays = {key: npz[key] for key in npz.files} | changes
    with path.open("wb") as handle:  # np.savez on a name would append ".npz"
        np.savez(handle, **arrays)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda a: {"fp_vertices": a["fp_vertices"] * np.nan}, "not finite or out of range"),
        (lambda a: {"fp_vertices": a["fp_vertices"] * 1e300}, "not finite or out of range"),
        (lambda a: {"keys": (a["keys"] & 0xFFFF) | (99 << 16)}, "unknown class ids"),
        (lambda a: {"obs_area": -a["obs_area"] - 1}, "observed areas"),
    ],
)
def test_bad_content_with_a_valid_signature_is_rebuilt(cached, change, reason) -> None:
    root, path = cached
    with np.load(path) as npz:
        good = {key: npz[key] for key in npz.files}
    _rewrite(path, **change(good))
    with pytest.warns(CowinDataWarning, match=f"corrupt completion cache .*{reason}"):
        rebuilt = load_completion(root, "00", cache_dir=path.parent)
    assert np.isfinite(rebuilt.footprints[0]).all()
    with np.load(path) as npz:  # and the file itself was replaced by a good one
        np.testing.assert_array_equal(npz["keys"], good["keys"])


def test_stale_temporaries_are_removed(cached) -> None:
    root, path = cached
    stale, young = path.parent / f"{path.stem}abc.tmp", path.parent / f"{path.stem}def.tmp"
    stale.write_bytes(b"partial")
    young.write_bytes(b"partial")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    path.unlink()
    load_completion(root, "00", cache_dir=path.parent)
    assert not stale.exists()
    assert young.exists()  # may belong to a writer that is still running
