# Issue 27 item 4, the second 2-hour row: configs/results/cowin_world_2h_cpu.yaml's recipe with the
# convergence study's lr 2e-3 (ahead of 1e-3 on both seeds at 1,800 steps: docs/results.md "The
# convergence study") and kitti_cpu's loading, 1 torch thread + 1 loader worker (1.40x the steps
# per hour of 2 threads in-process: benchmarks/bench_loader.py), so more steps in the same budget.
# 7,200 steps: sized from the first 110 steps of this config on the machine of the run (about
# 0.9 s a step, against 1.15 s with 2 threads in-process on the same steps), to end with its three
# validations inside 112 minutes.
#   cowin train --config configs/results/cowin_world_2h_lr2e-3_cpu.yaml --data synthetic --out runs/cowin_world_2h_lr2e-3 --max-minutes 112
base: [../kitti_cpu.yaml, ../schedules/long.yaml]
data:
  num_workers: 1
train:
  lr: 2.0e-3
  steps: 7200
  threads: 1
  val_every: 2400
