# Ablation row 5 (§4.4): the full Co-Win, GGIT also in every decoder layer (§3.3).
base: ../semantickitti.yaml
model:
  encoder: afn
  backbone: spcn
  afn:
    use_ggit: true
  spcn:
    use_ggit: true
  decoder:
    use_ggit: true
