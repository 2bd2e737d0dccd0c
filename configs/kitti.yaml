# KITTI (§4.1): the camera-facing half of the scan, x 0..80 m, y -40..40 m (the paper's Fig. 3),
# 0.2 m cells -> a 400 x 400 BEV map; z -3..1 m as is conventional for KITTI, in 0.5 m height bins
# (AFN). Vehicles as one class. model.grid is the one ROI of both encoders (the baseline's too).
model:
  encoder: afn
  backbone: spcn
  num_classes: 1
  grid:
    x_range: [0.0, 80.0]
    y_range: [-40.0, 40.0]
    z_range: [-3.0, 1.0]
    cell_size: 0.2
  afn:
    height_bin: 0.5
