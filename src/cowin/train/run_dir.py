"""The run folder: refuse to overwrite a run, and resume only the run that was started.

Layout: ``config.yaml`` (the resolved config, written when the run starts), ``last.pt`` (the
latest checkpoint), ``best.pt`` (the best validation so far), ``metrics.jsonl``, ``summary.json``,
``tensorboard/``.
"""

from pathlib import Path
from typing import Any

import yaml

from cowin.config import build_dataclass, to_plain
from cowin.errors import ConfigError, CowinError, DataFormatError
from cowin.experiment import ExperimentConfig

CONFIG_FILE = "config.yaml"
LAST = "last.pt"
BEST = "best.pt"
# What a resume may change: the schedule's length (`--set train.steps=N` extends a run) and the
# execution resources, which are not part of the experiment
RESUMABLE_KEYS = ("train.steps", "train.threads", "data.num_workers", "data.worker_nice")


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested plain config data as ``{"a.b.c": value}``."""
    if not isinstance(data, dict):
        return {prefix: data}
    flat: dict[str, Any] = {}
    for key, value in data.items():
        flat |= flatten(value, f"{prefix}.{key}" if prefix else key)
    return flat


def config_differences(saved: ExperimentConfig, wanted: ExperimentConfig) -> list[str]:
    """The dotted keys whose values differ, except those a resume may change."""
    old, new = flatten(to_plain(saved)), flatten(to_plain(wanted))
    keys = sorted(set(old) | set(new))
    return [k for k in keys if old.get(k) != new.get(k) and k not in RESUMABLE_KEYS]


def read_run_config(run_dir: Path) -> ExperimentConfig:
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise DataFormatError(path, "not found: is this a run folder of `cowin train`?")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise DataFormatError(path, f"not valid YAML ({type(err).__name__})") from None
    if not isinstance(data, dict):
        raise DataFormatError(path, "the top level must be a mapping")
    try:
        return build_dataclass(ExperimentConfig, data)
    except ConfigError as err:
        raise DataFormatError(path, str(err)) from None


def write_run_config(run_dir: Path, cfg: ExperimentConfig) -> None:
    (run_dir / CONFIG_FILE).write_text(yaml.safe_dump(to_plain(cfg), sort_keys=False))


def prepare_run_dir(run_dir: Path, cfg: ExperimentConfig, *, resume: bool) -> None:
    """A new run needs an empty (or absent) folder; a resumed one the same config."""
    if run_dir.exists() and not run_dir.is_dir():
        raise CowinError(f"{run_dir}: exists and is not a folder")
    if not resume:
        if run_dir.is_dir() and any(run_dir.iterdir()):
            raise CowinError(
                f"{run_dir}: the run folder is not empty (pass --resume to continue that run, "
                "or choose a new folder)"
            )
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise CowinError(f"{run_dir}: cannot create the run folder: {err.strerror}") from None
        write_run_config(run_dir, cfg)
        return
    if not (run_dir / LAST).is_file():
        raise DataFormatError(run_dir / LAST, "no checkpoint to resume from")
    differing = config_differences(read_run_config(run_dir), cfg)
    if differing:
        shown = ", ".join(differing[:8]) + (" ..." if len(differing) > 8 else "")
        raise CowinError(
            f"{run_dir}: cannot resume with a different config; differing keys: {shown} "
            f"(only {', '.join(RESUMABLE_KEYS)} may change)"
        )
    write_run_config(run_dir, cfg)  # records a longer schedule
