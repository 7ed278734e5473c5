# The bundled demo model: the paper's recipe with the epochs a 2-core CPU can afford.
# Paths come from `make demo-model` (--train/--val/--calib/--out).
seed: 0
batch_size: 32
cache: true
trained_on: "synthetic winter road scenes (siwnet synth, SeeingThroughFog camera geometry); NOT real roads"
stage1:
  epochs: 6
  lr: 0.1
  momentum: 0.9
  weight_decay: 0.001
  step_epochs: 4
  gamma: 0.1
stage2:            # 10 epochs instead of 60: a larger step (paper: 5e-4) so the head still converges
  epochs: 10
  lr: 0.002
  weight_decay: 0.001
  dropout: 0.5
augment:
  hflip: true
  rotation_deg: 4.0
  colour_jitter: 0.1
