# The PointPillars + ResNet-50 baseline (baseline_cpu.yaml's model section, repeated because a
# base has no base of its own) with a second training seed: initial weights, sample order and
# augmentation draws; the training scenes stay data.synthetic.seed 0 (issue 10).
#   cowin train --config configs/results/baseline_seed1_cpu.yaml --data synthetic --out runs/baseline_seed1
base: ../kitti_cpu.yaml
model:
  encoder: pillars
  backbone: resnet50
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
train:
  seed: 1
