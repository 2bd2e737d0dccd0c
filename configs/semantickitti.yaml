# SemanticKITTI (§4.1): the whole 360-degree scan, x and y -40..40 m (MaskBEV's range, paper-notes),
# 0.2 m cells -> 400 x 400; vehicles as one class (static vehicle instances, §4.1).
encoder: afn
backbone: spcn
num_classes: 1
afn:
  x_range: [-40.0, 40.0]
  y_range: [-40.0, 40.0]
  z_range: [-3.0, 1.0]
  voxel_size: [0.2, 0.2, 0.5]
pillars:
  x_range: [-40.0, 40.0]
  y_range: [-40.0, 40.0]
  z_range: [-3.0, 1.0]
  cell_size: 0.2
