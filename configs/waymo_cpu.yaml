# A short Waymo-layout run at the CPU budget: kitti_cpu.yaml's network on a square
# around the sensor (x, y -35.2..35.2 m at 0.4 m cells: 176 x 176), trained on a folder written by
#   cowin generate --format waymo --out runs/waymo-synth --segments 6 --frames-per-segment 10 --seed 7
#   cowin train --config configs/waymo_cpu.yaml --data runs/waymo-synth --out runs/waymo-cpu
# Waymo labels all around the car: no camera view, no ignore wedge.
base: kitti_cpu.yaml
model:
  grid:
    x_range: [-35.2, 35.2]
    y_range: [-35.2, 35.2]
    z_range: [-2.0, 4.0]  # the vehicle frame: z = 0 near the ground (configs/waymo.yaml)
data:
  num_workers: 0  # 2 threads load in-process, as this row ran (configs/schedules/long.yaml says why)
train:
  steps: 300
  warmup_steps: 30
  val_every: 300
  threads: 2
