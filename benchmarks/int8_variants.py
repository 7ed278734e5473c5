"""Ways to quantise SIWNet, side by side: drift from fp32 and onnxruntime CPU latency.

    python benchmarks/int8_variants.py [--checkpoint C.pt|M.onnx] --activation-frames CSV_OR_DIR \\
        [--held-out-frames CSV_OR_DIR] \\
        --calib C --frames DIR [--out DIR] [--quick]

Builds, from one checkpoint and one split of activation frames (the one `siwnet export --quantize`
uses), the int8 model as shipped and one variant per design choice it made:
  shipped               min/max ranges, backbone only (heads float), pixel-code input with a
                        U8U8 stem (one zero point chosen for its weights, GPTQ rounding,
                        bias correction: siwnet.export.stem_fit) and U8S8 elsewhere, no
                        channel flip (the stem takes BGR)
  stem-128              the stem's uint8 weights rounded to nearest under the zero point 128
                        (the recipe until the stem fit: Recipe(stem_fit="none"))
  stem-nearest          the stem fit with plain rounding instead of GPTQ's (Recipe(stem_fit="nearest"))
  entropy               entropy (KL) activation ranges instead of min/max
  heads-quantised       the heads after the global pool quantised too
  s8s8                  int8 activations (S8S8 kernels) instead of uint8
  elementwise-pre       plain preprocessing: a channel flip (reversed Slice) into the RGB
                        stem, then a multiply and an add by [1, 3, 1, 1] constants (with the
                        earlier 7-bit normalised input: the pixel stem needs the export's own)
  whole-graph           onnxruntime's default: the whole contract graph (preprocessing and
                        interval layer included) quantised, min/max ranges
  fp32-elementwise-pre  no quantisation: the fp32 network behind the plain preprocessing
                        (what the fp32 export gains from its own, which is the shipped one's)
measures each one's drift from the fp32 export on the held-out frames (the export's int8
gate: at least 200 frames of every state and lighting, p99 friction 0.01 and p99 bounds 0.02
with their bounds for new frames, MAE change 0.005), then times them all with
benchmarks/compare_engines.py (onnxruntime CPU, 2 cores, batch 1, alternating) next to
the fp32 export. Prints one markdown table.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BUNDLED_MODEL = REPO / "models" / "siwnet-demo.onnx"
VARIANTS = (
    "shipped",
    "stem-128",
    "stem-nearest",
    "entropy",
    "heads-quantised",
    "s8s8",
    "elementwise-pre",
    "whole-graph",
    "fp32-elementwise-pre",
)
ALL_HEAD_OPS = (
    "Conv",
    "Relu",
    "Add",
    "MaxPool",
    "ReduceMean",
    "Reshape",
    "Gemm",
    "Sigmoid",
    "Concat",
    "Squeeze",
    "Unsqueeze",
)


def elementwise_preprocessing(checkpoint):
    """Plain preprocessing and network graphs: flip on the channel axis, transpose, cast,
    multiply and add by [1, 3, 1, 1] constants, then the network with its RGB stem."""
    import torch

    from siwnet.export import onnx_export
    from siwnet.export.onnx_export import DeployedSIWNet

    deployed = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std)

    class Elementwise(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("scale", deployed.pixel_scale.clone())
            self.register_buffer("offset", deployed.pixel_offset.clone())

        def forward(self, bev):
            return bev.flip(3).permute(0, 3, 1, 2).to(torch.float32) * self.scale + self.offset

    class RgbNetwork(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.model = deployed.model

        def forward(self, x):
            friction, sigma, _ = self.model(x)
            return friction, sigma

    pixels = torch.zeros(2, 324, 324, 3, dtype=torch.uint8)
    pre = onnx_export.trace(Elementwise(), (pixels,), [onnx_export.INPUT_NAME], [onnx_export.NETWORK_INPUT])
    network = onnx_export.trace(
        RgbNetwork(), (torch.zeros(2, 3, 324, 324),), [onnx_export.NETWORK_INPUT], onnx_export.NETWORK_OUTPUTS
    )
    return pre, network


def whole_graph(fp32_export, activation_bevs):
    """onnxruntime's quantiser on the whole contract graph, its defaults (min/max, all operator types)."""
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.frames = iter(activation_bevs)

        def get_next(self):
            bev = next(self.frames, None)
            return None if bev is None else {"bev": bev[None]}

    with tempfile.TemporaryDirectory() as folder:
        onnx.save(fp32_export, f"{folder}/fp32.onnx")
        quant_pre_process(f"{folder}/fp32.onnx", f"{folder}/prepared.onnx")
        quantize_static(
            f"{folder}/prepared.onnx", f"{folder}/int8.onnx", Reader(), quant_format=QuantFormat.QDQ, per_channel=True
        )
        return onnx.load(f"{folder}/int8.onnx")


