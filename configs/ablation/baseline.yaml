# Ablation row 1 (§4.4, on SemanticKITTI): PointPillars encoder + ResNet-50 backbone + the same
# mask decoder; no GGIT anywhere (PointPillars makes none).
base: ../semantickitti.yaml
encoder: pillars
backbone: resnet50
spcn:
  use_ggit: false
decoder:
  use_ggit: false
