# Ablation row 2 (§4.4): + AFN, replacing PointPillars (its GGIT tokens still off).
base: ../semantickitti.yaml
model:
  encoder: afn
  backbone: resnet50
  afn:
    use_ggit: false
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
