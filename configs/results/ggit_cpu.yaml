# Ablation row 4 (§4.4) at the CPU budget: AFN + SPCN with GGIT in the encoder and the backbone,
# not yet in the decoder (the full model, configs/kitti_cpu.yaml, adds it there).
#   cowin train --config configs/results/ggit_cpu.yaml --data synthetic --out runs/ggit
base: ../kitti_cpu.yaml
model:
  decoder:
    use_ggit: false
