# The long results schedule: three times configs/kitti_cpu.yaml's 1,800 steps, two torch threads
# (one run alone on the 2 cores). A fragment: results rows list it after their model as a base.
# The long rows ran this way: 2 threads, the batches cast in the training process (a worker beside
# 2 threads lost, 0.92x; 1 thread + 1 worker, kitti_cpu's loading, took 1.40x the steps per hour:
# benchmarks/bench_loader.py, docs/benchmarks.md). A new long run may take --set train.threads=1.
data:
  num_workers: 0
train:
  steps: 5400
  threads: 2
  val_every: 1800
  checkpoint_every: 200
