# The full model on three times the results schedule (5,400 steps instead of 1,800; everything
# else as kitti_cpu.yaml, seed 0), to measure how much of the gap to issue 10's targets is the
# schedule. Two torch threads: one run alone on the 2 cores takes about 1.3 s a step (measured).
#   cowin train --config configs/results/cowin_long_cpu.yaml --data synthetic --out runs/cowin_long
base: ../kitti_cpu.yaml
train:
  steps: 5400
  threads: 2
  val_every: 1800
  checkpoint_every: 200
