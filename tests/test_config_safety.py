"""Config files that are hostile or wrong: bombs, huge integers, errors that name the file."""

import time
from pathlib import Path

import pytest

from cowin.config import apply_overrides, parse_yaml
from cowin.errors import ConfigError
from cowin.experiment import load_experiment


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("model: " + "[" * 10_000 + "]" * 10_000 + "\n", "nested deeper than 32 levels"),
        ("model: &x [*x]\n", "aliases \\(\\*name\\) are not supported"),
        ("a: &a [1, 2]\nb: &b [*a, *a]\nc: [*b, *b]\n", "aliases"),
    ],
)
def test_yaml_bombs_are_one_line(tmp_path: Path, text: str, problem: str) -> None:
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=f"bad.yaml: {problem}"):
        load_experiment(_write(tmp_path, text))
    assert time.perf_counter() - start < 2


def test_bomb_in_an_override() -> None:
    with pytest.raises(ConfigError, match=r"override .*nested deeper"):
        apply_overrides({}, ["model.x=" + "[" * 5000])


def test_plain_yaml_still_parses() -> None:
    assert parse_yaml("a: [1, {b: 2.0e-3}]\n") == {"a": [1, {"b": 0.002}]}


def test_errors_name_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "model:\n  bogus_key: 1\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: unknown config key\(s\): model\.bogus_key"):
        load_experiment(path)
    path = _write(tmp_path, "model:\n  spcn:\n    embed_dim: 0\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: model\.spcn"):
        load_experiment(path)


def test_integers_beyond_int64(tmp_path: Path) -> None:
    path = _write(tmp_path, "model:\n  afn:\n    plane_channels: 100000000000000000000000\n")
    with pytest.raises(ConfigError, match=r"model\.afn\.plane_channels: .* is out of range"):
        load_experiment(path)
