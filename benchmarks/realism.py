"""Print the realism table of docs/synthetic.md: the genuine samples and the world side by side.

    python -m benchmarks.realism [--real ../shared/data/real] [--scenes 40] [--seed 0]
                                 [--json docs/results/realism.json]

Genuine KITTI (the 7 frames of ``--real``), genuine SemanticKITTI (3 scans of sequence 00) and
``--scenes`` synthetic scenes of ``--seed`` written in KITTI's layout and read back by the same
loader; every statistic is defined in `cowin.data.synth.realism`. The genuine frames are a
development check: the table reports them, nothing is trained or tuned on them.
"""

import sys
import time
from pathlib import Path

from benchmarks.harness import REAL, begin, options, write_json
from cowin.data.synth.realism import (
    markdown_table,
    real_kitti_frames,
    real_semantickitti_frames,
    summarize,
    synthetic_kitti_frames,
)


def main() -> None:
    # numpy only: no torch threads, precisions or timed rounds
    parser = options(__doc__, repeats=None, threads=None, bf16=False)
    parser.add_argument("--real", type=Path, default=REAL)
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    begin(args, torch=False)
    start = time.perf_counter()
    rows = {}
    if args.real.is_dir():
        rows["genuine KITTI (7 frames)"] = summarize(real_kitti_frames(args.real))
        rows["genuine SemanticKITTI (00: 0-2)"] = summarize(real_semantickitti_frames(args.real))
    else:
        print(f"no genuine samples at {args.real}: the world only", file=sys.stderr)
    world = f"world ({args.scenes} scenes, seed {args.seed})"
    rows[world] = summarize(synthetic_kitti_frames(args.seed, args.scenes))
    print(markdown_table(rows))
    record = {
        "seconds": time.perf_counter() - start,
        "rows": {name: stats.to_dict() for name, stats in rows.items()},
    }
    write_json(args, record, torch=False)


if __name__ == "__main__":
    main()
