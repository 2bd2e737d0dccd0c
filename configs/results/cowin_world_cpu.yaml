# The full model on the long schedule in the new synthetic world (docs/synthetic.md: layouts,
# density, clutter, terrain, sensor model): configs/results/cowin_long_cpu.yaml's recipe, trained
# from scratch on the world that replaced the one its weights learned.
#   cowin train --config configs/results/cowin_world_cpu.yaml --data synthetic --out runs/cowin_world
base: [../kitti_cpu.yaml, ../schedules/long.yaml]
