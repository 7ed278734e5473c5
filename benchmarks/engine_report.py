"""The results of a compare_engines.py run: per-engine summaries, agreement, goals and the Markdown report.

engine_row turns one engine's timings and outputs into a table row (median and p99 of the model call
and of the whole frame, and the p99 differences from the baseline engine's results); report lays the
rows out as benchmarks/RESULTS.md, with the machine's facts (CPU, its features, load, versions, the
sgemm rate) above the table and the goals below it; write_results writes it and prints it.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from engine_worker import SGEMM_SIZE
from engines import BY_KEY

from siwnet.runtime.machine import cpu_model

# 1.97 G multiply-accumulates per 324x324 image (README: The model), 2 FLOP each.
MODEL_GFLOP = 3.93
# Load average (1 min) from which the machine counts as shared during the run.
BUSY_LOAD = 1.0


def agreement(ours: np.ndarray | None, baseline: np.ndarray | None) -> dict:
    """p99 |difference| of friction and of the bounds (worse of the two) against the baseline engine."""
    if ours is None or baseline is None or ours.shape != baseline.shape:
        return {"friction_diff": float("nan"), "bound_diff": float("nan")}
    difference = np.abs(ours - baseline)
    return {
        "friction_diff": float(np.percentile(difference[:, 0], 99)),
        "bound_diff": float(max(np.percentile(difference[:, 2], 99), np.percentile(difference[:, 3], 99))),
    }


def summarise(seconds: list[float]) -> tuple[float, float]:
    ms = np.asarray(seconds) * 1000.0
    return float(np.median(ms)), float(np.percentile(ms, 99))


def cpu_features() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                wanted = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_bf16", "amx_int8")
                return " ".join(f for f in wanted if f in flags) or "none of avx2/avx512/vnni/amx"
    except OSError:
        pass
    return "unknown"


def versions() -> str:
    import importlib.metadata as metadata

    found = []
    for name in ("onnxruntime", "torch", "openvino", "onnxruntime-ep-openvino", "numpy", "scipy"):
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    return ", ".join(found)


def goals(rows: dict) -> list[str]:
    """The goals, on median model latency, from this run's figures."""

    def median(key):
        return rows[key]["model_median"] if key in rows else None

    reference = median("pytorch")
    lines = []

    def check(text, value, limit):
        if value is None:
            lines.append(f"- {text}: not measured")
        else:
            lines.append(f"- {text}: {value:.2f} (goal <= {limit}) {'met' if value <= limit else 'MISSED'}")

    if reference:
        check("(b) / (a)", median("ort-fp32") / reference if median("ort-fp32") else None, 0.5)
        check("(c) / (a)", median("ort-int8") / reference if median("ort-int8") else None, 0.2)
    providers = [median(k) for k in ("ort-fp32", "ort-int8", "ort-openvino-fp32", "ort-openvino-int8") if median(k)]
    openvino_int8 = median("openvino-int8")
    check(
        "best onnxruntime provider / (e) OpenVINO int8",
        min(providers) / openvino_int8 if providers and openvino_int8 else None,
        1.1,
    )
    for key in ("ort-fp32", "ort-int8"):
        if key in rows:
            check(
                f"p99 / median of the whole frame, {BY_KEY[key].label[:3]}",
                rows[key]["frame_p99"] / rows[key]["frame_median"],
                1.5,
            )
    return lines


def report(rows: dict, skipped: dict, sgemm: list[float], args, cores: list[int], load: tuple, command: str) -> str:
    peak = float(np.median(sgemm))
    reference = rows.get("pytorch")
    lines = [
        "# SIWNet engines side by side: batch 1, 2 cores",
        "",
        f"- date: {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"- CPU: {cpu_model()}; {os.cpu_count()} cores on the machine, pinned to cores {','.join(map(str, cores))}; "
        f"features: {cpu_features()}",
        f"- load average before the run (1/5/15 min): {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}",
        *(
            [
                f"- warning: other processes were using the cores (load average {load[0]:.1f} before the run): "
                "times are inflated, p99 most, and (a) far more than the rest, because PyTorch's OpenMP "
                "threads wait for each other at every layer; rerun on an idle machine for figures to quote"
            ]
            if load[0] >= BUSY_LOAD
            else []
        ),
        f"- versions: {versions()}",
        f"- models: fp32 `{Path(args.model).name}`, int8 `{Path(args.int8).name}`, checkpoint "
        f"`{Path(args.checkpoint).name}`; {args.frame_count} frames at most from `{args.frames}`, "
        f"warped with `{Path(args.calib).name}`",
        f"- schedule: {args.rounds} rounds x {args.block} frames per engine, engines taking turns; "
        f"{args.warmup} warm-up runs each",
        f"- 2-core sgemm: {peak:.0f} GFLOP/s (numpy float32 {SGEMM_SIZE}x{SGEMM_SIZE} matmul, median of "
        f"{len(sgemm)}, before and after the engines); the model is {MODEL_GFLOP} GFLOP per 324x324 image",
        f"- command: `{command}`",
        "",
        "| engine | precision | model median ms | model p99 ms | frame median ms | frame p99 ms "
        "| model vs (a) | frame vs (a) | share of sgemm peak | p99 friction diff vs (b) | p99 bound diff vs (b) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows.values():
        model_ratio = row["model_median"] / reference["model_median"] if reference else float("nan")
        frame_ratio = row["frame_median"] / reference["frame_median"] if reference else float("nan")
        share = MODEL_GFLOP / (row["model_median"] / 1000.0) / peak
        lines.append(
            f"| {row['label']} | {row['precision']} | {row['model_median']:.2f} | {row['model_p99']:.2f} "
            f"| {row['frame_median']:.2f} | {row['frame_p99']:.2f} | {model_ratio:.3f} | {frame_ratio:.3f} "
            f"| {100 * share:.0f}% | {row['friction_diff']:.2g} | {row['bound_diff']:.2g} |"
        )
    lines += [
        "",
        "Model latency: the engine's inference call on one BEV; for the ONNX engines it includes the "
        "graph's preprocessing and interval layer, for (a) only the network's forward pass. Frame latency: "
        "warp + preprocessing + model + interval, from a decoded frame to friction, sigma and bounds. "
        "The share of the sgemm peak is the model's GFLOP at its median latency over the measured fp32 "
        "sgemm rate (int8 arithmetic can exceed 100%). The last two columns compare each engine's "
        f"friction and bounds with (b) on the {args.frame_count} frames (drift limits of the int8 export: "
        "0.01 and 0.02).",
    ]
    for label, reason in skipped.items():
        lines.append(f"- not measured: {label}: {reason}")
    lines += ["", "Goals (ratios of median model latency in this run):", *goals(rows), ""]
    return "\n".join(lines)


def engine_row(
    label: str,
    precision: str,
    model_s: list[float],
    frame_s: list[float],
    ours: np.ndarray | None,
    baseline: np.ndarray | None,
) -> dict:
    """One engine's table row from its model and frame times (seconds) and its outputs."""
    model_median, model_p99 = summarise(model_s)
    frame_median, frame_p99 = summarise(frame_s)
    return {
        "label": label,
        "precision": precision,
        "model_median": model_median,
        "model_p99": model_p99,
        "frame_median": frame_median,
        "frame_p99": frame_p99,
        **agreement(ours, baseline),
    }


def write_results(text: str, output: str) -> None:
    """The report to the --output file (benchmarks/RESULTS.md by default) and to stdout."""
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    Path(output).write_text(text)
    print(text)
