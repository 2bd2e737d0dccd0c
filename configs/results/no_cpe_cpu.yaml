# The full model without the window position term (model.spcn.position: none, the literal
# paper), at the CPU budget.
#   cowin train --config configs/results/no_cpe_cpu.yaml --data synthetic --out runs/no_cpe
base: ../kitti_cpu.yaml
model:
  spcn:
    position: none
