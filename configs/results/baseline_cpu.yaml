# Ablation row 1 (§4.4) at the CPU budget of configs/kitti_cpu.yaml: PointPillars encoder +
# ResNet-50 backbone + the same mask decoder, no GGIT anywhere; same grid, schedule and seed.
#   cowin train --config configs/results/baseline_cpu.yaml --data synthetic --out runs/baseline-cpu
base: ../kitti_cpu.yaml
model:
  encoder: pillars
  backbone: resnet50
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
