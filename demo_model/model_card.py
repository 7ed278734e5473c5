"""Write models/MODEL_CARD.md from the demo model's evaluation (run by `make demo-model`).

Every figure in the card comes from the files this reads, which the same make target
writes: the evaluation JSON of `siwnet eval`, its per-frame predictions, the synthetic
test set's metadata (occlusion) and the training config.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from datetime import date
from pathlib import Path

import numpy as np
import yaml

from siwnet.runtime.machine import cpu_model

PASS, FAIL = "pass", "FAIL"


def occlusion_sigma(predictions_csv: Path, metadata_jsonl: Path) -> tuple[float, float, int, int]:
    """Mean sigma of frames whose ROI is partly hidden vs clear frames."""
    folder = metadata_jsonl.parent
    occlusion = {}
    for line in metadata_jsonl.read_text().splitlines():
        row = json.loads(line)
        occlusion[os.path.realpath(folder / row["image"])] = float(row["occlusion"])
    hidden, clear = [], []
    with open(predictions_csv, newline="") as stream:
        for row in csv.DictReader(stream):
            share = occlusion[os.path.realpath(row["image"])]
            (hidden if share > 0 else clear).append(float(row["sigma"]))
    return float(np.mean(hidden)), float(np.mean(clear)), len(hidden), len(clear)


def score_row(name: str, s: dict) -> str:
    crps = f"{s['crps']:.4f}" if s["crps"] is not None else "-"
    return (
        f"| {name} | {s['mae']:.4f} | {s['rmse']:.4f} | {s['interval_score']:.4f} | {crps} "
        f"| {s['coverage']:.3f} | {s['width']:.4f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--eval", type=Path, required=True, help="siwnet eval --json output, fp32 model")
    parser.add_argument("--eval-int8", type=Path, help="siwnet eval --json output, int8 model")
    parser.add_argument("--predictions", type=Path, required=True, help="siwnet eval --predictions output")
    parser.add_argument("--metadata", type=Path, required=True, help="metadata.jsonl of the test set")
    parser.add_argument("--config", type=Path, required=True, help="training config")
    parser.add_argument("--counts", required=True, help="train,val,conformal,test frame counts")
    parser.add_argument("--train-minutes", type=float, required=True)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args()

    result = json.loads(args.eval.read_text())
    config = yaml.safe_load(args.config.read_text())
    n_train, n_val, n_conformal, n_test = args.counts.split(",")
    siwnet, e90 = result["siwnet"], result["e90"]
    mean_mae = result["mean_target_predictor_mae"]
    hidden, clear, n_hidden, n_clear = occlusion_sigma(args.predictions, args.metadata)
    level = int(round(result["interval_level"] * 100))
    checks = [
        (
            f"MAE at most half that of always predicting the test set's own mean ({mean_mae / 2:.4f})",
            siwnet["mae"] <= mean_mae / 2,
            f"{siwnet['mae']:.4f}",
        ),
        (
            f"mean interval score below the e{level} baseline ({e90['interval_score']:.4f})",
            siwnet["interval_score"] < e90["interval_score"],
            f"{siwnet['interval_score']:.4f}",
        ),
        (f"{level}% coverage between 0.85 and 0.95", 0.85 <= siwnet["coverage"] <= 0.95, f"{siwnet['coverage']:.3f}"),
        (
            "larger mean sigma on frames whose ROI is partly hidden",
            hidden > clear,
            f"{hidden:.4f} hidden vs {clear:.4f} clear",
        ),
    ]
    s1, s2 = config["stage1"], config["stage2"]
    lines = [
        "# Model card: SIWNet demo model (synthetic data)",
        "",
        "**Trained on synthetic scenes only. Not fit for real roads.** It exists so that the tools run",
        "out of the box and so that the whole path (training, export, quantisation, runtime) is",
        "exercised end to end. Its figures say how well SIWNet learns the synthetic renderer, nothing",
        "about real winter roads. For real use, train on real data (README: training).",
        "",
        "| file | what |",
        "| --- | --- |",
        "| `siwnet-demo.onnx` | fp32, the model contract of the README, sigma scale fitted split-conformally "
        "on a conformal set |",
        "| `siwnet-demo-int8.onnx` | the same network quantised to int8 (QDQ), preprocessing and interval layer "
        "in float |",
        "",
        "## Model",
        "SIWNet as in Ojala & Seppänen (IEEE T-IV 2024): a ResNet backbone with one basic block per stage",
        "(64/128/256/512), a point head (friction f in [0, 1]) and a prediction-interval head (sigma), with",
        "a 90% highest-density interval of a truncated normal on [0, 1]; 5,038,658 parameters; input a",
        "324x324 bird's-eye view of the road ahead.",
        "",
        "## Data",
        "Rendered by `siwnet synth` through the bundled SeeingThroughFog camera (1920x1024) and warped",
        "to BEV with that camera's calibration (the runtime's warp): dry, wet, slush, snow and ice roads",
        "with lighting, shadows, dusk and vehicles ahead; grip labels from the wheel tracks with",
        "sensor-like noise (2 decimals, per-drive offset).",
        f"- training {n_train} and validation {n_val} frames (seed 1, split by drive with",
        "  `siwnet split --by group`, so no drive is in both); the validation frames are watched",
        "  during training and calibrate the int8 activation ranges;",
        f"- a conformal set of {n_conformal} frames (seed 3): the interval's sigma scale and the",
        "  e90 baseline's half width are fitted on it (the validation split, 25 drives, proved too small",
        "  for that: a scale fitted on it under-covered on new drives);",
        f"- test {n_test} frames (seed 2), never seen in training or in the conformal set.",
        "",
        "## Recipe",
        f"The paper's two stages with its optimiser settings, fewer epochs: stage 1 {s1['epochs']} epochs",
        f"(MSE, SGD lr {s1['lr']}, momentum {s1.get('momentum', 0.9)}, weight decay {s1.get('weight_decay', 1e-3)},",
        f"x{s1.get('gamma', 0.1)} every {s1['step_epochs']} epochs), stage 2 {s2['epochs']} epochs (truncated-normal",
        f"likelihood, Adam lr {s2['lr']}, weight decay {s2.get('weight_decay', 1e-3)}, "
        f"dropout {s2.get('dropout', 0.5)}),",
        f"batch {config.get('batch_size', 32)}, the paper's augmentation (flip, +-4 degrees, colour jitter 0.9-1.1).",
        "The paper trains 60 + 60 epochs (stage 2 at lr 5e-4); on 2 CPU cores one stage-1 epoch over",
        f"{n_train} frames takes minutes, and the synthetic task converges well before 60 epochs, so the",
        "epochs were cut to what a rebuild can afford, with a larger stage-2 step to match: the whole training "
        f"took {args.train_minutes:.0f} minutes on {os.cpu_count()} cores",
        f"({cpu_model()}), shared with other work at the time. After training, the interval's sigma",
        f"scale was fitted on the conformal set (`siwnet export --conformal-set`): {result['sigma_scale']:.3f}.",
        "The int8 model (`siwnet export --quantize`) keeps preprocessing and the interval layer in float",
        "and takes the picture's pixel values as its input codes, with a U8U8 stem that no CPU saturates;",
        "it is written only if it passes the int8 gate on held-out frames (its figures are in its metadata).",
        "Both models carry their self-test (graph hash and known answers), checked when they open.",
        "",
        f"## Results on the held-out synthetic test set ({result['frames']} frames)",
        "",
        f"| method | MAE | RMSE | IS{level} | CRPS | coverage | width |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        score_row("SIWNet fp32", siwnet),
    ]
    if args.eval_int8:
        int8 = json.loads(args.eval_int8.read_text())
        lines.append(score_row("SIWNet int8", int8["siwnet"]))
    lines += [
        score_row(f"e{level} baseline", e90),
        "",
        f"Friction factor units (f in [0, 1]; grip = 0.09 + 0.73 f). IS{level}: mean interval score of the",
        f"{level}% interval; e{level} baseline: the point estimate +- the {level}th percentile of absolute",
        f"conformal-set errors ({result['e90_half_width']:.4f}). Coverage with the network's own sigma",
        f"(before the sigma scale): {result['coverage_unscaled']:.3f}. Always predicting the test set's own mean "
        f"(a stricter baseline than the training mean): MAE {mean_mae:.4f}.",
        "",
        f"Frames whose ROI is partly hidden by a vehicle ahead ({n_hidden}) get a mean sigma of {hidden:.4f},",
        f"clear frames ({n_clear}) {clear:.4f}.",
        "",
        "| bar | result | |",
        "| --- | --- | --- |",
    ]
    lines += [f"| {text} | {value} | {PASS if ok else FAIL} |" for text, ok, value in checks]
    lines += [
        "",
        "## Reproduce",
        "`make demo-model` renders the data, trains, exports (fp32 and int8), evaluates and writes this",
        f"card. Written {date.today().isoformat()}.",
        "",
    ]
    args.output.write_text("\n".join(lines))
    failed = [text for text, ok, _ in checks if not ok]
    if failed:
        raise SystemExit("demo model misses its bar: " + "; ".join(failed))


if __name__ == "__main__":
    main()
