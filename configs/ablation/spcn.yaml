# Ablation row 3 (§4.4): + SPCN, replacing ResNet-50 (GGIT still off).
base: ../semantickitti.yaml
model:
  encoder: afn
  backbone: spcn
  afn:
    use_ggit: false
  spcn:
    use_ggit: false
  decoder:
    use_ggit: false
