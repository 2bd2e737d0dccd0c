"""The on-disk cache of a sequence's footprint aggregation, and the boundary-completion table.

A sequence is aggregated once (`cowin.data.completion.build_completion`) and cached as one ``.npz``
in ``cache_dir`` (default ``$COWIN_CACHE/semantickitti``, else ``~/.cache/cowin/semantickitti``;
never the dataset folder, which may be read-only). The file is named ``<sequence>-<hash>.npz``,
where the hash covers the sequence path, the name, size and mtime of every scan, label, pose and
calibration file, the aggregation config and the cache format version, so any change of the inputs
selects a new file. Writes are atomic (temporary file in the same folder, then ``os.replace``);
reads are validated, and a corrupt or mismatching file is rebuilt with a warning.
"""

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cowin.data.completion import CompletionConfig, SequenceCompletion, build_completion
from cowin.data.semantickitti_io import (
    VEHICLE_NAMES,
    key_name,
    scan_ids,
    sequence_dir,
    sequence_poses,
)
from cowin.errors import warn_data
from cowin.geometry import polygon_area
from cowin.validate import MAX_COORDINATE_M

CACHE_VERSION = 1
_STALE_S = 600.0  # a temporary older than this belongs to a writer that was killed
_ARRAYS = (
    "version",
    "signature",
    "scan_ids",
    "keys",
    "dynamic",
    "num_points",
    "z_ranges",
    "has_footprint",
    "fp_offsets",
    "fp_vertices",
    "obs_object",
    "obs_scan",
    "obs_points",
    "obs_area",
)


