# KITTI (§4.1): the camera-facing half of the scan, x 0..80 m, y -40..40 m (the paper's Fig. 3),
# 0.2 m cells -> a 400 x 400 BEV map; z -3..1 m as is conventional for KITTI. Vehicles as one class.
encoder: afn
backbone: spcn
num_classes: 1
afn:
  x_range: [0.0, 80.0]
  y_range: [-40.0, 40.0]
  z_range: [-3.0, 1.0]
  voxel_size: [0.2, 0.2, 0.5]
pillars:  # used by the baseline override (encoder: pillars): the same ROI and cells
  x_range: [0.0, 80.0]
  y_range: [-40.0, 40.0]
  z_range: [-3.0, 1.0]
  cell_size: 0.2
