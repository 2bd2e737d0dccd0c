# The PointPillars + ResNet-50 baseline (baseline_cpu.yaml's model section, repeated because a
# base has no base of its own) on the 5,400-step schedule of cowin_long_cpu.yaml, so Co-Win's
# mask AP70 margin over the baseline is measured at the longer schedule too (issue 10).
#   cowin train --config configs/results/baseline_long_cpu.yaml --data synthetic --out runs/baseline_long
base: ../kitti_cpu.yaml
model:
  encoder: pillars
  backbone: resnet50
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
train:
  steps: 5400
  threads: 2
  val_every: 1800
  checkpoint_every: 200
