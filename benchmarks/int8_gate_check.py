"""Is the int8 gate right? Exports from many activation sets, each gated, then measured on fresh frames.

    siwnet synth --out work/gate/activation --calib examples/camera.yaml --count 600 --seed 4001
    siwnet synth --out work/gate/held-out --calib examples/camera.yaml --count 600 --seed 4002 --drive-frames 1
    for s in 5001 5002 5003; do siwnet synth --out work/gate/fresh-$s --calib examples/camera.yaml \\
        --count 100 --seed $s --drive-frames 1; done
    python benchmarks/int8_gate_check.py --activation work/gate/activation --held-out work/gate/held-out \\
        --fresh work/gate/fresh-5001 work/gate/fresh-5002 work/gate/fresh-5003 examples \\
        --calib examples/camera.yaml [--exports 20] [--int8 models/siwnet-demo-int8.onnx]

With --int8, first the p99 |friction diff| and |bound diff| of that model from the fp32 model
on each fresh set, as this CPU's kernels compute it and as its QDQ graph defines it (every
optimisation off). Then, for each of --exports activation sets drawn from the activation
pool (sizes from 4 to 240 frames, some of one lighting or one road state only: weak sets on
purpose, so that some exports should fail), the bundled fp32 model is quantised with the
export's recipe and held to the export's int8 gate on a draw of 200-400 frames of the
held-out pool; every export, passed or refused, is then measured on the fresh sets. The gate
is right when every export it passes holds p99 <= 0.01 (friction) on every fresh set.
A fresh-set folder is a `siwnet synth` folder (its labels.csv) or any folder with a
labels.csv. Needs the [train] extra. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from siwnet.calibration.reading import load_calibration
from siwnet.export import ExportError
from siwnet.export.activation_frames import list_frames, load_frames
from siwnet.export.drift import Conditions, measure_drift
from siwnet.export.quantize import Recipe, requantize_contract_model
from siwnet.labelled.bev_source import BevSource
from siwnet.models import DEFAULT_MODEL

OUTPUTS = ("friction", "lower", "upper")
LIMIT = 0.01


def outputs(model: onnx.ModelProto, bevs: np.ndarray, kernels: bool = True) -> dict[str, np.ndarray]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    if not kernels:
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    parts = [session.run(list(OUTPUTS), {"bev": bevs[i : i + 8]}) for i in range(0, len(bevs), 8)]
    return {name: np.concatenate([p[k] for p in parts]) for k, name in enumerate(OUTPUTS)}


def p99s(ours: dict[str, np.ndarray], reference: dict[str, np.ndarray]) -> tuple[float, float]:
    """(friction, bounds) p99 |difference|; bounds: the larger of lower's and upper's."""
    p99 = {n: float(np.percentile(np.abs(ours[n].astype(np.float64) - reference[n]), 99)) for n in OUTPUTS}
    return p99["friction"], max(p99["lower"], p99["upper"])


def subset(conditions: Conditions, index: np.ndarray) -> Conditions:
    return Conditions(tuple(conditions.road_states[i] for i in index), tuple(conditions.lightings[i] for i in index))


def activation_draws(count: int, conditions: Conditions, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """(description, indices) of `count` activation sets: sizes 4 ... 240, every third one narrow."""
    rng = np.random.default_rng(seed)
    sizes = (4, 8, 16, 32, 64, 120, 240)
    narrow = [("lighting", light) for light in ("overcast", "sunny", "dusk")] + [("state", s) for s in ("dry", "snow")]
    draws = []
    for k in range(count):
        size = sizes[k % len(sizes)]
        pool = np.arange(len(conditions.road_states))
        what = f"{size} random"
        if k % 3 == 2:
            kind, value = narrow[(k // 3) % len(narrow)]
            values = conditions.lightings if kind == "lighting" else conditions.road_states
            pool = np.array([i for i, v in enumerate(values) if v == value])
            size = min(size, len(pool))
            what = f"{size} {value} only"
        draws.append((what, np.sort(rng.choice(pool, size, replace=False))))
    return draws


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="fp32 contract model (default: the bundled one)")
    parser.add_argument("--activation", type=Path, required=True, help="synth folder: the activation pool")
    parser.add_argument("--held-out", type=Path, required=True, help="synth folder: the gate's pool")
    parser.add_argument("--fresh", type=Path, nargs="+", required=True, help="folders with a labels.csv")
    parser.add_argument("--calib", required=True)
    parser.add_argument("--exports", type=int, default=20)
    parser.add_argument("--int8", help="an int8 model to measure on the fresh sets first")
    args = parser.parse_args(argv)
    calibration = load_calibration(args.calib)
    fp32 = onnx.load(args.model)
    fresh = {}
    for folder in args.fresh:
        bevs = np.stack([BevSource(calibration).load(p) for p in list_frames(folder / "labels.csv")[0]])
        fresh[folder.name] = (bevs, outputs(fp32, bevs))
    print(
        f"onnxruntime {ort.__version__}; fresh sets: "
        + ", ".join(f"{n} ({len(b)} frames)" for n, (b, _) in fresh.items()),
        flush=True,
    )
    if args.int8:
        int8 = onnx.load(args.int8)
        print(
            f"\n{args.int8}: p99 |diff| from fp32, kernels / QDQ arithmetic\n\n"
            "| set | frames | friction | bounds | max abs kernels - QDQ |\n|---|---:|---:|---:|---:|"
        )
        for name, (bevs, reference) in fresh.items():
            kernels, graph = outputs(int8, bevs), outputs(int8, bevs, kernels=False)
            (fk, bk), (fg, bg) = p99s(kernels, reference), p99s(graph, reference)
            gap = max(float(np.max(np.abs(kernels[n] - graph[n]))) for n in OUTPUTS)
            print(f"| {name} | {len(bevs)} | {fk:.4f} / {fg:.4f} | {bk:.4f} / {bg:.4f} | {gap:.1e} |", flush=True)
    if args.exports <= 0:
        return 0
    activation_bevs, _, activation_conditions = load_frames(args.activation / "labels.csv", calibration)
    held_bevs, held_friction, held_conditions = load_frames(args.held_out / "labels.csv", calibration)
    if activation_conditions is None or held_conditions is None:
        parser.error("the activation and held-out pools need their metadata.jsonl (siwnet synth folders)")
    rng = np.random.default_rng(1)
    print(
        "\n| export | activation frames | gate frames | gate p99 / bound | gate | fresh-set p99 friction | "
        "holds <= 0.01 |\n|---:|---|---:|---|---|---|---|",
        flush=True,
    )
    passed = wrong = 0
    for k, (what, index) in enumerate(activation_draws(args.exports, activation_conditions)):
        gate_index = np.sort(rng.choice(len(held_bevs), int(rng.integers(200, 401)), replace=False))
        model = requantize_contract_model(fp32, activation_bevs[index], Recipe())
        try:
            report = measure_drift(
                fp32, model, held_bevs[gate_index], held_friction[gate_index], subset(held_conditions, gate_index)
            )
        except ExportError as error:
            print(f"| {k} | {what} | {len(gate_index)} | - | refused: {error} | | |", flush=True)
            continue
        fresh_p99 = [p99s(outputs(model, bevs), reference)[0] for bevs, reference in fresh.values()]
        holds = max(fresh_p99) <= LIMIT
        passed += report.ok
        wrong += report.ok and not holds
        print(
            f"| {k} | {what} | {report.frames} | {report.friction_p99:.4f} / {report.friction_p99_bound:.4f} | "
            f"{'pass' if report.ok else 'refused'} | {' '.join(f'{p:.4f}' for p in fresh_p99)} | "
            f"{'yes' if holds else 'NO'} |",
            flush=True,
        )
    print(
        f"\n{passed} of {args.exports} exports passed the gate; {wrong} of those missed p99 <= {LIMIT} on a fresh set"
    )
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main())