def build_variants(args, out: Path) -> dict[str, str]:
    """name -> drift description; writes out/<name>.onnx and out/fp32.onnx."""
    from siwnet.calibration.reading import load_calibration
    from siwnet.export import onnx_export, quantize
    from siwnet.export.activation_frames import load_activation_frames
    from siwnet.export.drift import measure_drift
    from siwnet.export.from_onnx import load_weights
    from siwnet.export.onnx_export import build_model, save_model, set_metadata
    from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, QUANTIZATION_KEY

    checkpoint = load_weights(args.checkpoint)
    split = load_activation_frames(
        args.activation_frames, load_calibration(args.calib) if args.calib else None, args.held_out_frames
    )
    fp32, _ = build_model(checkpoint)
    save_model(fp32, out / "fp32.onnx")
    pre, network, post = onnx_export.float_parts(checkpoint, DEFAULT_INTERVAL_LEVEL, 1.0)
    recipes = {
        "shipped": quantize.Recipe(),
        "stem-128": quantize.Recipe(stem_fit="none"),
        "stem-nearest": quantize.Recipe(stem_fit="nearest"),
        "entropy": quantize.Recipe(ranges="entropy"),
        "heads-quantised": quantize.Recipe(op_types=ALL_HEAD_OPS),
        "s8s8": quantize.Recipe(activations="int8"),
    }
    drift = {}
    for name in args.variants:
        if name == "fp32-elementwise-pre":
            model = onnx_export.contract_model(
                checkpoint, *elementwise_preprocessing(checkpoint), post, DEFAULT_INTERVAL_LEVEL, 1.0, "none"
            )
        elif name == "whole-graph":
            model = whole_graph(fp32, split.activation_bevs)
            set_metadata(model, {p.key: p.value for p in fp32.metadata_props} | {QUANTIZATION_KEY: "int8-qdq"})
        else:
            front, body = elementwise_preprocessing(checkpoint) if name == "elementwise-pre" else (pre, network)
            recipe = recipes.get(name, quantize.Recipe())
            if name == "elementwise-pre":  # its preprocessing is the point: no pixel stem in front of it
                recipe = quantize.Recipe(pixel_stem=False, half_range_input=True)
            model = onnx_export.contract_model(
                checkpoint,
                *quantize.quantize_network(body, front, split.activation_bevs, recipe),
                post,
                DEFAULT_INTERVAL_LEVEL,
                1.0,
                quantize.QUANTIZATION_BY_ACTIVATIONS[recipe.activations],
            )
        save_model(model, out / f"{name}.onnx")
        report = measure_drift(fp32, model, split.holdout_bevs, split.holdout_friction, split.holdout_conditions)
        mae = "" if report.mae_change is None else f"{report.mae_change:+.4f}"
        drift[name] = (
            f"{report.friction_p99:.4f} | {report.bound_p99:.4f} | {mae} | {'within' if report.ok else 'REFUSED'}"
        )
        print(f"{name}: {report.describe()}", file=sys.stderr, flush=True)
    return drift


def time_variants(args, out: Path, names: list[str]) -> dict[str, str]:
    """name -> 'median | p99' model latency from one compare_engines run."""
    results = out / "timing.md"
    command = [
        sys.executable,
        str(REPO / "benchmarks" / "compare_engines.py"),
        "--model",
        str(out / "fp32.onnx"),
        "--int8",
        str(out / "shipped.onnx"),
        "--checkpoint",
        args.checkpoint,
        "--frames",
        args.frames,
        "--calib",
        args.calib,
        "--engines",
        "ort-fp32",
        "--output",
        str(results),
    ]
    command += [f"--onnx={name}={out / (name + '.onnx')}" for name in names]
    command += ["--quick"] if args.quick else ["--rounds", str(args.rounds), "--block", "20"]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    timing = {}
    for line in results.read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) > 5 and cells[0].endswith("(onnxruntime CPU)"):
            timing[cells[0].removesuffix(" (onnxruntime CPU)")] = f"{cells[2]} | {cells[3]}"
        elif len(cells) > 5 and cells[0].startswith("(b)"):
            timing["fp32"] = f"{cells[2]} | {cells[3]}"
    return timing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--checkpoint",
        default=str(BUNDLED_MODEL),
        help="a .pt checkpoint, or a float .onnx model read back exactly (default: the bundled model)",
    )
    parser.add_argument("--activation-frames", required=True, help="labels CSV or image folder, as for siwnet export")
    parser.add_argument("--held-out-frames", help="the int8 gate's frames, as for siwnet export (at least 200)")
    parser.add_argument("--calib", help="camera file, as for `siwnet export --calib`")
    parser.add_argument("--frames", required=True, help="camera frames of --calib for the timing")
    parser.add_argument("--out", help="folder for the variant models (default: a temporary one)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"subset of {','.join(VARIANTS)}")
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    args.variants = args.variants.split(",")
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {', '.join(unknown)}")
    with tempfile.TemporaryDirectory(prefix="siwnet-int8-variants-") as scratch:
        out = Path(args.out or scratch)
        out.mkdir(parents=True, exist_ok=True)
        drift = build_variants(args, out)
        timing = time_variants(args, out, list(drift))
    lines = [
        "| model | model median ms | model p99 ms | p99 friction diff | p99 bound diff | MAE change | drift check |",
        "|---|---:|---:|---:|---:|---:|---|",
        f"| fp32 export | {timing.get('fp32', '- | -')} | 0 | 0 | | |",
    ]
    lines += [f"| {name} | {timing.get(name, '- | -')} | {drift[name]} |" for name in drift]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
