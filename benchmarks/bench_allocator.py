"""glibc's malloc defaults against `cowin.allocator.keep_freed_memory`, scan to detections.

Issue 11, item 2 (fewer copies; here, fewer fresh pages). The setting is process-wide, and glibc's
default (a dynamic mmap threshold) cannot be restored once it is changed, so the two cannot take
turns inside one process as the other benchmarks' variants do. Child processes take turns instead:
``--pairs`` times, one child with glibc's defaults (``COWIN_MALLOC=system``), then one with the
kept memory (``keep``). Each loads the same rows and times ``--repeats`` rounds after a warm-up
(bench_realtime's `row_calls`: the network, the post-processing on its output, and both through
``Predictor.predict``; the rows take turns inside a child). The two children of a pair run back to
back, so the ratio of their best rounds compares like with like on a shared CPU; the figure is the
median of the pairs' ratios. Each child's peak RSS (``ru_maxrss``) is printed too: what keeping
freed memory costs. The machine line comes first.

A row is ``NAME=PATH``, as in bench_realtime: a checkpoint (``.pt``) or a config (``.yaml``, seeded
random weights: compare its ``forward``). fp32 only (the setting does not depend on precision).

    python benchmarks/bench_allocator.py [--row main=checkpoints/cowin_synthetic.pt]
        [--pairs 4] [--repeats 8] [--threads 2] [--json FILE]
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_ROWS = (f"main={REPO / 'checkpoints' / 'cowin_synthetic.pt'}",)
MODES = ("system", "keep")
PARTS = ("forward", "decode", "predict")


def child(rows: dict[str, str], repeats: int, threads: int) -> dict:
    """One process: apply the mode of $COWIN_MALLOC, time every row's parts, taking turns."""
    import torch
    from bench_model import load_scan
    from bench_realtime import predictor, row_calls

    from cowin.allocator import keep_freed_memory

    applied = keep_freed_memory()  # does nothing under COWIN_MALLOC=system
    torch.set_num_threads(threads)
    scan, _ = load_scan()
    calls = {}
    with torch.inference_mode():
        for name, path in rows.items():
            model = predictor(path, "fp32", [])
            calls |= {f"{name}/{part}": call for part, call in row_calls(model, scan).items()}
        for call in calls.values():  # warm-up: oneDNN caches, and the heap the mode keeps
            call()
        times: dict[str, list[float]] = {key: [] for key in calls}
        for _ in range(repeats):
            for key, call in calls.items():
                start = time.perf_counter()
                call()
                times[key].append(time.perf_counter() - start)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"applied": applied, "times": times, "peak_rss_mb": peak_mb}


def run_child(mode: str, row_args: list[str], repeats: int, threads: int) -> dict:
    command = [sys.executable, __file__, "--child", "--repeats", str(repeats),
               "--threads", str(threads), *(f"--row={row}" for row in row_args)]  # fmt: skip
    env = {**os.environ, "COWIN_MALLOC": mode}
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        sys.exit(f"the {mode} child failed:\n{done.stderr.strip()}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def summarise(pairs: list[dict[str, dict]]) -> dict:
    """Per row and part: each mode's best round and median over all its children, and the median
    over the pairs of keep's best round / system's best round."""
    keys = pairs[0]["system"]["times"]
    summary = {}
    for key in keys:
        entry = {}
        for mode in MODES:
            rounds = [t for pair in pairs for t in pair[mode]["times"][key]]
            entry[mode] = {"min_s": min(rounds), "median_s": statistics.median(rounds)}
        ratios = [min(p["keep"]["times"][key]) / min(p["system"]["times"][key]) for p in pairs]
        entry["keep_over_system"] = {"per_pair": ratios, "median": statistics.median(ratios)}
        summary[key] = entry
    return summary


def print_table(summary: dict, pairs: list[dict[str, dict]]) -> None:
    print("min (median) ms over all rounds; ratio: median over the pairs of keep / system")
    print(f"{'row/part':<18}{'system':>18}{'keep':>18}{'keep/system':>13}")
    for key, entry in summary.items():
        cells = "".join(
            f"{entry[m]['min_s'] * 1000:>9.1f} ({entry[m]['median_s'] * 1000:6.1f})" for m in MODES
        )
        print(f"{key:<18}{cells}{entry['keep_over_system']['median']:>13.2f}")
    for mode in MODES:
        peaks = [pair[mode]["peak_rss_mb"] for pair in pairs]
        print(f"peak RSS {mode}: {min(peaks):.0f}-{max(peaks):.0f} MB")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--row", action="append", help="NAME=CHECKPOINT.pt or NAME=CONFIG.yaml")
    parser.add_argument("--pairs", type=int, default=4, help="system / keep children, in turn")
    parser.add_argument("--repeats", type=int, default=8, help="timed rounds per child")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write the figures here as well")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.pairs < 1 or args.repeats < 1:
        parser.error("--pairs and --repeats must be at least 1")
    args.row = args.row or list(DEFAULT_ROWS)
    for row in args.row:
        name, _, path = row.partition("=")
        if not name or not Path(path).is_file():
            parser.error(f"--row {row!r}: expected NAME=PATH to a .pt or .yaml file")
    return args


def main() -> None:
    args = parse_args()
    rows = dict(row.split("=", 1) for row in args.row)
    if args.child:
        print(json.dumps(child(rows, args.repeats, args.threads)))
        return
    from cowin.machine import describe, describe_line

    print(describe_line())
    pairs = []
    for index in range(args.pairs):
        pairs.append(
            {mode: run_child(mode, args.row, args.repeats, args.threads) for mode in MODES}
        )
        print(f"pair {index + 1} of {args.pairs} done", file=sys.stderr)
    if not pairs[0]["keep"]["applied"]:
        print("note: keep_freed_memory did nothing here (not glibc): both modes are the same")
    summary = summarise(pairs)
    print_table(summary, pairs)
    if args.json:
        report = {"machine": describe(), "rows": rows, "pairs": args.pairs,
                  "repeats": args.repeats, "summary": summary,
                  "peak_rss_mb": {m: [p[m]["peak_rss_mb"] for p in pairs] for m in MODES},
                  "applied": pairs[0]["keep"]["applied"]}  # fmt: skip
        args.json.write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
