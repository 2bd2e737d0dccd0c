# Ablation row 2 (§4.4) at the CPU budget of configs/kitti_cpu.yaml: the AFN encoder (no GGIT)
# + ResNet-50 + the mask decoder; same grid, schedule and seed as every row.
#   cowin train --config configs/results/afn_cpu.yaml --data synthetic --out runs/afn
base: ../kitti_cpu.yaml
model:
  backbone: resnet50
  afn:
    use_ggit: false
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