def default_cache_dir() -> Path:
    """``$COWIN_CACHE/semantickitti``, else ``~/.cache/cowin/semantickitti``."""
    base = os.environ.get("COWIN_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "cowin") / "semantickitti"


def _file_entries(seq_dir: Path) -> list[tuple[str, int, int]]:
    """(relative name, size, mtime_ns) of every input file of the aggregation."""
    files = [seq_dir / "poses.txt", seq_dir / "calib.txt"]
    for folder, suffix in (("velodyne", ".bin"), ("labels", ".label")):
        files += sorted((seq_dir / folder).glob(f"*{suffix}"))
    entries = []
    for path in files:
        stat = path.stat() if path.is_file() else None
        size, mtime = (stat.st_size, stat.st_mtime_ns) if stat else (-1, -1)
        entries.append((str(path.relative_to(seq_dir)), size, mtime))
    return entries


def cache_signature(seq_dir: Path, config: CompletionConfig) -> str:
    """SHA-256 over the inputs, the config and the cache version."""
    payload = {
        "version": CACHE_VERSION,
        "sequence": str(seq_dir.resolve()),
        "config": dataclasses.asdict(config),
        "files": _file_entries(seq_dir),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _to_arrays(completion: SequenceCompletion, signature: str) -> dict[str, np.ndarray]:
    has = np.array([fp is not None for fp in completion.footprints], dtype=bool)
    polygons = [fp for fp in completion.footprints if fp is not None]
    sizes = [0] + [len(fp) for fp in polygons]
    return {
        "version": np.array(CACHE_VERSION),
        "signature": np.array(signature),
        "scan_ids": np.array(completion.scan_ids, dtype=str),
        "keys": completion.keys,
        "dynamic": completion.dynamic,
        "num_points": completion.num_points,
        "z_ranges": completion.z_ranges,
        "has_footprint": has,
        "fp_offsets": np.cumsum(sizes).astype(np.int64),
        "fp_vertices": np.concatenate(polygons) if polygons else np.zeros((0, 2)),
        "obs_object": completion.obs_object,
        "obs_scan": completion.obs_scan,
        "obs_points": completion.obs_points,
        "obs_area": completion.obs_area,
    }


def _clear_stale(path: Path) -> None:
    """Remove temporaries of ``path`` left by killed writers (older than `_STALE_S`).

    Younger ones may belong to a writer still running (another process on the same sequence).
    """
    now = time.time()
    for stale in path.parent.glob(f"{path.stem}*.tmp"):
        with contextlib.suppress(OSError):  # gone already, or not ours to remove
            if now - stale.stat().st_mtime > _STALE_S:
                stale.unlink()


def write_cache(path: Path, completion: SequenceCompletion, signature: str) -> None:
    """Write atomically: a temporary file in the target folder, then ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _clear_stale(path)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **_to_arrays(completion, signature))
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o644)  # mkstemp makes 0600; a cache may be shared between users
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def _check_content(arrays: dict[str, np.ndarray]) -> None:
    """The values themselves, after the signature matched: a file with the right signature can
    still hold garbage (a damaged disk, a bug of an older writer, a hand edit)."""
    numeric = ("keys", "num_points", "obs_object", "obs_scan", "obs_points")
    if any(arrays[name].dtype.kind not in "iu" for name in numeric):
        raise ValueError("integer arrays of another type")
    has = arrays["has_footprint"].astype(bool)
    vertices, z_ranges = arrays["fp_vertices"], arrays["z_ranges"]
    if vertices.ndim != 2 or vertices.shape[1] != 2 or vertices.dtype.kind != "f":
        raise ValueError("footprint vertices are not (V, 2) numbers")
    with np.errstate(invalid="ignore"):  # NaN compares False: caught as out of range
        if not (np.abs(vertices) <= MAX_COORDINATE_M).all():
            raise ValueError("footprint vertices are not finite or out of range")
        if not (np.abs(z_ranges[has]) <= MAX_COORDINATE_M).all():
            raise ValueError("z ranges of footprints are not finite or out of range")
        if not (arrays["obs_area"] >= 0).all() or not np.isfinite(arrays["obs_area"]).all():
            raise ValueError("observed areas are not finite and >= 0")
    keys = arrays["keys"].astype(np.int64)
    if len(keys) and not (np.isin(keys >> 16, list(VEHICLE_NAMES)) & ((keys & 0xFFFF) > 0)).all():
        raise ValueError("unknown class ids or instance 0 in the keys")


def _from_arrays(arrays: dict[str, np.ndarray]) -> SequenceCompletion:
    """Rebuild the aggregation; any inconsistency raises ValueError."""
    keys, has = arrays["keys"], arrays["has_footprint"]
    offsets, vertices = arrays["fp_offsets"], arrays["fp_vertices"]
    num_objects = len(keys)
    if (
        len(has) != num_objects
        or len(offsets) != int(has.sum()) + 1
        or offsets[-1] != len(vertices)
    ):
        raise ValueError("footprint arrays disagree")
    if np.any(np.diff(offsets) < 3) or arrays["z_ranges"].shape != (num_objects, 2):
        raise ValueError("bad footprint sizes or z ranges")
    obs = [arrays[name] for name in ("obs_object", "obs_scan", "obs_points", "obs_area")]
    if len({len(a) for a in obs}) != 1:
        raise ValueError("observation arrays disagree")
    if len(obs[0]) and (obs[0].min() < 0 or obs[0].max() >= num_objects):
        raise ValueError("observation object index out of range")
    if len(obs[1]) and (obs[1].min() < 0 or obs[1].max() >= len(arrays["scan_ids"])):
        raise ValueError("observation scan index out of range")
    _check_content(arrays)
    polygons = iter(np.split(vertices, offsets[1:-1]))
    return SequenceCompletion(
        scan_ids=tuple(str(s) for s in arrays["scan_ids"]),
        keys=keys.astype(np.int64),
        dynamic=arrays["dynamic"].astype(bool),
        num_points=arrays["num_points"].astype(np.int64),
        footprints=tuple(next(polygons).astype(np.float64) if h else None for h in has),
        z_ranges=arrays["z_ranges"].astype(np.float64),
        obs_object=obs[0].astype(np.int64),
        obs_scan=obs[1].astype(np.int64),
        obs_points=obs[2].astype(np.int64),
        obs_area=obs[3].astype(np.float64),
    )


def read_cache(path: Path, signature: str) -> SequenceCompletion:
    """Read and validate a cache file; raises ValueError (or an OS/zip error) if it is unusable."""
    # Our own handle: np.load leaks its file when the zip directory is unreadable.
    with path.open("rb") as handle, np.load(handle, allow_pickle=False) as npz:
        missing = [name for name in _ARRAYS if name not in npz.files]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        arrays = {name: npz[name] for name in _ARRAYS}
    if int(arrays["version"]) != CACHE_VERSION or str(arrays["signature"]) != signature:
        raise ValueError("version or signature mismatch")
    return _from_arrays(arrays)


def load_completion(
    root: str | Path,
    sequence: str,
    *,
    cache_dir: str | Path | None = None,
    config: CompletionConfig | None = None,
    progress: bool | None = None,
) -> SequenceCompletion:
    """The aggregation of ``root/sequences/<sequence>``, from the cache or built (and cached).

    ``progress``: a progress bar on stderr while it is built (None: only on a terminal).
    """
    config = config or CompletionConfig()
    seq_dir = sequence_dir(root, sequence)
    ids = scan_ids(seq_dir)
    signature = cache_signature(seq_dir, config)
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"{sequence}-{signature[:16]}.npz"
    if path.is_file():
        try:
            return read_cache(path, signature)
        except Exception as exc:  # any unreadable cache is rebuilt, never trusted
            reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
            warn_data(f"{path}: corrupt completion cache ({reason}); rebuilding")
    poses = sequence_poses(seq_dir, ids)
    completion = build_completion(seq_dir, ids, poses, config, progress=progress)
    try:
        write_cache(path, completion, signature)
    except OSError as exc:
        warn_data(f"{path}: cannot write the completion cache ({exc}); continuing without it")
    return completion


@dataclass(frozen=True, kw_only=True)
class CompletionRow:
    """One static object in one scan: observed vs complete footprint area (world x-y, m^2)."""

    key: str
    scan: str
    num_points: int
    observed_area: float
    complete_area: float
    ratio: float


def completion_rows(completion: SequenceCompletion) -> list[CompletionRow]:
    """Rows for every observation of an object that has a complete footprint."""
    areas = [abs(polygon_area(fp)) if fp is not None else 0.0 for fp in completion.footprints]
    rows = []
    for m, s, n, observed in zip(
        completion.obs_object,
        completion.obs_scan,
        completion.obs_points,
        completion.obs_area,
        strict=True,
    ):
        complete = areas[m]
        if completion.footprints[m] is None or complete <= 0:
            continue
        rows.append(
            CompletionRow(
                key=key_name(int(completion.keys[m])),
                scan=completion.scan_ids[s],
                num_points=int(n),
                observed_area=float(observed),
                complete_area=complete,
                ratio=float(observed) / complete,
            )
        )
    return rows


def completion_table(
    root: str | Path,
    sequence: str,
    *,
    cache_dir: str | Path | None = None,
    config: CompletionConfig | None = None,
) -> list[CompletionRow]:
    """Per static object and scan, observed/complete area (the §4.4 boundary-completion input)."""
    return completion_rows(load_completion(root, sequence, cache_dir=cache_dir, config=config))
