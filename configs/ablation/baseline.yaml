# Ablation row 1 (§4.4, on SemanticKITTI): PointPillars encoder + ResNet-50 backbone + the same
# mask decoder; no GGIT anywhere (PointPillars makes none). Its pillars are the cells of the
# base's model.grid, the ROI and cells every row shares.
base: ../semantickitti.yaml
model:
  encoder: pillars
  backbone: resnet50
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
