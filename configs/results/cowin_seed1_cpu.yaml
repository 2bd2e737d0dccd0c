# The full model again with a second training seed (initial weights, sample order and
# augmentation draws; the training scenes stay data.synthetic.seed 0), so the ablation table
# shows the run-to-run spread (issue 10).
#   cowin train --config configs/results/cowin_seed1_cpu.yaml --data synthetic --out runs/cowin_seed1
base: ../kitti_cpu.yaml
train:
  seed: 1
