# The real-time Co-Win (issue 11; kitti_realtime.yaml's grid, repeated because a base has no base
# of its own) on the 5,400-step schedule of cowin_long_cpu.yaml, so its mask AP50 is compared with
# the shipped model's on the same schedule (issue 11 item 4: "trained with the schedule of the
# trained-results issue").
#   cowin train --config configs/results/realtime_long_cpu.yaml --data synthetic --out runs/realtime_long
base: ../kitti_cpu.yaml
model:
  grid:
    x_range: [0.0, 70.0]
    cell_size: 0.5
train:
  steps: 5400
  threads: 2
  val_every: 1800
  checkpoint_every: 200
