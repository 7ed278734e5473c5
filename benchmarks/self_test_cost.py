"""What the self-test at load costs: opening a model with and without it, per model.

    python benchmarks/self_test_cost.py [--rounds 10] [MODEL ...]   (default: both bundled models)

Each open runs in a fresh process (a board opens its model once per process), the models
and the two settings taking turns, 2 intra-op threads; prints the medians of the open time
and of the self-test's share (open with it minus open without it), in milliseconds.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
OPEN = """
import sys, time
from siwnet.runtime.estimator import FrictionEstimator
started = time.perf_counter()
FrictionEstimator(sys.argv[1], None, threads=2, self_test=sys.argv[2] == "1")
print((time.perf_counter() - started) * 1000)
"""


def open_ms(model: str, self_test: bool) -> float:
    done = subprocess.run(
        [sys.executable, "-c", OPEN, model, "1" if self_test else "0"], capture_output=True, text=True, check=True
    )
    return float(done.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "models",
        nargs="*",
        default=[str(REPO / "models" / "siwnet-demo.onnx"), str(REPO / "models" / "siwnet-demo-int8.onnx")],
    )
    parser.add_argument("--rounds", type=int, default=10)
    args = parser.parse_args(argv)
    times = {(model, test): [] for model in args.models for test in (False, True)}
    for _ in range(args.rounds):
        for key in times:
            times[key].append(open_ms(*key))
    print("| model | open without self-test, ms | open with it, ms | self-test, ms |")
    print("| --- | ---: | ---: | ---: |")
    for model in args.models:
        without, with_it = (statistics.median(times[model, test]) for test in (False, True))
        print(f"| `{Path(model).name}` | {without:.1f} | {with_it:.1f} | {with_it - without:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
