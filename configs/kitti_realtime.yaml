# The real-time Co-Win (issue 11): configs/kitti_cpu.yaml at 0.5 m cells instead of 0.4 m
# (x 0..70 m, y -40..40 m -> 140 x 160, 0.64x the cells), everything else the same, trained on
# the same schedule. Chosen by measurement (single-thread CPU time of the forward at 122k points,
# 2026-12-22): 0.5 m cells cost 0.77x kitti_cpu's forward; dropping one of the pixel decoder's
# two layers, 16 of the 64 queries or half the height bins saved 1-3 % more each, not worth
# their accuracy; 0.6 m cells gave 0.65x, too coarse for 1.8 m-wide cars (3 cells).
#   cowin train --config configs/kitti_realtime.yaml --data synthetic --out runs/realtime
#   python benchmarks/bench_realtime.py --row main=checkpoints/cowin_synthetic.pt \
#       --row realtime=runs/realtime/last.pt
base: kitti_cpu.yaml
model:
  grid:
    x_range: [0.0, 70.0]
    cell_size: 0.5
