"""The run folder: no overwriting, and resuming only with the run's own config."""

import dataclasses
from pathlib import Path

import pytest

from cowin.errors import CowinError, DataFormatError
from cowin.experiment import ExperimentConfig
from cowin.train.run_dir import (
    config_differences,
    flatten,
    prepare_run_dir,
    read_run_config,
)

CFG = ExperimentConfig()


def test_flatten_names_nested_keys() -> None:
    assert flatten({"a": {"b": 1, "c": {"d": [2]}}, "e": None}) == {
        "a.b": 1,
        "a.c.d": [2],
        "e": None,
    }


def test_new_run_writes_its_config_and_refuses_a_full_folder(tmp_path: Path) -> None:
    run = tmp_path / "run"
    prepare_run_dir(run, CFG, resume=False)
    assert read_run_config(run) == CFG
    with pytest.raises(CowinError, match="not empty"):
        prepare_run_dir(run, CFG, resume=False)


def test_resume_needs_a_checkpoint(tmp_path: Path) -> None:
    prepare_run_dir(tmp_path, CFG, resume=False)
    with pytest.raises(DataFormatError, match="no checkpoint"):
        prepare_run_dir(tmp_path, CFG, resume=True)


def test_resume_names_the_differing_keys_but_lets_the_schedule_grow(tmp_path: Path) -> None:
    prepare_run_dir(tmp_path, CFG, resume=False)
    (tmp_path / "last.pt").write_bytes(b"x")
    longer = dataclasses.replace(CFG, train=dataclasses.replace(CFG.train, steps=99_999))
    prepare_run_dir(tmp_path, longer, resume=True)
    assert read_run_config(tmp_path).train.steps == 99_999
    other = dataclasses.replace(longer, train=dataclasses.replace(longer.train, lr=1.0, seed=3))
    assert config_differences(longer, other) == ["train.lr", "train.seed"]
    with pytest.raises(CowinError, match=r"differing keys: train\.lr, train\.seed"):
        prepare_run_dir(tmp_path, other, resume=True)


def test_damaged_run_config_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "config.yaml").write_text("train: {steps: -1}\n")
    with pytest.raises(DataFormatError, match=r"config\.yaml: train\.steps must be >= 1"):
        read_run_config(tmp_path)
    (tmp_path / "config.yaml").write_text("[unclosed\n")
    with pytest.raises(DataFormatError, match="not valid YAML"):
        read_run_config(tmp_path)


def test_a_file_is_not_a_run_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(CowinError, match="not a folder"):
        prepare_run_dir(tmp_path / "file", CFG, resume=False)
