"""Where a model's time goes in onnxruntime: kernel time per operator type and the slowest nodes.

    python benchmarks/ort_op_times.py MODEL.onnx [MODEL.onnx ...] [--runs 60] [--top 5]

Runs each contract model at batch 1 on a random BEV with onnxruntime's profiler on (the
runtime's session settings: 2 threads, no spinning) and sums the trace's kernel times per
run. Kernel times are steadier than wall-clock latency on a shared machine: another
process on the cores delays the run between kernels more than inside them.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from siwnet.runtime.session import SessionSettings, open_session


def kernel_times(model: Path, runs: int) -> tuple[dict[str, float], dict[str, float]]:
    """(ms per run by operator type, ms per run by node), from onnxruntime's trace."""
    with tempfile.TemporaryDirectory() as folder:
        session = open_session(model, SessionSettings(profile_prefix=os.path.join(folder, "trace")))
        bev = np.random.default_rng(0).integers(0, 256, (1, 324, 324, 3), dtype=np.uint8)
        for _ in range(runs):
            session.run(None, {"bev": bev})
        events = json.loads(Path(session.end_profiling()).read_text())
    by_op, by_node = defaultdict(float), defaultdict(float)
    for event in events:
        if event.get("cat") == "Node" and event["name"].endswith("_kernel_time"):
            by_op[event["args"]["op_name"]] += event["dur"] / 1000.0 / runs
            by_node[event["name"].removesuffix("_kernel_time")] += event["dur"] / 1000.0 / runs
    return dict(by_op), dict(by_node)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--runs", type=int, default=60)
    parser.add_argument("--top", type=int, default=5)
    args = parser.parse_args(argv)
    for model in args.models:
        by_op, by_node = kernel_times(model, args.runs)
        print(f"{model.name}: {sum(by_op.values()):.2f} ms of kernels per run ({args.runs} runs)")
        for name, ms in sorted(by_op.items(), key=lambda item: -item[1])[: args.top * 2]:
            print(f"  {name:28s} {ms:7.3f} ms")
        print("  slowest nodes:")
        for name, ms in sorted(by_node.items(), key=lambda item: -item[1])[: args.top]:
            print(f"    {name:48s} {ms:7.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
