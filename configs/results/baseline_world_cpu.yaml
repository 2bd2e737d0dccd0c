# The PointPillars + ResNet-50 baseline on the long schedule in the new synthetic world
# (docs/synthetic.md): configs/results/baseline_long_cpu.yaml's recipe, trained from scratch on the
# world that replaced the one its weights learned, beside configs/results/cowin_world_cpu.yaml.
#   cowin train --config configs/results/baseline_world_cpu.yaml --data synthetic --out runs/baseline_world
base: [baseline_cpu.yaml, ../schedules/long.yaml]
