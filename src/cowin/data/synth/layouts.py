"""How ``cowin generate`` writes the synthetic world in each on-disk layout (the format table's
writer column, `cowin.data.formats`).

A `LayoutWriter` knows the folders its layout owns (cleared by ``--overwrite``), its limits, how to
write one scene (KITTI and OpenPCDet's custom layout: frames numbered on; SemanticKITTI: a
sequence; Waymo: a segment) and what to write once every scene is there (``ImageSets``).
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cowin.data.custom import write_custom_sample
from cowin.data.synth.sequence import generate_sequence
from cowin.data.synth.waymo_writer import (
    COMPONENTS,
    MAX_FRAMES,
    MAX_SEGMENTS,
    STAGING,
    write_waymo_segment,
)
from cowin.data.synth.writers import SemanticKittiWriter, write_kitti_scan, write_kitti_splits
from cowin.errors import CowinError

if TYPE_CHECKING:
    from cowin.data.synth.generate import GenerateJob

OnScan = Callable[[], None] | None


@dataclass(frozen=True, kw_only=True)
class Limit:
    """What a layout's names can number: ``count(job) <= most``, else ``message``."""

    count: Callable[["GenerateJob"], int]
    most: int
    message: str  # formatted with the job's count as ``asked``


@dataclass(frozen=True, kw_only=True)
class LayoutWriter:
    """One layout's side of ``cowin generate``."""

    owned: tuple[str, ...]  # the top-level folders it writes
    scenes_option: str  # what the layout calls a scene, as a command-line option
    scans_option: str  # ... and the scans of one
    default_scans: int  # scans per scene when none is given
    limits: tuple[Limit, ...]
    write_scene: Callable[["GenerateJob", int, OnScan], int]
    finish: Callable[["GenerateJob", int], None]

    def check(self, job: "GenerateJob") -> None:
        """The job's counts: at least one of each, within this layout's limits (one line)."""
        if job.scenes < 1:
            raise CowinError(f"{self.scenes_option} must be >= 1, got {job.scenes}")
        if job.scans < 1:
            raise CowinError(f"{self.scans_option} must be >= 1, got {job.scans}")
        for limit in self.limits:
            if limit.count(job) > limit.most:
                raise CowinError(limit.message.format(asked=limit.count(job)))


def _six_digit_frame_ids(what: str) -> Limit:
    """The bound of a layout that numbers every frame of the run with 6 digits."""
    return Limit(
        count=lambda job: job.scenes * job.scans,
        most=1_000_000,
        message=f"{what} have 6 digits: at most 1,000,000 frames",
    )


def _scenes(job: "GenerateJob") -> int:
    return job.scenes


def _scans(job: "GenerateJob") -> int:
    return job.scans


def _kitti_scene(job: "GenerateJob", index: int, on_scan: OnScan) -> int:
    count = 0
    for k, scan in enumerate(generate_sequence(job.seed, index, job.scans, job.config)):
        write_kitti_scan(job.out, f"{index * job.scans + k:06d}", scan)
        count += 1
        if on_scan:
            on_scan()
    return count


def _kitti_finish(job: "GenerateJob", total: int) -> None:
    write_kitti_splits(job.out, [f"{i:06d}" for i in range(total)], job.scans)


def _custom_scene(job: "GenerateJob", index: int, on_scan: OnScan) -> int:
    """OpenPCDet's custom layout: every object with a point, under its own class name."""
    count = 0
    for k, scan in enumerate(generate_sequence(job.seed, index, job.scans, job.config)):
        labelled = [inst for inst in scan.frame.instances if inst.num_points > 0]
        boxes = np.array([inst.box for inst in labelled]).reshape(-1, 7)
        names = tuple(inst.class_name for inst in labelled)
        write_custom_sample(
            job.out, f"{index * job.scans + k:06d}", scan.frame.points, boxes, names
        )
        count += 1
        if on_scan:
            on_scan()
    return count


def _semantickitti_scene(job: "GenerateJob", index: int, on_scan: OnScan) -> int:
    sequence = f"{index:02d}"
    writer = SemanticKittiWriter(job.out, sequence)
    count = 0
    for scan in generate_sequence(job.seed, index, job.scans, job.config, sequence=sequence):
        writer.add(scan)
        count += 1
        if on_scan:
            on_scan()
    writer.close()
    return count


def _waymo_scene(job: "GenerateJob", index: int, on_scan: OnScan) -> int:
    return write_waymo_segment(
        job.out, job.seed, index, job.scans, job.config, job.rig, on_frame=on_scan
    )


def _waymo_finish(job: "GenerateJob", total: int) -> None:
    (job.out / STAGING).rmdir()  # every segment moved its files into place


LAYOUT_WRITERS: dict[str, LayoutWriter] = {
    "kitti": LayoutWriter(
        owned=("training", "ImageSets"),
        scenes_option="--scenes",
        scans_option="--scans-per-sequence",
        default_scans=1,
        limits=(_six_digit_frame_ids("KITTI frame ids"),),
        write_scene=_kitti_scene,
        finish=_kitti_finish,
    ),
    "custom": LayoutWriter(
        owned=("points", "labels", "ImageSets"),
        scenes_option="--scenes",
        scans_option="--scans-per-sequence",
        default_scans=1,
        limits=(_six_digit_frame_ids("the frame ids"),),
        write_scene=_custom_scene,
        finish=_kitti_finish,  # the same ImageSets: the first half of the scenes train
    ),
    "semantickitti": LayoutWriter(
        owned=("sequences",),
        scenes_option="--sequences",
        scans_option="--scans-per-sequence",
        default_scans=10,
        limits=(
            Limit(
                count=_scenes,
                most=100,
                message="SemanticKITTI sequences are numbered 00-99; {asked} asked",
            ),
        ),
        write_scene=_semantickitti_scene,
        finish=lambda job, total: None,
    ),
    "waymo": LayoutWriter(
        owned=(*COMPONENTS, STAGING),
        scenes_option="--segments",
        scans_option="--frames-per-segment",
        default_scans=10,
        limits=(
            Limit(
                count=_scenes,
                most=MAX_SEGMENTS,
                message=f"at most {MAX_SEGMENTS} Waymo segments, {{asked}} asked",
            ),
            Limit(
                count=_scans,
                most=MAX_FRAMES,
                message=f"at most {MAX_FRAMES} frames per Waymo segment, {{asked}} asked",
            ),
        ),
        write_scene=_waymo_scene,
        finish=_waymo_finish,
    ),
}
