"""SIWNet engines side by side at batch 1 on 2 cores: PyTorch, onnxruntime fp32/int8, OpenVINO.

    python benchmarks/compare_engines.py --model M.onnx --int8 M-int8.onnx --checkpoint C.pt \\
        --frames DIR --calib C [--quick]

Measures, in one run, on the same frames and the same 2 cores:
  (a) the reference-style path: PyTorch eager fp32, preprocessing in Python, the interval
      from scipy.stats.truncnorm per image, as the public implementation computes it;
  (b) this project's runtime (FrictionEstimator), onnxruntime CPU fp32; (c) the same, int8;
  (d) onnxruntime with the OpenVINO plugin, fp32 and int8, when the plugin is installed;
  (e) OpenVINO's own runtime on the same ONNX files, when openvino is installed: fp32 at
      forced f32 precision, fp32 at OpenVINO's default precision (bf16 on CPUs with AMX or
      AVX-512 BF16), and int8.
Per engine: model latency (the engine's inference call on one BEV) and whole-frame latency
(warp + preprocessing + model + interval, from a decoded camera frame to the four numbers),
median and p99, and the ratio of the medians to (a). Also the machine's 2-core sgemm
GFLOP/s (numpy float32 matmul) and each model's share of it.

Each engine runs in its own worker process, all pinned to the same 2 cores (two thread
pools in one process spin against each other on 2 cores). The workers take turns, block
after block of frames, round after round, so that a slow phase of the machine falls on
every engine alike. The table goes to benchmarks/RESULTS.md and stdout.
Extra dependencies: pip install 'siwnet[bench]' (scipy, openvino, onnxruntime-ep-openvino).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from siwnet.model_contract import OUTPUT_NAMES
from siwnet.runtime.inputs import IMAGE_SUFFIXES
from siwnet.runtime.machine import cpu_model
from siwnet.runtime.pinned_workers import (
    CoreChoiceError,
    WorkerEnded,
    WorkerError,
    WorkerProcess,
    alternate,
    pin_cores,
    reply,
    serve,
)

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "RESULTS.md"
# 1.97 G multiply-accumulates per 324x324 image (README: The model), 2 FLOP each.
MODEL_GFLOP = 3.93
SGEMM_SIZE = 2048
THREADS = 2
# Load average (1 min) from which the machine counts as shared during the run.
BUSY_LOAD = 1.0


@dataclass(frozen=True)
class EngineSpec:
    key: str
    label: str
    kind: str  # which worker class runs it
    model: str  # "fp32", "int8" or "checkpoint"
    needs: tuple[str, ...]  # importable modules, else the engine is skipped


ENGINES = (
    EngineSpec("pytorch", "(a) PyTorch eager fp32, Python preprocessing, scipy interval", "pytorch", "checkpoint",
               ("torch", "scipy")),
    EngineSpec("ort-fp32", "(b) onnxruntime CPU fp32 (siwnet runtime)", "runtime-cpu", "fp32", ()),
    EngineSpec("ort-int8", "(c) onnxruntime CPU int8", "runtime-cpu", "int8", ()),
    EngineSpec("ort-openvino-fp32", "(d) onnxruntime + OpenVINO plugin fp32", "runtime-openvino", "fp32",
               ("onnxruntime_ep_openvino",)),
    EngineSpec("ort-openvino-int8", "(d) onnxruntime + OpenVINO plugin int8", "runtime-openvino", "int8",
               ("onnxruntime_ep_openvino",)),
    EngineSpec("openvino-fp32", "(e) OpenVINO runtime fp32, f32 precision", "openvino-f32", "fp32", ("openvino",)),
    EngineSpec("openvino-fp32-default", "(e) OpenVINO runtime fp32, default precision", "openvino-default", "fp32",
               ("openvino",)),
    EngineSpec("openvino-int8", "(e) OpenVINO runtime int8", "openvino-default", "int8", ("openvino",)),
)
BY_KEY = {spec.key: spec for spec in ENGINES}
# The engine whose results the others are compared with (drift, reduced precision).
BASELINE = "ort-fp32"


# Workers ------------------------------------------------------------------------------
# Each runs in its own process: setup, then `outputs` and `run N` requests (pinned_workers.serve).

def load_frames(folder: Path, calibration, count: int) -> list[np.ndarray]:
    from siwnet.runtime.frames import decode_frame, read_frame_bytes

    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[:count]
    if not paths:
        raise ValueError(f"no {', '.join(IMAGE_SUFFIXES)} frames in {folder}")
    frames = [decode_frame(read_frame_bytes(p)) for p in paths]
    expected = (calibration.image_height, calibration.image_width)
    wrong = [p.name for p, f in zip(paths, frames) if f.shape[:2] != expected]
    if wrong:
        raise ValueError(f"frames {', '.join(wrong[:3])} are not {expected[1]}x{expected[0]}, the camera's size")
    return frames


class RuntimeEngine:
    """This project's runtime: FrictionEstimator's warp and its contract-checked session."""

    def __init__(self, model: Path, calibration, provider: str, spinning: bool = False):
        from siwnet.runtime.estimator import FrictionEstimator
        from siwnet.runtime.session import SessionSettings

        settings = SessionSettings(intra_op_threads=THREADS, spinning=spinning)
        self.estimator = FrictionEstimator(model, calibration, provider=provider, settings=settings,
                                           decode="full")
        quantized = self.estimator.contract.quantization != "none"
        # The OpenVINO plugin picks the float precision itself (bf16 on CPUs with AMX or AVX-512 BF16).
        self.precision = ("int8" if quantized else "fp32") if provider == "cpu" else \
            ("int8, OpenVINO default" if quantized else "OpenVINO default")

    def warp(self, frame):
        return self.estimator.warp(frame)

    def prepare(self, bev):
        return bev[None]  # preprocessing is inside the graph

    def infer(self, batch):
        return self.estimator.estimate_bevs(batch)

    def interval(self, out):
        return out.friction, out.sigma, out.lower, out.upper  # the interval is inside the graph


class OpenVinoEngine:
    """OpenVINO's own runtime on the ONNX file (preprocessing and interval are in the graph)."""

    def __init__(self, model: Path, calibration, force_f32: bool, quantized: bool):
        import openvino as ov

        from siwnet.calibration.warp import BevWarp

        config = {"INFERENCE_NUM_THREADS": THREADS, "PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1}
        if force_f32:
            config["INFERENCE_PRECISION_HINT"] = "f32"
        compiled = ov.Core().compile_model(str(model), "CPU", config)
        # What OpenVINO runs the float layers in: f32, or bf16/f16 where it picks them itself.
        precision = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()
        self.precision = f"int8, {precision}" if quantized else precision
        self.request = compiled.create_infer_request()
        self.outputs = [compiled.output(name) for name in OUTPUT_NAMES]
        self.bev_warp = BevWarp(calibration)

    def warp(self, frame):
        return self.bev_warp.warp(frame)

    def prepare(self, bev):
        return bev[None]

    def infer(self, batch):
        result = self.request.infer({"bev": batch})
        return [result[output] for output in self.outputs]

    def interval(self, out):
        return out


class PyTorchEngine:
    """The reference implementation's way: torch eager, preprocessing in Python, scipy interval."""

    def __init__(self, checkpoint: Path, calibration, fp32_model: Path):
        import onnx
        import torch
        from scipy.stats import truncnorm

        from siwnet.calibration.warp import BevWarp
        from siwnet.training.checkpoint import load_checkpoint

        torch.set_num_threads(THREADS)
        # The interval settings of the fp32 model, so that both paths compute the same numbers.
        metadata = {p.key: p.value for p in onnx.load(str(fp32_model), load_external_data=False).metadata_props}
        self.level = float(metadata.get("siwnet.interval_level", 0.9))
        self.sigma_scale = float(metadata.get("siwnet.sigma_scale", 1.0))
        self.torch, self.truncnorm = torch, truncnorm
        loaded = load_checkpoint(checkpoint)
        self.model = loaded.model().eval()
        self.mean = torch.tensor(loaded.mean).view(3, 1, 1)
        self.std = torch.tensor(loaded.std).view(3, 1, 1)
        self.bev_warp = BevWarp(calibration)
        self.precision = "fp32"

    def warp(self, frame):
        return self.bev_warp.warp(frame)

    def prepare(self, bev):
        # What ToTensor + Normalize do: RGB, HWC -> CHW, /255, (x - mean) / std.
        rgb = self.torch.from_numpy(np.ascontiguousarray(bev[..., ::-1]))
        x = rgb.permute(2, 0, 1).float().div(255.0)
        return ((x - self.mean) / self.std).unsqueeze(0)

    def infer(self, x):
        with self.torch.inference_mode():
            friction, sigma, _ = self.model(x)
        return float(friction[0]), float(sigma[0])

    def interval(self, out):
        mu, sigma = out
        sigma = max(sigma * self.sigma_scale, 1e-4)
        a, b = (0.0 - mu) / sigma, (1.0 - mu) / sigma
        dist = self.truncnorm(a, b, loc=mu, scale=sigma)
        centre, half = dist.cdf(mu), self.level / 2
        if centre < half:
            lower, upper = 0.0, dist.ppf(self.level)
        elif centre > 1.0 - half:
            lower, upper = dist.ppf(1.0 - self.level), 1.0
        else:
            lower, upper = dist.ppf(centre - half), dist.ppf(centre + half)
        return mu, sigma, float(lower), float(upper)


def engine_specs(args) -> dict[str, EngineSpec]:
    """The built-in engines plus one onnxruntime CPU engine per --onnx LABEL=MODEL."""
    specs = dict(BY_KEY)
    for index, item in enumerate(args.onnx):
        label, _, model = item.partition("=")
        if not label or not model:
            raise SystemExit(f"compare_engines: --onnx {item!r}: expected LABEL=MODEL")
        specs[f"onnx-{index}"] = EngineSpec(f"onnx-{index}", f"{label} (onnxruntime CPU)", "runtime-cpu", model, ())
    return specs


def make_engine(spec: EngineSpec, args):
    from siwnet.calibration.reading import load_calibration

    calibration = load_calibration(args.calib)
    model = Path({"int8": args.int8, "fp32": args.model}.get(spec.model, spec.model))
    if spec.kind == "pytorch":
        return PyTorchEngine(Path(args.checkpoint), calibration, Path(args.model)), calibration
    if spec.kind == "runtime-cpu":
        return RuntimeEngine(model, calibration, "cpu", args.spinning), calibration
    if spec.kind == "runtime-openvino":
        return RuntimeEngine(model, calibration, "openvino", args.spinning), calibration
    return OpenVinoEngine(model, calibration, force_f32=spec.kind == "openvino-f32",
                          quantized=spec.model == "int8"), calibration


def worker(spec: EngineSpec, args) -> int:
    import cv2

    cv2.setNumThreads(THREADS)
    try:
        engine, calibration = make_engine(spec, args)
        frames = load_frames(Path(args.frames), calibration, args.frame_count)
        for frame in frames[: max(1, args.warmup)]:
            engine.interval(engine.infer(engine.prepare(engine.warp(frame))))
        for _ in range(args.warmup):
            engine.infer(engine.prepare(engine.warp(frames[0])))
    except Exception as error:  # any setup failure is reported as that engine's row
        reply({"error": f"{type(error).__name__}: {str(error).splitlines()[0][:300]}"})
        return 1
    reply({"ready": True, "precision": engine.precision})
    clock = time.perf_counter
    position = 0

    def outputs() -> dict:
        """The four numbers for every frame, to compare the engines' results."""
        return {"outputs": [[float(np.asarray(v).reshape(-1)[0]) for v in engine.interval(engine.infer(
            engine.prepare(engine.warp(frame))))] for frame in frames]}

    def run(count: str) -> dict:
        nonlocal position
        model_s, frame_s = [], []
        for _ in range(int(count)):
            frame = frames[position % len(frames)]
            position += 1
            start = clock()
            batch = engine.prepare(engine.warp(frame))
            before = clock()
            out = engine.infer(batch)
            after = clock()
            engine.interval(out)
            end = clock()
            model_s.append(after - before)
            frame_s.append(end - start)
        return {"model": model_s, "frame": frame_s}

    serve({"outputs": outputs, "run": run})
    return 0


def sgemm_worker(repeats: int) -> int:
    a = np.random.default_rng(0).standard_normal((SGEMM_SIZE, SGEMM_SIZE), dtype=np.float32)
    b = np.random.default_rng(1).standard_normal((SGEMM_SIZE, SGEMM_SIZE), dtype=np.float32)
    a @ b  # warm-up: thread pool start, page faults
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        rates.append(2 * SGEMM_SIZE ** 3 / (time.perf_counter() - start) / 1e9)
    print(json.dumps({"gflops": rates}), flush=True)
    return 0


# Parent -------------------------------------------------------------------------------

class Worker:
    """One engine's worker process and the times it has sent back; `error` once it has ended."""

    def __init__(self, spec: EngineSpec, argv: list[str], env: dict):
        self.spec = spec
        self.process = WorkerProcess([__file__, "--worker", spec.key, *argv], env=env)
        self.precision = self.process.ready["precision"]
        self.error: str | None = None
        self.model: list[float] = []
        self.frame: list[float] = []

    def _request(self, line: str) -> dict | None:
        try:
            return self.process.request(line)
        except WorkerEnded as error:
            self.error = str(error)
            return None

    def run(self, count: int) -> None:
        answer = self._request(f"run {count}")
        if answer is not None:
            self.model += answer["model"]
            self.frame += answer["frame"]

    def outputs(self) -> np.ndarray | None:
        """[frames, 4]: friction, sigma, lower, upper for each frame."""
        answer = self._request("outputs")
        return None if answer is None else np.asarray(answer["outputs"], np.float64)


def measure_sgemm(env: dict, repeats: int) -> list[float]:
    done = subprocess.run([sys.executable, __file__, "--sgemm", str(repeats)], capture_output=True, text=True, env=env,
                          check=True)
    return json.loads(done.stdout)["gflops"]


def missing_module(spec: EngineSpec) -> str | None:
    import importlib.util

    for name in spec.needs:
        if importlib.util.find_spec(name) is None:
            return name
    return None


def agreement(ours: np.ndarray | None, baseline: np.ndarray | None) -> dict:
    """p99 |difference| of friction and of the bounds (worse of the two) against the baseline engine."""
    if ours is None or baseline is None or ours.shape != baseline.shape:
        return {"friction_diff": float("nan"), "bound_diff": float("nan")}
    difference = np.abs(ours - baseline)
    return {"friction_diff": float(np.percentile(difference[:, 0], 99)),
            "bound_diff": float(max(np.percentile(difference[:, 2], 99), np.percentile(difference[:, 3], 99)))}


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
    """The issue's goals, on median model latency, from this run's figures."""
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
    check("best onnxruntime provider / (e) OpenVINO int8",
          min(providers) / openvino_int8 if providers and openvino_int8 else None, 1.1)
    for key in ("ort-fp32", "ort-int8"):
        if key in rows:
            check(f"p99 / median of the whole frame, {BY_KEY[key].label[:3]}",
                  rows[key]["frame_p99"] / rows[key]["frame_median"], 1.5)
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
        *([f"- warning: other processes were using the cores (load average {load[0]:.1f} before the run): "
           "times are inflated, p99 most, and (a) far more than the rest, because PyTorch's OpenMP "
           "threads wait for each other at every layer; rerun on an idle machine for figures to quote"]
          if load[0] >= BUSY_LOAD else []),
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
    for key, row in rows.items():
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


def parse_args(argv):
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="fp32 ONNX model (default: the bundled demo)")
    parser.add_argument("--int8", default=str(DEFAULT_INT8_MODEL), help="int8 ONNX model (default: the bundled one)")
    parser.add_argument("--checkpoint", required=True, help="the checkpoint both models were exported from, for (a)")
    parser.add_argument("--frames", required=True, help="folder of camera frames of the --calib camera")
    parser.add_argument("--calib", default=str(DEFAULT_CAMERA), help="camera calibration (default: bundled camera)")
    parser.add_argument("--engines", help="comma-separated subset of: " + ",".join(BY_KEY))
    parser.add_argument("--onnx", action="append", default=[], metavar="LABEL=MODEL",
                        help="another contract model to time on onnxruntime CPU (e.g. a quantisation variant); "
                             "repeatable")
    parser.add_argument("--rounds", type=int, default=10, help="turns per engine (default 10)")
    parser.add_argument("--block", type=int, default=30, help="frames per turn (default 30)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed runs per engine (default 10)")
    parser.add_argument("--frame-count", type=int, default=16, help="frames read from --frames (default 16)")
    parser.add_argument("--spinning", action="store_true",
                        help="onnxruntime engines with thread spinning on (the runtime's default is off)")
    parser.add_argument("--cores", help="comma-separated cores to pin to (default: the first two available)")
    parser.add_argument("--quick", action="store_true", help="a few frames only: checks the command, not the speed")
    parser.add_argument("--output", default=str(RESULTS), help=f"markdown file to write (default {RESULTS})")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--sgemm", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.block, args.warmup, args.frame_count = 2, 3, 1, 2
    for name in ("rounds", "block", "frame_count"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--sgemm"]:
        return sgemm_worker(int(argv[1]))
    args = parse_args(argv)
    if args.worker:
        return worker(engine_specs(args)[args.worker], args)

    for name, path in (("--model", args.model), ("--int8", args.int8), ("--checkpoint", args.checkpoint),
                       ("--frames", args.frames), ("--calib", args.calib)):
        if not Path(path).exists():
            print(f"compare_engines: {name} {path} does not exist", file=sys.stderr)
            return 2
    specs = engine_specs(args)
    keys = args.engines.split(",") if args.engines else list(BY_KEY)
    unknown = [k for k in keys if k not in BY_KEY]
    if unknown:
        print(f"compare_engines: unknown engine(s) {', '.join(unknown)}; choose from {', '.join(BY_KEY)}",
              file=sys.stderr)
        return 2
    keys += [key for key in specs if key not in BY_KEY]
    absent = [spec.model for key, spec in specs.items() if key not in BY_KEY and not Path(spec.model).is_file()]
    if absent:
        print(f"compare_engines: --onnx model {absent[0]} does not exist", file=sys.stderr)
        return 2
    try:  # this process, and so the workers and the sgemm runs it starts
        cores = pin_cores([int(c) for c in args.cores.split(",")] if args.cores else THREADS)
    except CoreChoiceError as error:
        raise SystemExit(f"compare_engines: --cores {args.cores or THREADS}: {error}") from None
    env = dict(os.environ, **dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"),
                                           str(THREADS)))
    load = os.getloadavg()
    worker_argv = [a for a in argv if a != "--quick"] + (
        ["--rounds", str(args.rounds), "--block", str(args.block), "--warmup", str(args.warmup),
         "--frame-count", str(args.frame_count)])
    sgemm_repeats = 3 if args.quick else 10
    sgemm = measure_sgemm(env, sgemm_repeats)

    skipped, workers = {}, []
    for key in keys:
        spec = specs[key]
        missing = missing_module(spec)
        if missing:
            skipped[spec.label] = f"{missing} is not installed (pip install 'siwnet[bench]')"
            continue
        try:
            workers.append(Worker(spec, worker_argv, env))
        except WorkerError as error:
            skipped[spec.label] = str(error)
    try:
        results = {current.spec.key: current.outputs() for current in workers}
        for index, count in alternate(len(workers), args.rounds * args.block, args.block):
            if workers[index].error is None:
                workers[index].run(count)
    finally:
        for current in workers:
            current.process.close()
    sgemm += measure_sgemm(env, sgemm_repeats)

    rows = {}
    for current in workers:
        if current.error is not None or not current.model:
            skipped[current.spec.label] = current.error or "no measurements"
            continue
        model_median, model_p99 = summarise(current.model)
        frame_median, frame_p99 = summarise(current.frame)
        rows[current.spec.key] = {"label": current.spec.label, "precision": current.precision, "model_median": model_median,
                                  "model_p99": model_p99, "frame_median": frame_median, "frame_p99": frame_p99,
                                  **agreement(results.get(current.spec.key), results.get(BASELINE))}
    command = "python benchmarks/compare_engines.py " + " ".join(argv)
    text = report(rows, skipped, sgemm, args, cores, load, command)
    Path(args.output).write_text(text)
    print(text)
    return 0 if rows else 1


if __name__ == "__main__":
    raise SystemExit(main())
