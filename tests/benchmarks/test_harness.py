"""benchmarks.harness: the shared options, the one timing loop, the JSON record; and a static check
that every benchmark is built on it and imports its siblings through the package."""

import ast
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BENCHMARKS = REPO / "benchmarks"
# Benchmarks not on the harness yet (none now): a name here is exempt from the static check below.
NOT_YET_CONVERTED: set[str] = set()
SIBLINGS = {path.stem for path in BENCHMARKS.glob("*.py")} - {"__init__"}


@pytest.fixture(scope="module")
def harness():
    # loaded from its file: the default suite does not put the repository root on sys.path
    spec = importlib.util.spec_from_file_location("harness_under_test", BENCHMARKS / "harness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_options_are_the_shared_ones_with_the_given_defaults(harness) -> None:
    parser = harness.options("What it times.\n\nMore prose.", repeats=7, threads=3)
    assert parser.description == "What it times."
    args = parser.parse_args([])
    assert (args.repeats, args.threads, args.bf16, args.json) == (7, 3, "auto", None)
    args = parser.parse_args(["--repeats", "1", "--threads", "1", "--bf16", "off", "--json", "o.j"])
    assert (args.repeats, args.threads, args.bf16, args.json) == (1, 1, "off", Path("o.j"))
    with pytest.raises(SystemExit):
        parser.parse_args(["--bf16", "maybe"])


def test_options_leave_out_what_a_benchmark_does_not_use(harness) -> None:
    parser = harness.options("Numpy only.", repeats=None, threads=None, bf16=False)
    assert vars(parser.parse_args(["--json", "out.json"])) == {"json": Path("out.json")}
    with pytest.raises(SystemExit):
        parser.parse_args(["--repeats", "1"])


def test_timed_interleaved_takes_turns_after_one_warm_up_each(harness) -> None:
    log: list[str] = []
    calls = {"a": lambda: log.append("a"), "b": lambda: log.append("b")}
    times = harness.timed_interleaved(calls, 2, synchronise=lambda: log.append("|"))
    # one warm-up each, then the rounds: a, b, a, b, each timed call between two synchronisations
    assert log == ["a", "b", "|", "a", "|", "|", "b", "|", "|", "a", "|", "|", "b", "|"]
    for figures in times.values():
        assert 0 <= figures["min_s"] <= figures["median_s"]


def test_timed_interleaved_gives_the_min_and_the_median_of_the_rounds(harness) -> None:
    now = [0.0]
    seconds = {"a": iter([10.0, 3.0, 1.0, 2.0]), "b": iter([10.0, 5.0, 5.0, 4.0])}  # warm-up first

    def call(name: str):
        def run() -> None:
            now[0] += next(seconds[name])

        return run

    times = harness.timed_interleaved({n: call(n) for n in seconds}, 3, clock=lambda: now[0])
    assert times == {"a": {"min_s": 1.0, "median_s": 2.0}, "b": {"min_s": 4.0, "median_s": 5.0}}


def test_the_machine_line_comes_first_and_the_json_names_command_and_machine(
    harness, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "deeper" / "figures.json"
    parser = harness.options("Numpy only.", repeats=None, threads=None, bf16=False)
    args = parser.parse_args(["--json", str(out)])
    assert harness.begin(args, torch=False).precisions == ("fp32",)
    harness.write_json(args, {"seconds": 1.5}, torch=False)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("CPU ") and "native bf16" in lines[0]
    record = json.loads(out.read_text())
    assert record["seconds"] == 1.5 and record["command"].startswith("python -m ")
    assert record["machine"]["cpu"] and isinstance(record["machine"]["cpu_bf16"], list)


def converted() -> list[Path]:
    paths = sorted(BENCHMARKS.glob("*.py"))
    return [p for p in paths if p.name not in {"harness.py", "__init__.py", *NOT_YET_CONVERTED}]


def test_the_allow_list_names_existing_scripts() -> None:
    assert {p.name for p in BENCHMARKS.glob("*.py")} >= NOT_YET_CONVERTED


def imported_modules(tree: ast.Module) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append("." * node.level + (node.module or ""))
    return names


def called_names(tree: ast.Module) -> set[str]:
    return {
        node.func.id
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
    }


@pytest.mark.parametrize("path", converted(), ids=lambda path: path.name)
def test_every_benchmark_is_built_on_the_harness(path: Path) -> None:
    source = path.read_text()
    tree = ast.parse(source)
    assert "sys.path" not in source, "import siblings as benchmarks.NAME, not through sys.path"
    assert "ArgumentParser(" not in source, "build the parser with benchmarks.harness.options"
    assert "__file__" not in source, "REPO comes from the harness; children run as -m"
    modules = imported_modules(tree)
    bare = [m for m in modules if m.split(".")[0] in SIBLINGS or m.startswith(".")]
    assert not bare, f"import siblings as benchmarks.NAME: {bare}"
    assert "benchmarks.harness" in modules
    assert {"options", "begin", "write_json"} <= called_names(tree)
    assert "python benchmarks/" not in source
    assert f"python -m benchmarks.{path.stem}" in (ast.get_docstring(tree) or "")


@pytest.mark.parametrize(
    "command",
    [
        ["bench_completion", "--scans", "3", "--points", "200"],
        ["bench_kitti_ap", "--frames", "5"],
        ["bench_kitti_load", "--repeats", "1"],
    ],
    ids=lambda command: command[0],
)
def test_the_numpy_only_benchmarks_never_import_torch(command: list[str]) -> None:
    run = (
        "import runpy, sys; sys.argv = sys.argv[1:]; "
        "runpy.run_module('benchmarks.' + sys.argv[0], run_name='__main__'); "
        "assert 'torch' not in sys.modules, 'imported torch'"
    )
    done = subprocess.run(
        [sys.executable, "-c", run, *command], capture_output=True, text=True, check=False, cwd=REPO
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("CPU ")  # the CPU line first
