# A short CPU run of configs/synthetic.yaml on the streamed synthetic world (issue 8's "does it
# learn" check): about 35 minutes on 2 cores, the untrained model validated first for comparison.
#   cowin train --config configs/synthetic_short.yaml --data synthetic --out runs/synthetic-short
base: synthetic.yaml
data:
  synthetic:
    val_scenes: 50
train:
  steps: 1300
  batch_size: 2
  lr: 3.0e-4
  warmup_steps: 100
  min_lr_ratio: 0.05
  clip_grad_norm: 1.0
  log_every: 10
  val_every: 325
  checkpoint_every: 100
  validate_first: true
  threads: 2
