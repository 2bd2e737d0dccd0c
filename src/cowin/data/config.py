"""The configs of the data side of training: which data, targets and augmentation (§4.1).

Typed sections of the experiment config (`cowin.experiment.ExperimentConfig`): ``data``,
``targets`` and ``augment``. Each is consumed by one module: `cowin.data.dataset`,
`cowin.data.targets` and `cowin.data.augment`.
"""

from dataclasses import dataclass, field
from typing import Literal

from cowin.data.synth.world import WorldConfig
from cowin.errors import ConfigError

DataFormat = Literal["auto", "synthetic", "kitti", "semantickitti", "waymo", "custom"]
# The layouts of a dataset folder (the rows of `cowin.data.formats.FORMATS` but the streamed world);
# here, in a module without heavy imports, so that the CLI's choices can name them.
FOLDER_FORMATS = ("kitti", "semantickitti", "waymo", "custom")

SPLITS = ("train", "val")  # every layout's; KITTI and custom may name any ImageSets/<name>.txt
NAMED_SPLITS = ("kitti", "custom")  # the layouts whose splits are ImageSets files

# The synthetic world's validation scenes are seeded with this constant, never a training seed.
SYNTHETIC_VAL_SEED = 2**32 - 1


@dataclass(frozen=True, kw_only=True)
class ClassGroup:
    """One logit class and the dataset class names that map onto it."""

    name: str
    members: tuple[str, ...]


# §4: Car, Van and Truck (KITTI, SemanticKITTI, the synthetic world) and Waymo's TYPE_VEHICLE are
# one "vehicle" class.
VEHICLE_GROUP = ClassGroup(name="vehicle", members=("Car", "Van", "Truck", "Vehicle"))


@dataclass(frozen=True, kw_only=True)
class SyntheticDataConfig:
    """The synthetic world streamed on the fly: scene ``i`` of a split is seeded ``(seed, i)``."""

    seed: int = 0  # training scenes; validation uses SYNTHETIC_VAL_SEED
    train_scenes: int = 100_000  # distinct training scenes (an epoch walks them once)
    val_scenes: int = 50
    scans_per_scene: int = 1  # consecutive scans of one scene (10 Hz)
    # scenes whose scans each process keeps in memory (least recently used out): repeated
    # validation and small overfitting sets are cast once (~2 MB a 120k-point scan)
    cache_scenes: int = 64
    # the world's layout mixture, vehicle density and clutter (docs/synthetic.md); the streamed
    # frames are cast with SynthConfig(world=world)
    world: WorldConfig = field(default_factory=WorldConfig)

    def __post_init__(self) -> None:
        if self.cache_scenes < 0:
            raise ConfigError(f"data.synthetic.cache_scenes must be >= 0, got {self.cache_scenes}")
        if self.seed == SYNTHETIC_VAL_SEED:
            raise ConfigError(
                f"data.synthetic.seed {self.seed} is reserved for the validation scenes"
            )
        if self.seed < 0:
            raise ConfigError(f"data.synthetic.seed must be >= 0, got {self.seed}")
        if min(self.train_scenes, self.val_scenes, self.scans_per_scene) < 1:
            raise ConfigError(
                "data.synthetic.train_scenes, val_scenes and scans_per_scene must be >= 1"
            )


@dataclass(frozen=True, kw_only=True)
class DataConfig:
    """Where samples come from and how they are split (scene-level) and loaded."""

    format: DataFormat = "auto"  # auto: from the layout of the folder given to --data
    root: str = ""  # the dataset folder; empty with format synthetic
    train_split: str = "train"
    val_split: str = "val"
    val_frames: int = 0  # periodic validation on the first N val frames (0: all)
    num_workers: int = 0  # DataLoader worker processes (0: load in the training process)
    # added to each worker's niceness (0-19), so that a worker yields the cores to the training
    # threads; beside 2 threads on 2 cores it did not pay (0.97x the steps of no worker, where
    # 1 thread + 1 worker took 1.40x: benchmarks/bench_loader.py, docs/benchmarks.md)
    worker_nice: int = 0
    synthetic: SyntheticDataConfig = field(default_factory=SyntheticDataConfig)

    def __post_init__(self) -> None:
        if self.val_frames < 0 or self.num_workers < 0:
            raise ConfigError("data.val_frames and data.num_workers must be >= 0")
        if not 0 <= self.worker_nice <= 19:
            raise ConfigError(f"data.worker_nice must be 0-19, got {self.worker_nice}")
        if self.format not in (*NAMED_SPLITS, "auto"):  # splits named by ImageSets files
            for key in ("train_split", "val_split"):
                if getattr(self, key) not in SPLITS:
                    raise ConfigError(
                        f"data.{key}: {getattr(self, key)!r} is not one of "
                        f"{', '.join(SPLITS)} (data.format {self.format})"
                    )


@dataclass(frozen=True, kw_only=True)
class TargetConfig:
    """How a `Frame` becomes `Targets` on the model's BEV grid (§3.4)."""

    classes: tuple[ClassGroup, ...] = (VEHICLE_GROUP,)
    # A training target needs this many points in the ROI (OpenPCDet drops KITTI ground truth
    # with fewer than 5, `filter_by_min_points`); a sparser vehicle becomes ignore cells.
    min_points: int = 5
    # The evaluation's ground truth keeps every vehicle with this many (§4: at least one point);
    # records carry each vehicle's count, so the >= min_points view can be scored beside it.
    eval_min_points: int = 1
    # best: the loader's footprint (box for KITTI / Waymo / synthetic, complete for static
    # SemanticKITTI vehicles, observed otherwise); box: the 3D box's footprint; observed: the
    # scan's own footprint where the loader has one
    footprint: Literal["best", "box", "observed"] = "best"
    # KITTI labels only the camera's view: drop the points outside it (OpenPCDet) or keep them and
    # ignore their cells in the loss
    outside_view: Literal["drop", "ignore"] = "ignore"
    ignore_dontcare: bool = True  # DontCare rows and Waymo no-label zones become ignore cells

    def __post_init__(self) -> None:
        if not self.classes:
            raise ConfigError("targets.classes must name at least one class")
        if self.min_points < 0 or self.eval_min_points < 0:
            raise ConfigError(
                "targets.min_points and targets.eval_min_points must be >= 0, got "
                f"{self.min_points} and {self.eval_min_points}"
            )

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(group.name for group in self.classes)


