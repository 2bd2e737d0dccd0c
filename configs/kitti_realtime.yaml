# The real-time Co-Win (issue 11): configs/kitti_cpu.yaml at 0.5 m cells instead of 0.4 m
# (x 0..70 m, y -40..40 m -> 140 x 160, 0.64x the cells), everything else the same, trained on
# the same schedule. The BEV stages' cost follows the cell count; the encoder's follows the points.
# Candidates, untrained, forward on 2 cores, fp32, against kitti_cpu's 80.8 ms in the same run
# (docs/benchmarks/realtime_candidates_2026-12-22_amd-epyc.json, the command in README
# "Benchmarks"): 0.5 m cells 0.80x; with one pixel-decoder layer 0.75x, with 48 queries 0.73x,
# with 1 m height bins 0.76x; 0.6 m cells 0.70x (a 1.8 m-wide car is 3 cells). The cell size
# alone brought the trained model under 100 ms a scan (87 ms against kitti_cpu's 108 ms,
# docs/benchmarks/realtime_2026-12-22_amd-epyc.json), so nothing else was cut.
# Trained 5,400 steps (configs/results/realtime_long_cpu.yaml) it detects more and its decode
# grows: 101.5 ms against the main model's 129.8 ms (docs/benchmarks/realtime_long_2026-12-22_
# amd-epyc.json; 98.1 ms after the hull dedupe, realtime_long_hull_...json), and its mask AP50
# is 8.8 below the main model's (docs/results.md). After the crop post-processing it takes
# 80.3 ms and the main model 94.1 ms (realtime_long_crops_...json): the main config itself now
# reaches 10 Hz on these 2 cores in fp32, so this config trades 8.8 AP50 for 15 % more speed.
#   cowin train --config configs/kitti_realtime.yaml --data synthetic --out runs/realtime
#   python benchmarks/bench_realtime.py --row main=checkpoints/cowin_synthetic.pt \
#       --row realtime=runs/realtime/last.pt
base: kitti_cpu.yaml
model:
  grid:
    x_range: [0.0, 70.0]
    cell_size: 0.5
