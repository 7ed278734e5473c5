#!/bin/bash
# The robust recipe trained from scratch beside the bundled model (benchmarks/README.md, "Robustness
# to the camera"): demo_model/robust.yaml on the bundled model's data (siwnet synth --count 1200
# --seed 1, split by drive), exported with the conformal scale of seed 3; then the benign changes of
# siwnet robustness on seeds 44-46 (20 frames each, one per drive) and siwnet eval on seed 2 (300
# frames), both models.
#   bash benchmarks/robust_from_scratch.sh [WORK_FOLDER]   (about 35 minutes on 2 cores; needs [train])
set -euo pipefail
S=${SIWNET:-.venv/bin/siwnet}
CAM=cameras/seeingthroughfog_stereo_left.yaml
W=${1:-build/robust-scratch}
KINDS=jpeg:60/40,exposure:0.9/1.1,blur:1,noise:3,shake:2
mkdir -p "$W"
$S synth --out "$W/data" --count 1200 --seed 1 --overwrite --quiet
$S synth --out "$W/calib" --count 600 --seed 3 --overwrite --quiet
$S synth --out "$W/test" --count 300 --seed 2 --overwrite --quiet
$S split "$W/data/labels.csv" --by group --ratios 0.85,0.15,0 --seed 0 --force
$S train --config demo_model/robust.yaml --train "$W/data/train.csv" --val "$W/data/val.csv" --calib $CAM \
    --out "$W/run" --loader-workers 1
$S export "$W/run/siwnet.pt" --conformal-set "$W/calib/labels.csv" --calib $CAM -o "$W/siwnet-robust.onnx"
for model in "$W/siwnet-robust.onnx" models/siwnet-demo.onnx; do
  name=$(basename "$model" .onnx)
  $S eval --model "$model" --data "$W/test/labels.csv" --calib $CAM --json > "$W/eval-$name.json"
  for s in 44 45 46; do
    $S synth --out "$W/bench-$s" --count 20 --seed $s --drive-frames 1 --overwrite --quiet
    $S robustness --model "$model" --data "$W/bench-$s/labels.csv" --calib $CAM --kinds $KINDS --seed $s --json \
        > "$W/bench-$s-$name.json"
  done
done
