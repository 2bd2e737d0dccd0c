"""Ground-truth sampling (OpenPCDet's ``gt_sampling``): paste vehicles cut from other frames.

`build_database` cuts every target-class vehicle with enough points (its points, box, footprint
and class) out of the first training frames. `paste_objects` draws up to ``max_pasted`` of them
for a training cloud and pastes each at its original position, as OpenPCDet does, unless its BEV
box overlaps an instance of the scene or one pasted before it: the scene's points inside a pasted
box are removed first, so a pasted vehicle is never mixed with the scene's own points. It runs
before the other augmentations (`cowin.data.augment`), so pasted vehicles are flipped, rotated
and scaled with the scene.
"""

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
from jaxtyping import Float, Float32

from cowin.conventions import bev_boxes
from cowin.data.targets import LabelledCloud, select_points
from cowin.geometry import bev_intersection, point_indices_in_boxes


@dataclass(frozen=True, kw_only=True)
class DatabaseObject:
    """One vehicle cut out of a frame: its points and labels, in that frame's LiDAR frame."""

    points: Float32[np.ndarray, "P 4"]
    box: Float[np.ndarray, " 7"]
    footprint: Float[np.ndarray, "V 2"]
    label: int
    frame_id: str


@dataclass(frozen=True)
class GtDatabase:
    """The vehicles that `paste_objects` draws from."""

    objects: tuple[DatabaseObject, ...]

    def __len__(self) -> int:
        return len(self.objects)


def build_database(clouds: Iterable[LabelledCloud], min_points: int) -> GtDatabase:
    """Every instance with at least ``min_points`` points of the given (un-augmented) clouds."""
    objects = [
        DatabaseObject(
            points=cloud.points[rows],
            box=cloud.boxes[m],
            footprint=cloud.footprints[m],
            label=int(cloud.labels[m]),
            frame_id=cloud.frame_id,
        )
        for cloud in clouds
        for m, rows in enumerate(cloud.point_indices)
        if len(rows) >= min_points
    ]
    return GtDatabase(tuple(objects))


def _free_of_collisions(
    existing: Float[np.ndarray, "M 7"], candidates: Float[np.ndarray, "_ 7"]
) -> list[int]:
    """The candidates, taken in order, whose BEV box overlaps no scene box and no earlier pick."""
    boxes = bev_boxes(np.concatenate([existing, candidates]))
    overlap = bev_intersection(boxes[len(existing) :], boxes) > 0  # (candidates, M + candidates)
    picked: list[int] = []
    for k in range(len(candidates)):
        others = list(range(len(existing))) + [len(existing) + j for j in picked]
        if not overlap[k, others].any():
            picked.append(k)
    return picked


def paste_objects(
    cloud: LabelledCloud, database: GtDatabase, max_pasted: int, rng: np.random.Generator
) -> LabelledCloud:
    """``cloud`` with up to ``max_pasted`` database vehicles pasted in (see the module docstring).

    The candidates are ``max_pasted`` distinct vehicles drawn uniformly; the colliding ones are
    dropped, so fewer may be pasted (OpenPCDet's rule). Deterministic for a given ``rng`` state.
    """
    if len(database) == 0 or max_pasted == 0:
        return cloud
    drawn = rng.choice(len(database), size=min(max_pasted, len(database)), replace=False)
    candidates = [database.objects[i] for i in drawn]
    picked = [
        candidates[k]
        for k in _free_of_collisions(cloud.boxes, np.stack([obj.box for obj in candidates]))
    ]
    if not picked:
        return cloud
    boxes = np.stack([obj.box for obj in picked])
    inside = np.concatenate([np.zeros(0, np.int64), *point_indices_in_boxes(cloud.points, boxes)])
    keep = np.ones(len(cloud.points), dtype=bool)
    keep[inside] = False
    scene = select_points(cloud, keep)
    sizes = [len(obj.points) for obj in picked]
    starts = len(scene.points) + np.cumsum([0, *sizes[:-1]])
    return replace(
        scene,
        points=np.concatenate([scene.points, *(obj.points for obj in picked)]),
        boxes=np.concatenate([scene.boxes, boxes]),
        footprints=scene.footprints + tuple(obj.footprint for obj in picked),
        labels=np.concatenate([scene.labels, [obj.label for obj in picked]]).astype(np.int64),
        point_indices=scene.point_indices
        + tuple(start + np.arange(size) for start, size in zip(starts, sizes, strict=True)),
        ignore_points=np.concatenate([scene.ignore_points, np.zeros(sum(sizes), dtype=bool)]),
    )
