# The full model with Mask2Former's masked attention in the decoder (the paper writes plain
# cross-attention, our default; docs/paper-notes.md), at the CPU budget.
#   cowin train --config configs/results/masked_attention_cpu.yaml --data synthetic --out runs/masked_attention
base: ../kitti_cpu.yaml
model:
  decoder:
    masked_attention: true
