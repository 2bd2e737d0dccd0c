# Issue 27 item 4: the full model on the new world for the 2-hour budget of two CPU cores, with the
# convergence study's learning rate. configs/results/cowin_world_cpu.yaml's recipe with lr 1e-3,
# which beat 3e-4 on both seeds at 1,800 steps (docs/results.md "The convergence study": +5.5 and
# +4.7 mask AP50), and 8,000 steps: its run took 107 minutes alone on the 2-core AMD EPYC,
# periodic validations included (docs/results/train_world_2h.json).
#   cowin train --config configs/results/cowin_world_2h_cpu.yaml --data synthetic --out runs/cowin_world_2h --max-minutes 115
base: [../kitti_cpu.yaml, ../schedules/long.yaml]
train:
  lr: 1.0e-3
  steps: 8000
  val_every: 2000
