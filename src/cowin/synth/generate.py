"""Generate a synthetic dataset on disk (the library side of ``cowin generate``).

Scenes are independent: each is seeded from ``(seed, index)`` and written by one task, so the files
are byte-identical whatever the number of worker processes. Scans stream to disk one at a time,
so memory stays flat however many scans are generated.
"""

import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cowin.errors import CowinError
from cowin.synth.sequence import SynthConfig, generate_sequence
from cowin.synth.writers import SemanticKittiWriter, write_kitti_scan, write_kitti_splits

Format = Literal["kitti", "semantickitti"]
_OWNED = {"kitti": ("training", "ImageSets"), "semantickitti": ("sequences",)}


@dataclass(frozen=True, kw_only=True)
class GenerateJob:
    """What to generate: ``scenes`` scenes of ``scans`` scans each (KITTI: frames numbered on)."""

    format: Format
    out: Path
    scenes: int
    scans: int
    seed: int
    config: SynthConfig = field(default_factory=SynthConfig)

    def check(self) -> None:
        if self.scenes < 1:
            raise CowinError(f"the number of scenes/sequences must be >= 1, got {self.scenes}")
        if self.scans < 1:
            raise CowinError(f"--scans-per-sequence must be >= 1, got {self.scans}")
        if self.format == "semantickitti" and self.scenes > 100:
            raise CowinError(f"SemanticKITTI sequences are numbered 00-99; {self.scenes} asked")
        if self.format == "kitti" and self.scenes * self.scans > 1_000_000:
            raise CowinError("KITTI frame ids have 6 digits: at most 1,000,000 frames")
        if not 0 <= self.seed < 2**63:
            raise CowinError(f"--seed must lie in [0, 2^63), got {self.seed}")


def prepare_output(out: Path, fmt: Format, overwrite: bool) -> None:
    """Refuse a non-empty folder unless ``overwrite``; then clear only the layout's own folders."""
    if out.exists() and not out.is_dir():
        raise CowinError(f"{out}: exists and is not a folder")
    try:
        if out.is_dir() and any(out.iterdir()):
            if not overwrite:
                raise CowinError(
                    f"{out}: output folder is not empty (pass --overwrite to replace it)"
                )
            for name in _OWNED[fmt]:
                if (out / name).is_dir():
                    shutil.rmtree(out / name)
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:  # a parent that is a file, no permission, a read-only disk, ...
        raise CowinError(f"{out}: cannot create the output folder: {err.strerror}") from None


def write_scene(job: GenerateJob, index: int, on_scan: Callable[[], None] | None = None) -> int:
    """Generate and write scene ``index``; returns the number of scans written."""
    count = 0
    if job.format == "kitti":
        for k, scan in enumerate(generate_sequence(job.seed, index, job.scans, job.config)):
            write_kitti_scan(job.out, f"{index * job.scans + k:06d}", scan)
            count += 1
            if on_scan:
                on_scan()
        return count
    sequence = f"{index:02d}"
    writer = SemanticKittiWriter(job.out, sequence)
    for scan in generate_sequence(job.seed, index, job.scans, job.config, sequence=sequence):
        writer.add(scan)
        count += 1
        if on_scan:
            on_scan()
    writer.close()
    return count


def _write_scene_task(job: GenerateJob, index: int) -> int:
    return write_scene(job, index)


def check_workers(workers: int) -> None:
    if workers < 1:
        raise CowinError(f"--workers must be >= 1, got {workers}")


def generate_dataset(job: GenerateJob, *, workers: int = 1, progress: bool = True) -> int:
    """Write the whole dataset of ``job`` (the output folder must be prepared); returns scans."""
    from tqdm import tqdm

    job.check()
    check_workers(workers)
    total = job.scenes * job.scans
    written = 0
    with tqdm(total=total, unit="scan", disable=not progress, desc="generate") as bar:
        if workers == 1:
            for index in range(job.scenes):
                written += write_scene(job, index, on_scan=lambda: bar.update(1))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(_write_scene_task, job, i) for i in range(job.scenes)]
                for future in futures:
                    count = future.result()
                    written += count
                    bar.update(count)
    if job.format == "kitti":
        write_kitti_splits(job.out, [f"{i:06d}" for i in range(total)], job.scans)
    return written
