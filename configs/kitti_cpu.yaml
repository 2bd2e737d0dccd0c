# The CPU-budget Co-Win: KITTI's labelled region, the camera view up to 70.4 m ahead (x 0..70.4 m,
# y -40..40 m, as OpenPCDet crops KITTI), in 0.4 m cells -> a 176 x 200 BEV map, with
# synthetic.yaml's thin stages, so a run on 2 CPU cores takes a few thousand steps. Cells outside
# the camera's field of view are ignore cells (targets.outside_view), as in KITTI.
#   cowin train --config configs/kitti_cpu.yaml --data synthetic --out runs/kitti-cpu
base: synthetic.yaml
model:
  grid:
    x_range: [0.0, 70.4]
    y_range: [-40.0, 40.0]
    cell_size: 0.4
  decoder:
    num_queries: 64
data:
  # One loader worker casts the next batch while the training thread steps: the same batches and
  # losses (tests/train/test_fit.py), and alone on the 2 cores 1 thread + 1 worker took 1.40x the
  # steps per hour of 2 threads loading in the training process, while 2 threads + 1 worker lost
  # (0.92x; 0.97x niced): python -m benchmarks.bench_loader, 2026-12-24, docs/benchmarks.md.
  num_workers: 1
  synthetic:
    val_scenes: 50
train:
  steps: 1800
  batch_size: 2
  # 3e-4: the paper gives no learning rate; every published row ran with it, so it stays here.
  # The convergence study (docs/results.md, experiments/study.py) found 1e-3 ahead on both seeds
  # at 1,800 steps (+5.5 and +4.7 mask AP50), and 2e-3 too (+5.6 and +6.4): a new recipe takes
  # one with --set train.lr=... (the 2-hour row took 1e-3, before 2e-3 had run).
  lr: 3.0e-4
  warmup_steps: 200
  min_lr_ratio: 0.05
  clip_grad_norm: 1.0
  log_every: 10
  val_every: 600
  checkpoint_every: 100
  validate_first: false
  threads: 1
