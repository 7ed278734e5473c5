"""Stage-2 variants of the sigma head on the demo model's frozen backbone, side by side.

Every variant trains a new sigma head (siwnet.training.sigma_head) on cached head inputs
(demo_model/head_inputs.py), gets its split-conformal sigma scale from the same
conformal set, and is scored on the same held-out test sets of fresh seeds: MAE, RMSE,
IS90, CRPS, coverage, width, and mean sigma on frames whose ROI is partly hidden against
clear ones. The backbone, hence f_hat and the MAE, is the same for all.

    python demo_model/sigma_study.py --cache work/u/cache [--markdown]

CACHE holds train.npz (frames the backbone was trained on), val.npz (its validation split,
never trained on), heldout.npz (fresh seeds), calib.npz (the conformal set) and the test sets
indep.npz, drives-test.npz (make uncertainty-study writes them all).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from siwnet.labelled import metrics
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm
from siwnet.training.sigma_head import head_sigma, train_head
from siwnet.training.train_config import Stage2

LEVEL = DEFAULT_INTERVAL_LEVEL
BUNDLED_SCALE = 0.90292338  # the bundled model's sigma scale: its cached sigma includes it
TESTS = ("indep", "drives-test")

# name -> (training frames, stage-2 settings); None: the bundled head as it is.
DEMO = Stage2(epochs=10, lr=0.002, weight_decay=0.001, dropout=0.5)
VARIANTS = {
    "bundled head (train split, 10 epochs, augmented)": None,
    "train split, 10 epochs (paper recipe)": ("train", DEMO),
    "train split, 60 epochs": ("train", dataclasses.replace(DEMO, epochs=60)),
    "train split, 60 epochs, no f input": ("train", dataclasses.replace(DEMO, epochs=60, friction_input=False)),
    "held-out val split, 10 epochs": ("val", DEMO),
    "held-out val split, 60 epochs": ("val", dataclasses.replace(DEMO, epochs=60)),
    "held-out val split, 60 epochs, no f input": ("val", dataclasses.replace(DEMO, epochs=60, friction_input=False)),
    "held-out val split, 200 epochs, lr 5e-4": ("val", dataclasses.replace(DEMO, epochs=200, lr=5e-4)),
    "held-out fresh seed (400 frames), 60 epochs": ("heldout", dataclasses.replace(DEMO, epochs=60)),
    "held-out val + fresh seed (582 frames), 60 epochs": ("val+heldout", dataclasses.replace(DEMO, epochs=60)),
    "train + held-out (882 frames), 60 epochs": ("train+val+heldout", dataclasses.replace(DEMO, epochs=60)),
}


def load(cache: Path, name: str) -> dict:
    with np.load(cache / f"{name}.npz") as data:
        return {k: data[k] for k in data.files}


def sigma_of(variant, sets, seed):
    """Raw sigma (no scale) per set name for a variant."""
    if variant is None:
        return {name: s["sigma"] / BUNDLED_SCALE for name, s in sets.items()}
    source, stage2 = variant
    parts = [sets[name] for name in source.split("+")]
    train = {key: np.concatenate([p[key] for p in parts]) for key in ("features", "friction", "target")}
    head = train_head(train["features"], train["friction"], train["target"], stage2, seed=seed)
    zero = not stage2.friction_input
    return {
        name: head_sigma(head, s["features"], 0 * s["friction"] if zero else s["friction"]) for name, s in sets.items()
    }


def scores(s: dict, sigma: np.ndarray) -> dict:
    lower, upper = truncnorm.hdi(s["friction"], sigma, LEVEL)
    out = metrics.score(s["target"], s["friction"], lower, upper, LEVEL, sigma=sigma).as_dict()
    hidden = s["occlusion"] > 0
    out["sigma_hidden"] = float(np.mean(sigma[hidden])) if hidden.any() else float("nan")
    out["sigma_clear"] = float(np.mean(sigma[~hidden]))
    return out


def e90_row(sets, test: str) -> dict:
    calib, s = sets["calib"], sets[test]
    half = metrics.e90_half_width(calib["target"], calib["friction"], LEVEL)
    lower, upper = metrics.e90_interval(s["friction"], half)
    return metrics.score(s["target"], s["friction"], lower, upper, LEVEL).as_dict()


def run(cache: Path, seed: int = 0, only: str = "") -> dict:
    sets = {name: load(cache, name) for name in ("train", "val", "heldout", "calib", *TESTS)}
    table = {"frames": {k: int(len(v["target"])) for k, v in sets.items()}, "variants": {}}
    for test in TESTS:
        table.setdefault("e90", {})[test] = e90_row(sets, test)
    for name, variant in VARIANTS.items():
        if only not in name:
            continue
        started = time.perf_counter()
        sigma = sigma_of(variant, sets, seed)
        fitted = metrics.conformal_sigma_scale(
            sets["calib"]["target"], sets["calib"]["friction"], sigma["calib"], LEVEL
        )
        table["variants"][name] = {
            "sigma_scale": fitted.scale,
            "seconds": time.perf_counter() - started,
            **{test: scores(sets[test], sigma[test] * fitted.scale) for test in TESTS},
        }
    return table


def markdown(table: dict) -> str:
    lines = []
    for test in TESTS:
        e90 = table["e90"][test]
        lines += [
            f"**{test}** ({table['frames'][test]} frames; e90 interval score {e90['interval_score']:.4f}, "
            f"coverage {e90['coverage']:.3f})",
            "",
            "| variant | MAE | RMSE | IS90 | vs e90 | CRPS | coverage | width | sigma hidden / clear | scale |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for name, row in table["variants"].items():
            r = row[test]
            lines.append(
                f"| {name} | {r['mae']:.4f} | {r['rmse']:.4f} | {r['interval_score']:.4f} "
                f"| {100 * (r['interval_score'] / e90['interval_score'] - 1):+.0f}% | {r['crps']:.4f} "
                f"| {r['coverage']:.3f} | {r['width']:.4f} "
                f"| {r['sigma_hidden']:.3f} / {r['sigma_clear']:.3f} = {r['sigma_hidden'] / r['sigma_clear']:.2f}x "
                f"| {row['sigma_scale']:.3f} |"
            )
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, required=True, help="folder of head-input .npz files")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--markdown", action="store_true", help="tables instead of JSON")
    parser.add_argument("--only", default="", help="only the variants whose name holds this text")
    args = parser.parse_args()
    table = run(args.cache, args.seed, args.only)
    print(markdown(table) if args.markdown else json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
