#!/bin/bash
# The consistency term side by side (benchmarks/README.md, "The consistency term"): the same short
# fine-tune of the bundled fp32 model with the camera augmentations, stage1.consistency 0, 5 and 20,
# then the benign changes of siwnet robustness on three fresh seeds, the bundled model beside them.
#   bash benchmarks/consistency_term.sh [WORK_FOLDER]   (about 20 minutes on 2 cores; needs [train])
set -euo pipefail
S=${SIWNET:-.venv/bin/siwnet}
CAM=cameras/seeingthroughfog_stereo_left.yaml
W=${1:-build/consistency}
KINDS=jpeg:60/40,exposure:0.9/1.1,blur:1,noise:3,shake:2
mkdir -p "$W"
$S synth --out "$W/data" --count 700 --seed 1 --overwrite --quiet
$S split "$W/data/labels.csv" --by group --ratios 0.85,0.15,0 --seed 0 --force
for c in 0 5 20; do
  # stage 1 for 2 epochs with the term's weight c, stage 2 off
  sed -e "s|^init: .*|init: $(pwd)/models/siwnet-demo.onnx|" -e "s|^  consistency: .*|  consistency: $c|" \
      -e "s|^  epochs: 3|  epochs: 2|" -e "/^stage2:/,/^augment:/s|^  epochs: 2|  epochs: 0|" \
      demo_model/finetune.yaml > "$W/c$c.yaml"
  $S train --config "$W/c$c.yaml" --train "$W/data/train.csv" --val "$W/data/val.csv" --calib $CAM \
      --out "$W/run-c$c" --loader-workers 1
  $S export "$W/run-c$c/siwnet.pt" --calib $CAM -o "$W/c$c.onnx"
done
for s in 44 45 46; do
  $S synth --out "$W/bench-$s" --count 20 --seed $s --drive-frames 1 --overwrite --quiet
  for model in "$W/c0.onnx" "$W/c5.onnx" "$W/c20.onnx" models/siwnet-demo.onnx; do
    $S robustness --model "$model" --data "$W/bench-$s/labels.csv" --calib $CAM --kinds $KINDS --seed $s --json \
        > "$W/bench-$s-$(basename "$model" .onnx).json"
  done
done
