# The paper's recipe (Ojala & Seppanen 2024); these are also the built-in defaults.
# Data paths are relative to this file; --train/--val/--calib/--out on the command line override them.
train: ""
val: ""
calib: ""
out: runs/paper
seed: 0
batch_size: 32
cache: true
stage1:          # backbone + point head, MSE
  epochs: 60
  lr: 0.1
  momentum: 0.9
  weight_decay: 0.001
  step_epochs: 20
  gamma: 0.1
stage2:          # PI head on the frozen backbone, truncated-normal likelihood
  epochs: 60
  lr: 0.0005
  weight_decay: 0.001
  dropout: 0.5
augment:
  hflip: true
  rotation_deg: 4.0
  colour_jitter: 0.1
