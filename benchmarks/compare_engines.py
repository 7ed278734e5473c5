"""SIWNet engines side by side at batch 1 on 2 cores: PyTorch, onnxruntime fp32/int8, OpenVINO.

    python benchmarks/compare_engines.py --model M.onnx --int8 M-int8.onnx [--checkpoint C.pt] \\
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

This file is the command line and the parent's side: it checks the arguments, pins the cores,
starts the workers (re-running this script, so the workers see the same sibling modules) and
takes them in turns. The engines are in engines.py, the worker processes' loops in
engine_worker.py, the summaries and the Markdown report in engine_report.py.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from engine_report import engine_row, report, write_results
from engine_worker import serve_engine, sgemm_worker
from engines import BASELINE, BY_KEY, THREADS, EngineSpec, engine_specs, missing_module

from siwnet.profiler.pinned_workers import (
    CoreChoiceError,
    WorkerEndedError,
    WorkerError,
    WorkerProcess,
    alternate,
    pin_cores,
)

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "RESULTS.md"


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
        except WorkerEndedError as error:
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
    done = subprocess.run(
        [sys.executable, __file__, "--sgemm", str(repeats)], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(done.stdout)["gflops"]


def parse_args(argv):
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="fp32 ONNX model (default: the bundled demo)")
    parser.add_argument("--int8", default=str(DEFAULT_INT8_MODEL), help="int8 ONNX model (default: the bundled one)")
    parser.add_argument(
        "--checkpoint",
        help="the checkpoint the models were exported from, for (a) (default: read "
        "back from the float --model, exactly; a .pt or .onnx)",
    )
    parser.add_argument("--frames", required=True, help="folder of camera frames of the --calib camera")
    parser.add_argument("--calib", default=str(DEFAULT_CAMERA), help="camera calibration (default: bundled camera)")
    parser.add_argument("--engines", help="comma-separated subset of: " + ",".join(BY_KEY))
    parser.add_argument(
        "--onnx",
        action="append",
        default=[],
        metavar="LABEL=MODEL",
        help="another contract model to time on onnxruntime CPU (e.g. a quantisation variant); repeatable",
    )
    parser.add_argument("--rounds", type=int, default=10, help="turns per engine (default 10)")
    parser.add_argument("--block", type=int, default=30, help="frames per turn (default 30)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed runs per engine (default 10)")
    parser.add_argument("--frame-count", type=int, default=16, help="frames read from --frames (default 16)")
    parser.add_argument(
        "--spinning",
        action="store_true",
        help="onnxruntime engines with thread spinning on (the runtime's default is off)",
    )
    parser.add_argument("--cores", help="comma-separated cores to pin to (default: the first two available)")
    parser.add_argument("--quick", action="store_true", help="a few frames only: checks the command, not the speed")
    parser.add_argument("--output", default=str(RESULTS), help=f"markdown file to write (default {RESULTS})")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--sgemm", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.checkpoint = args.checkpoint or args.model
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
        return serve_engine(engine_specs(args)[args.worker], args)

    for name, path in (
        ("--model", args.model),
        ("--int8", args.int8),
        ("--checkpoint", args.checkpoint),
        ("--frames", args.frames),
        ("--calib", args.calib),
    ):
        if not Path(path).exists():
            print(f"compare_engines: {name} {path} does not exist", file=sys.stderr)
            return 2
    specs = engine_specs(args)
    keys = args.engines.split(",") if args.engines else list(BY_KEY)
    unknown = [k for k in keys if k not in BY_KEY]
    if unknown:
        print(
            f"compare_engines: unknown engine(s) {', '.join(unknown)}; choose from {', '.join(BY_KEY)}", file=sys.stderr
        )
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
    env = dict(
        os.environ, **dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"), str(THREADS))
    )
    load = os.getloadavg()
    worker_argv = [a for a in argv if a != "--quick"] + (
        [
            "--rounds",
            str(args.rounds),
            "--block",
            str(args.block),
            "--warmup",
            str(args.warmup),
            "--frame-count",
            str(args.frame_count),
        ]
    )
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
        rows[current.spec.key] = engine_row(
            current.spec.label,
            current.precision,
            current.model,
            current.frame,
            results.get(current.spec.key),
            results.get(BASELINE),
        )
    command = "python benchmarks/compare_engines.py " + " ".join(argv)
    text = report(rows, skipped, sgemm, args, cores, load, command)
    write_results(text, args.output)
    return 0 if rows else 1


if __name__ == "__main__":
    raise SystemExit(main())
