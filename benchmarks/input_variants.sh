#!/bin/bash
# SIWNet with its input picture changed before the backbone (benchmarks/input_variants.py: brightness
# or grey), trained by the bundled model's recipe on its data, beside the bundled model
# (benchmarks/README.md, "The input picture changed before the network"): siwnet eval on seed 2
# (300 frames), siwnet robustness on the fresh seeds 331-333 (60 frames each, one per drive).
#   bash benchmarks/input_variants.sh brightness|grey [WORK_FOLDER]   (about 35 minutes on 2 cores; needs [train])
set -euo pipefail
S=${SIWNET:-.venv/bin/siwnet}
P=${PYTHON:-.venv/bin/python}
CAM=cameras/seeingthroughfog_stereo_left.yaml
VARIANT=${1:?usage: bash benchmarks/input_variants.sh brightness|grey [WORK_FOLDER]}
W=${2:-build/input-variants}
KINDS=jpeg:60/40,exposure:0.9/1.1,blur:1/3,noise:3,shake:2,fog:0.6,low-light:0.3
mkdir -p "$W"
[ -f "$W/data/train.csv" ] || {
  $S synth --out "$W/data" --count 1200 --seed 1 --overwrite --quiet
  $S synth --out "$W/calib" --count 600 --seed 3 --overwrite --quiet
  $S synth --out "$W/test" --count 300 --seed 2 --overwrite --quiet
  $S split "$W/data/labels.csv" --by group --ratios 0.85,0.15,0 --seed 0 --force
}
$P benchmarks/input_variants.py "$VARIANT" train --config demo_model/train.yaml --train "$W/data/train.csv" \
    --val "$W/data/val.csv" --calib $CAM --out "$W/run-$VARIANT"
$P benchmarks/input_variants.py "$VARIANT" export "$W/run-$VARIANT/siwnet.pt" --conformal-set "$W/calib/labels.csv" \
    --calib $CAM -o "$W/siwnet-$VARIANT.onnx"
for model in "$W/siwnet-$VARIANT.onnx" models/siwnet-demo.onnx; do
  name=$(basename "$model" .onnx)
  $S eval --model "$model" --data "$W/test/labels.csv" --calib $CAM --json > "$W/eval-$name.json"
  for s in 331 332 333; do
    [ -f "$W/bench-$s/labels.csv" ] || $S synth --out "$W/bench-$s" --count 60 --seed $s --drive-frames 1 --overwrite --quiet
    $S robustness --model "$model" --data "$W/bench-$s/labels.csv" --calib $CAM --kinds $KINDS --seed $s --json \
        > "$W/bench-$s-$name.json"
  done
done
