# SemanticKITTI (§4.1): the whole 360-degree scan, x and y -40..40 m (MaskBEV's range, paper-notes),
# 0.2 m cells -> 400 x 400, z -3..1 m in 0.5 m height bins; vehicles as one class (static vehicle
# instances, §4.1). The ablation rows (configs/ablation/) all share this model.grid.
model:
  encoder: afn
  backbone: spcn
  num_classes: 1
  grid:
    x_range: [-40.0, 40.0]
    y_range: [-40.0, 40.0]
    z_range: [-3.0, 1.0]
    cell_size: 0.2
  afn:
    height_bin: 0.5
