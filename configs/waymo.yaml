# Waymo Open Dataset (§4.1), vehicle frame (z = 0 near the ground): x and y -51.2..51.2 m at 0.2 m
# -> 512 x 512 (the labels reach 75 m: model.grid x/y -76.8..76.8 with 0.3 m cells is the override
# for that), z -2..4 m as OpenPCDet's Waymo range, in 0.5 m height bins. Vehicles as one class.
model:
  encoder: afn
  backbone: spcn
  num_classes: 1
  grid:
    x_range: [-51.2, 51.2]
    y_range: [-51.2, 51.2]
    z_range: [-2.0, 4.0]
    cell_size: 0.2
  afn:
    height_bin: 0.5
