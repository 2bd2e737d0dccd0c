# The 5,400-step Co-Win (cowin_long_cpu.yaml, repeated here because a base has no base of its
# own) with a second training seed (initial weights, sample order and augmentation draws; the
# training scenes stay data.synthetic.seed 0), so the longer schedule's numbers come with their
# run-to-run spread as the 1,800-step rows do (issue 10).
#   cowin train --config configs/results/cowin_long_seed1_cpu.yaml --data synthetic --out runs/cowin_long_seed1
base: ../kitti_cpu.yaml
train:
  steps: 5400
  threads: 2
  val_every: 1800
  checkpoint_every: 200
  seed: 1
