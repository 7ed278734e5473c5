# The robust recipe (docs/training.md, "Camera augmentations") as a fine-tune of the bundled fp32
# model (`make demo-model-robust`): the camera's changes applied to the frame before the warp in
# stage 1, the sigma head retrained on degraded frames in stage 2. `augment.camera.enabled: false`
# and `stage2.degrade: false` give the paper's recipe back. Paths come from the make target.
seed: 0
batch_size: 32
cache: true
init: ../models/siwnet-demo.onnx
trained_on: "synthetic winter road scenes (siwnet synth, SeeingThroughFog camera geometry); NOT real roads"
stage1:
  epochs: 3
  lr: 0.01
  momentum: 0.9
  weight_decay: 0.001
  step_epochs: 2
  gamma: 0.1
  freeze_batch_norm: true   # the ONNX model's BatchNorm is folded into its convolutions
  consistency: 0.0
stage2:
  epochs: 2
  lr: 0.001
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
