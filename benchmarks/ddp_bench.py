"""Stage-1 training images/s: one process on 2 threads against 2-process DDP (gloo) on 1 thread each.

    python benchmarks/ddp_bench.py [--frames 64] [--batch 16] [--epochs 2] [--repeats 3]

Both run the training code itself (`siwnet.training.train.run_epoch_stage1` through
`siwnet.training.distributed`), on the same cached set of 324x324 BEVs with the same
global batch, one warm-up epoch then --epochs timed ones; the engines take turns, each
in its own processes, --repeats times, and the medians are printed. DDP may lose at most
20% against the single process doing the same work on the same cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import cv2
import numpy as np

WORKER = textwrap.dedent("""
    import json, sys, time
    import torch
    from siwnet.labelled.labels import read_labels
    from siwnet.training import distributed
    from siwnet.training.data import BevDataset, channel_mean_std
    from siwnet.training.model import SIWNet
    from siwnet.training.train import make_optimizers, run_epoch_stage1
    from siwnet.training.train_config import TrainConfig

    labels, batch, epochs, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    torch.set_num_threads(threads)
    where = distributed.setup("cpu")
    config = TrainConfig(train=labels, batch_size=batch)
    dataset = BevDataset(list(read_labels(labels).frames), None, cache=True)
    mean, std = channel_mean_std(dataset)
    torch.manual_seed(0)
    model = SIWNet()
    optimizer = make_optimizers(model, config)[0]
    net = distributed.for_stage(model, 1)
    run_epoch_stage1(net, optimizer, dataset, config, mean, std, 0)  # warm-up
    if where.distributed:
        torch.distributed.barrier()
    start = time.perf_counter()
    for epoch in range(1, epochs + 1):
        distributed.average(run_epoch_stage1(net, optimizer, dataset, config, mean, std, epoch))
    seconds = time.perf_counter() - start
    if where.is_main:
        print(json.dumps({"images_per_s": len(dataset) * epochs / seconds}))
    distributed.teardown()
""")


def write_bevs(folder: Path, count: int) -> Path:
    rng = np.random.default_rng(0)
    rows = []
    for index in range(count):
        grip = rng.uniform(0.09, 0.82)
        coarse = rng.integers(0, 256, (20, 20, 3), dtype=np.uint8)
        image = cv2.resize(coarse, (324, 324), interpolation=cv2.INTER_CUBIC)
        cv2.imwrite(str(folder / f"bev_{index:04d}.png"), image)
        rows.append(f"bev_{index:04d}.png,{grip:.4f}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return folder / "labels.csv"


def run(command: list[str], env: dict) -> float:
    result = subprocess.run(command, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed: {result.stderr.strip()[-800:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])["images_per_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--batch", type=int, default=16, help="global batch (even)")
    parser.add_argument("--epochs", type=int, default=2, help="timed epochs after one warm-up epoch")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="ddp-bench-") as scratch:
        scratch = Path(scratch)
        labels = write_bevs(scratch, args.frames)
        worker = scratch / "worker.py"
        worker.write_text(WORKER)
        common = [str(labels), str(args.batch), str(args.epochs)]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        engines = {
            "1 process, 2 threads": ([sys.executable, str(worker), *common, "2"], {**os.environ}),
            "2-process DDP (gloo), 1 thread each": (
                [
                    sys.executable,
                    "-m",
                    "torch.distributed.run",
                    "--standalone",
                    "--nproc-per-node",
                    "2",
                    str(worker),
                    *common,
                    "1",
                ],
                env,
            ),
        }
        figures = {name: [] for name in engines}
        for _ in range(args.repeats):
            for name, (command, environment) in engines.items():
                figures[name].append(run(command, environment))

    single = statistics.median(figures["1 process, 2 threads"])
    print(
        f"stage 1, {args.frames} BEVs of 324x324, global batch {args.batch}, {args.epochs} timed epochs, "
        f"{args.repeats} runs each, medians\n"
    )
    print("| engine | images/s | vs 1 process |")
    print("|---|---:|---:|")
    for name, values in figures.items():
        rate = statistics.median(values)
        print(f"| {name} | {rate:.1f} | {rate / single:.2f} |")


if __name__ == "__main__":
    main()
