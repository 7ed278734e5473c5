"""What a trust policy costs at load: opening each bundled model with and without signature checks.

    python benchmarks/signing_cost.py [--rounds 10]

Keys and signatures are made afresh in a temporary folder (copies of the bundled models and
camera, signed with `siwnet sign`). Each open runs in a fresh process (a board opens its model
once per process), with and without the policy taking turns, 2 intra-op threads, the self-test
on; the time includes the imports the policy adds (cryptography). Wall clock and the process's
CPU time: on shared cores the CPU time says the work a check adds (it runs on one thread). Also: the import of the
model-signing library itself, in fresh processes, for comparison. Prints medians in milliseconds.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
OPEN = """
import sys, time
started, cpu = time.perf_counter(), time.process_time()
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.trust import policy_from
trust = policy_from(sys.argv[3:]) if len(sys.argv) > 3 else None
FrictionEstimator(sys.argv[1], sys.argv[2], threads=2, trust=trust)
print((time.perf_counter() - started) * 1000, (time.process_time() - cpu) * 1000)
"""
CHECK = """
import sys, time
from siwnet.trust import policy_from
started, cpu = time.perf_counter(), time.process_time()
policy_from([sys.argv[2]]).read_checked(sys.argv[1], "model")
print((time.perf_counter() - started) * 1000, (time.process_time() - cpu) * 1000)
"""
IMPORT = (
    "import time; started, cpu = time.perf_counter(), time.process_time(); import {module}; "
    "print((time.perf_counter() - started) * 1000, (time.process_time() - cpu) * 1000)"
)


def run_ms(code: str, *args: str) -> tuple[float, float]:
    """(wall, CPU) milliseconds the code reports; CPU time says the work done whatever else loads the cores."""
    wall, cpu = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    ).stdout.split()
    return float(wall), float(cpu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=10)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        subprocess.run(
            ["openssl", "ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(folder / "k.pem")],
            check=True,
        )
        subprocess.run(
            ["openssl", "ec", "-in", str(folder / "k.pem"), "-pubout", "-out", str(folder / "k.pub")],
            check=True,
            capture_output=True,
        )
        camera = folder / "camera.yaml"
        shutil.copy(REPO / "examples" / "camera.yaml", camera)
        models = []
        for name in ("siwnet-demo.onnx", "siwnet-demo-int8.onnx"):
            shutil.copy(REPO / "models" / name, folder / name)
            models.append(folder / name)
        subprocess.run(
            [
                str(Path(sys.executable).with_name("siwnet")),
                "sign",
                *map(str, models),
                str(camera),
                "--key",
                str(folder / "k.pem"),
            ],
            check=True,
            capture_output=True,
        )
        key = str(folder / "k.pub")
        times: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for _ in range(args.rounds):
            for model in models:
                times.setdefault((model.name, "plain"), []).append(run_ms(OPEN, str(model), str(camera)))
                times.setdefault((model.name, "policy"), []).append(run_ms(OPEN, str(model), str(camera), key))
                times.setdefault((model.name, "check"), []).append(run_ms(CHECK, str(model), key))
            for module in ("cryptography.hazmat.primitives.asymmetric.ec", "model_signing.verifying"):
                times.setdefault(("import", module), []).append(run_ms(IMPORT.format(module=module)))
    print("| model | bytes | open without policy, ms | open with policy, ms | added, ms | check alone, ms |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for model in models:
        for index, clock in enumerate(("wall", "CPU")):
            plain, policy, check = (
                statistics.median(t[index] for t in times[model.name, kind]) for kind in ("plain", "policy", "check")
            )
            print(
                f"| `{model.name}` ({clock}) | {(REPO / 'models' / model.name).stat().st_size:,} | {plain:.1f} | "
                f"{policy:.1f} | {policy - plain:+.1f} | {check:.1f} |"
            )
    for module in ("cryptography.hazmat.primitives.asymmetric.ec", "model_signing.verifying"):
        wall, cpu = (statistics.median(t[index] for t in times["import", module]) for index in (0, 1))
        print(f"import {module}: {wall:.1f} ms wall, {cpu:.1f} ms CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
