# The robust recipe from scratch (benchmarks/robust_from_scratch.sh): demo_model/train.yaml, the
# bundled model's recipe, with the camera augmentations in stage 1 and the sigma head trained on
# degraded frames in stage 2 (docs/training.md, "Camera augmentations"). Measured, not bundled:
# benchmarks/README.md, "Robustness to the camera".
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
  degrade: true
augment:
  hflip: true
  rotation_deg: 4.0
  colour_jitter: 0.1
  camera:
    enabled: true
    p: 0.5
    jpeg_quality: [25, 95]
    exposure: [0.7, 1.3]
    gamma: [0.8, 1.25]
    noise: 4.0
    blur: 1.5
    shake: 3.0
    p_degrade: 0.5