@dataclass(frozen=True, kw_only=True)
class GtSamplingConfig:
    """OpenPCDet's ``gt_sampling``: paste vehicles from a database of other frames.

    Sparse by default: a few vehicles per frame, each turned about the sensor's z axis to a free
    spot (``placement="turned"``: its range and the side the sensor sees stay true) and set on
    the scene's ground there; ``"original"`` pastes at the database position, as OpenPCDet does.
    """

    enabled: bool = True
    max_pasted: int = 4  # vehicles pasted per frame at most
    database_frames: int = 200  # frames the database is built from (the training split's first)
    min_points: int = 5  # a database vehicle needs at least this many points
    placement: Literal["turned", "original"] = "turned"
    tries: int = 3  # turned placements tried per vehicle before it is given up

    def __post_init__(self) -> None:
        if min(self.max_pasted, self.database_frames, self.min_points, self.tries) < 0:
            raise ConfigError(
                "augment.gt_sampling.max_pasted, database_frames, min_points and tries must be >= 0"
            )


@dataclass(frozen=True, kw_only=True)
class AugmentConfig:
    """Training augmentation, applied to points and footprints before rasterising (§4.1).

    Global steps as OpenPCDet's KITTI configs (y-flip, rotation +-45 deg, scaling 0.95-1.05) plus
    a sensor tilt and height change; per-object steps as SECOND's object noise (each vehicle
    turned by up to +-30 deg and moved, where it then meets no other) and ST3D's random object
    scaling (Yang et al., CVPR 2021).
    """

    enabled: bool = True
    rotation_deg: float = 45.0  # uniform in [-r, r] about z; up to 180 (a full turn)
    flip_y: bool = True  # mirror across the x axis (y -> -y) with probability 0.5
    scale: tuple[float, float] = (0.95, 1.05)
    translation_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres
    z_shift: float = 0.25  # metres: uniform in [-z, z] (the sensor's height over the road)
    tilt_deg: float = 2.0  # pitch and roll, each uniform in [-t, t] (the sensor's mounting)
    object_share: float = 0.5  # share of the vehicles given their own rotation, shift, scale
    object_rotation_deg: float = 30.0  # uniform in [-r, r] about the vehicle's centre
    object_translation_std: float = 0.25  # metres in x and y
    object_scale: tuple[float, float] = (0.9, 1.1)  # uniform, about the box's bottom centre
    point_dropout: float = 0.0  # fraction of points dropped at random
    jitter_std: float = 0.0  # metres of Gaussian noise on x, y, z
    # Sensor-side, against the sim-to-real gap (docs/results.md, "Probing the causes"):
    intensity_std: float = 0.0  # Gaussian noise on each intensity, result clipped to [0, 1]
    intensity_zero: float = 0.0  # fraction of returns whose intensity becomes 0 (KITTI: ~10 %)
    intensity_drop_scan: float = 0.0  # probability that a scan's intensities are all 0
    beam_dropout: float = 0.0  # fraction of the laser rings (elevation bands) dropped per scan
    beams: int = 64  # elevation bands the field of view is cut into (HDL-64E: 64 lasers)
    elevation_deg: tuple[float, float] = (-24.9, 2.0)  # the sensor's field of view (HDL-64E)
    gt_sampling: GtSamplingConfig = field(default_factory=GtSamplingConfig)

    def __post_init__(self) -> None:
        low, high = self.scale
        if not 0 < low <= high:
            raise ConfigError(
                f"augment.scale must be (low, high) with 0 < low <= high, got {low, high}"
            )
        if self.rotation_deg < 0 or self.jitter_std < 0 or min(self.translation_std) < 0:
            raise ConfigError("augment.rotation_deg, jitter_std and translation_std must be >= 0")
        if self.rotation_deg > 180.0:
            raise ConfigError(
                f"augment.rotation_deg is at most 180 (a full turn), got {self.rotation_deg}"
            )
        for name in ("z_shift", "tilt_deg", "object_rotation_deg", "object_translation_std"):
            if getattr(self, name) < 0:
                raise ConfigError(f"augment.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.object_share <= 1:
            raise ConfigError(f"augment.object_share must lie in [0, 1], got {self.object_share}")
        low, high = self.object_scale
        if not 0 < low <= high:
            raise ConfigError(
                f"augment.object_scale must be (low, high) with 0 < low <= high, got {low, high}"
            )
        if not 0 <= self.point_dropout < 1:
            raise ConfigError(f"augment.point_dropout must lie in [0, 1), got {self.point_dropout}")
        for name in ("intensity_zero", "intensity_drop_scan", "beam_dropout"):
            if not 0 <= getattr(self, name) < 1:
                raise ConfigError(f"augment.{name} must lie in [0, 1), got {getattr(self, name)}")
        if self.intensity_std < 0 or self.beams < 1:
            raise ConfigError("augment.intensity_std must be >= 0 and augment.beams >= 1")
        if not self.elevation_deg[0] < self.elevation_deg[1]:
            raise ConfigError(
                f"augment.elevation_deg must be (low, high), low < high: {self.elevation_deg}"
            )
