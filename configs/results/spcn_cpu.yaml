# Ablation row 3 (§4.4) at the CPU budget: AFN + SPCN, no GGIT anywhere.
#   cowin train --config configs/results/spcn_cpu.yaml --data synthetic --out runs/spcn
base: ../kitti_cpu.yaml
model:
  afn:
    use_ggit: false
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
