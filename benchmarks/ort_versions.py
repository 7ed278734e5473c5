"""Which onnxruntime releases open and run the bundled models: one virtual environment per release.

    .venv/bin/python benchmarks/ort_versions.py [--versions 1.15.1 1.16.3 ...] [--all-patches] \\
        [--runs 40] [--keep] [--json build/ort-versions/matrix.json]

For every onnxruntime release pip offers for this Python (the newest patch of each minor
version from 1.15 on; --all-patches for every patch), a fresh virtual environment gets that
onnxruntime, the other deployment dependencies at their locked versions (numpy 1.x and an
OpenCV built for it where that onnxruntime predates numpy 2), and the project's wheel. In it:
the newest IR version and ai.onnx opset it opens (tiny probe models), siwnet-infer on the
example frames with the bundled fp32 and int8 models and the per-track fp32 and int8 models
(all twelve outputs), compared with the same run in an environment made from
requirements/deploy.lock (fp32 within 1e-5, int8 within the export's drift limits: 0.01 in
friction, 0.02 in the bounds), and the bare inference time per frame
(batch 1, the runtime's default session: 2 intra-op threads), each model in its own process.
Prints a Markdown table (docs/deployment.md keeps one). Needs the [train] extra (onnx, for the
probe models) in the interpreter that runs it; nothing of it goes into the environments.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
OLDEST = (1, 15)
FP32_LIMIT = 1e-5
INT8_FRICTION_LIMIT, INT8_BOUND_LIMIT = 0.01, 0.02  # the export's drift limits (docs/model-contract.md)
NUMBERS = ("friction", "sigma", "lower", "upper")
# siwnet-infer's columns of a per-track model (with a camera file that has the tracks), in the model's output order.
TRACK_NUMBERS = tuple(f"{name}_{track}" for track in ("left", "right") for name in NUMBERS)
KINDS = ("fp32", "int8", "tracks", "tracks_int8")
# onnxruntime wheels before 1.19 are built against numpy 1.x and fail to import with numpy 2.
NUMPY_2_FROM = (1, 19)
PROBE_IR = range(7, 17)
PROBE_OPSETS = range(15, 33)


def version_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


def offered_versions(all_patches: bool) -> list[str]:
    """onnxruntime versions pip offers for this interpreter, from 1.15 on."""
    listing = subprocess.run(
        [sys.executable, "-m", "pip", "index", "versions", "onnxruntime"], capture_output=True, text=True, check=True
    ).stdout
    found = re.search(r"Available versions: (.*)", listing)
    versions = [v.strip() for v in found.group(1).split(",")] if found else []
    versions = sorted(
        (v for v in versions if re.fullmatch(r"\d+\.\d+\.\d+", v) and version_tuple(v)[:2] >= OLDEST), key=version_tuple
    )
    if all_patches:
        return versions
    newest = {}
    for v in versions:
        newest[version_tuple(v)[:2]] = v
    return list(newest.values())


def locked_pins() -> dict[str, str]:
    """name -> version of requirements/deploy.lock."""
    text = (REPO / "requirements" / "deploy.lock").read_text()
    return dict(re.findall(r"^([A-Za-z0-9_.-]+)==([^\s\\]+)", text, re.MULTILINE))


def pip(venv: Path, *args: str) -> None:
    subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *args],
        check=True,
    )


def make_venv(path: Path, requirements: list[str], wheel: Path, lock: bool = False) -> None:
    shutil.rmtree(path, ignore_errors=True)
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    if lock:
        pip(path, "--require-hashes", "--no-deps", "-r", str(REPO / "requirements" / "deploy.lock"))
    else:
        pip(path, *requirements)
    if wheel is not None:
        pip(path, "--no-deps", str(wheel))


def requirements_for(version: str, pins: dict[str, str]) -> list[str]:
    keep = ("pyyaml", "simplejpeg")
    wanted = [f"onnxruntime=={version}"] + [f"{name}=={pins[name]}" for name in keep if name in pins]
    if version_tuple(version)[:2] >= NUMPY_2_FROM:
        wanted += [f"numpy=={pins['numpy']}", f"opencv-python-headless=={pins['opencv-python-headless']}"]
    else:
        wanted += ["numpy<2", "opencv-python-headless<4.11"]  # OpenCV 4.11 and later need numpy 2
    return wanted


def build_wheel(out: Path) -> Path:
    shutil.rmtree(out, ignore_errors=True)
    subprocess.run(
        ["sh", str(REPO / "deploy" / "build_wheel.sh"), str(REPO), str(REPO / "requirements" / "build.lock"), str(out)],
        check=True,
    )
    return next(out.glob("siwnet-*.whl"))


def write_probes(folder: Path) -> None:
    """One-operator models: IR versions at opset 17, opsets at IR 8."""
    from onnx import TensorProto, helper

    folder.mkdir(parents=True, exist_ok=True)

    def model(ir: int, opset: int):
        graph = helper.make_graph(
            [helper.make_node("Identity", ["x"], ["y"])],
            "probe",
            [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
            [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
        )
        proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
        proto.ir_version = ir
        return proto.SerializeToString()

    for ir in PROBE_IR:
        (folder / f"ir{ir}.onnx").write_bytes(model(ir, 17))
    for opset in PROBE_OPSETS:
        (folder / f"opset{opset}.onnx").write_bytes(model(8, opset))


def write_bevs(path: Path, frames: Path, calib: Path) -> None:
    import numpy as np

    from siwnet.runtime.estimator import FrictionEstimator
    from siwnet.runtime.frames import IMAGE_SUFFIXES

    estimator = FrictionEstimator(REPO / "models" / "siwnet-demo.onnx", calib)
    paths = sorted(p for p in frames.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    np.save(path, np.stack([estimator.load_bev(p)[0] for p in paths]))


def worker(args) -> int:
    """Runs inside one release's environment: probe (or time one model) and print JSON."""
    import numpy as np
    import onnxruntime as ort

    result = {"onnxruntime": ort.__version__, "numpy": np.__version__}
    if args.probe:
        try:
            import cv2

            result["opencv"] = cv2.__version__
        except ImportError:  # --probe-only environments
            result["opencv"] = "-"
        ort.set_default_logger_severity(4)

        def opens(name: str) -> bool:
            try:
                ort.InferenceSession(str(Path(args.probe) / name), providers=["CPUExecutionProvider"])
                return True
            except Exception:
                return False

        result["newest_ir"] = max((ir for ir in PROBE_IR if opens(f"ir{ir}.onnx")), default=None)
        result["newest_opset"] = max((o for o in PROBE_OPSETS if opens(f"opset{o}.onnx")), default=None)
    else:
        from siwnet.runtime.session import SessionSettings, open_session

        bevs = np.load(args.bevs)
        session = open_session(args.time, SessionSettings(intra_op_threads=2))
        times = []
        for run in range(args.runs + 5):
            bev = bevs[run % len(bevs)][None]
            start = time.perf_counter()
            session.run(None, {"bev": bev})
            if run >= 5:  # the first runs warm the memory arena up
                times.append((time.perf_counter() - start) * 1000)
        result["ms"] = float(np.median(times))
        # The model's own outputs on the same BEVs: onnxruntime's part of any difference, apart
        # from the decoding and warp that siwnet-infer's rows also contain.
        outputs = [session.run(None, {"bev": bev[None]}) for bev in bevs]
        result["outputs"] = [[float(o[0]) for o in run] for run in outputs]
    print(json.dumps(result))
    return 0


def run_json(command: list[str]) -> dict:
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        return {"error": (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def infer_rows(venv: Path, model: Path, frames: Path, calib: Path, out: Path) -> dict | str:
    """siwnet-infer's numbers per frame in that environment, or its error line."""
    done = subprocess.run(
        [str(venv / "bin" / "siwnet-infer"), str(frames), "--model", str(model), "--calib", str(calib), "-o", str(out)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        return (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
    with open(out, newline="") as file:
        rows = list(csv.DictReader(file))
    if any(row["status"] != "ok" for row in rows):
        return "some frames failed: " + "; ".join(row["error"] for row in rows if row["status"] != "ok")
    names = NUMBERS + tuple(name for name in TRACK_NUMBERS if name in rows[0])
    return {row["image"]: [float(row[name]) for name in names] for row in rows}


def differences(ours, reference) -> tuple[float, float]:
    """max |friction/sigma difference|, max |bound difference| against the locked run: rows
    of siwnet-infer (image -> numbers) or the model's outputs on the BEVs (lists of numbers)."""
    pairs = (
        zip(ours, reference)
        if isinstance(reference, list)
        else ((ours[image], values) for image, values in reference.items())
    )
    point = bound = 0.0
    for other, values in pairs:
        if len(other) != len(values):  # a run that lost outputs (or track columns) is no match
            return float("inf"), float("inf")
        # Each group of four: friction, sigma, lower, upper (the whole ROI's, then each track's).
        for index, (a, b) in enumerate(zip(other, values)):
            if index % 4 < 2:
                point = max(point, abs(a - b))
            else:
                bound = max(bound, abs(a - b))
    return point, bound


def measure(name: str, venv: Path, args, work: Path) -> dict:
    entry = {"name": name}
    entry.update(run_json([str(venv / "bin" / "python"), __file__, "--worker", "--probe", str(work / "probe")]))
    for kind, model in zip(KINDS, (args.model, args.int8, args.tracks, args.tracks_int8)):
        if model is None or not model.is_file():  # no int8 tracks model unless one passed the int8 gate
            entry[f"{kind}_rows"] = entry[f"{kind}_outputs"] = "-"
            continue
        rows = infer_rows(venv, model, args.frames, args.calib, work / f"{name}-{kind}.csv")
        entry[f"{kind}_rows"] = rows
        timing = run_json(
            [
                str(venv / "bin" / "python"),
                __file__,
                "--worker",
                "--time",
                str(model),
                "--bevs",
                str(work / "bevs.npy"),
                "--runs",
                str(args.runs),
            ]
        )
        entry[f"{kind}_ms"] = timing.get("ms")
        entry[f"{kind}_outputs"] = timing.get("outputs") or timing.get("error")
    return entry


def within_limits(kind: str, point: float, bound: float) -> bool:
    if not kind.endswith("int8"):
        return max(point, bound) <= FP32_LIMIT
    return point <= INT8_FRICTION_LIMIT and bound <= INT8_BOUND_LIMIT


def difference_cell(kind: str, entry: dict, reference: dict) -> str:
    """'model, siwnet-infer' maximum differences (int8: friction/sigma and bounds each)."""
    parts = []
    for key in (f"{kind}_outputs", f"{kind}_rows"):
        ours, theirs = entry.get(key), reference.get(key)
        if not isinstance(ours, (dict, list)) or not isinstance(theirs, (dict, list)):
            parts.append(ours if isinstance(ours, str) else "-")
            continue
        point, bound = differences(ours, theirs)
        text = f"{max(point, bound):.1e}" if not kind.endswith("int8") else f"{point:.1e} / {bound:.1e}"
        if key.endswith("outputs") and not within_limits(kind, point, bound):
            text += " (over the limit)"
        parts.append(text)
    return "; ".join(parts)


def opens_cell(rows) -> str:
    return "yes" if isinstance(rows, dict) else "-" if rows == "-" else "no"


def table(entries: list[dict], reference: dict) -> str:
    lines = [
        "| onnxruntime | numpy, OpenCV | newest IR, opset it opens | opens fp32, int8, tracks, tracks int8 | "
        "fp32 max diff: model; siwnet-infer | int8 max diff (friction, sigma / bounds): model; siwnet-infer | "
        "tracks max diff | tracks int8 max diff | fp32 ms/frame | int8 ms/frame |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for entry in entries:
        cells = [
            entry.get("onnxruntime", entry["name"]) + (" (locked)" if entry is reference else ""),
            f"{entry.get('numpy', '?')}, {entry.get('opencv', '?')}",
            f"{entry.get('newest_ir')}, {entry.get('newest_opset')}",
            "not run (probe only)"
            if entry.get("fp32_rows") == "-"
            else ", ".join(opens_cell(entry.get(f"{k}_rows")) for k in KINDS),
            *(difference_cell(kind, entry, reference) for kind in KINDS),
        ]
        cells += [f"{entry[k]:.1f}" if entry.get(k) is not None else "-" for k in ("fp32_ms", "int8_ms")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--versions", nargs="*", help="onnxruntime versions (default: what pip offers, 1.15 on)")
    parser.add_argument("--all-patches", action="store_true", help="every patch release, not only the newest")
    parser.add_argument("--model", type=Path, default=REPO / "models" / "siwnet-demo.onnx")
    parser.add_argument("--int8", type=Path, default=REPO / "models" / "siwnet-demo-int8.onnx")
    parser.add_argument("--tracks", type=Path, default=REPO / "models" / "siwnet-demo-tracks.onnx")
    parser.add_argument("--tracks-int8", type=Path, help="an int8 tracks model (`make demo-tracks-int8`)")
    parser.add_argument("--frames", type=Path, default=REPO / "examples" / "frames")
    parser.add_argument("--calib", type=Path, default=REPO / "examples" / "camera.yaml")
    parser.add_argument("--runs", type=int, default=40, help="timed runs per model and release")
    parser.add_argument("--work", type=Path, default=REPO / "build" / "ort-versions")
    parser.add_argument("--keep", action="store_true", help="keep each release's environment")
    parser.add_argument(
        "--no-locked", action="store_true", help="skip the locked run (for --render with another run's file first)"
    )
    parser.add_argument(
        "--probe-only",
        action="store_true",
        help="only the newest IR version and opset each release opens (onnxruntime and numpy alone)",
    )
    parser.add_argument("--json", type=Path, help="write every figure here too")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--probe", help=argparse.SUPPRESS)
    parser.add_argument("--time", help=argparse.SUPPRESS)
    parser.add_argument("--bevs", help=argparse.SUPPRESS)
    parser.add_argument(
        "--render",
        type=Path,
        nargs="+",
        help="print one table of earlier runs' --json files (the first one's locked run as reference)",
    )
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args)
    if args.render:
        runs = [json.loads(path.read_text()) for path in args.render]
        reference = runs[0]["reference"]
        entries = sorted((e for run in runs for e in run["entries"]), key=lambda e: version_tuple(e["name"]))
        print("\n".join(dict.fromkeys(run["machine"] for run in runs)) + "\n")
        print(table([reference] + entries, reference))
        return 0

    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    versions = args.versions or offered_versions(args.all_patches)
    write_probes(work / "probe")
    write_bevs(work / "bevs.npy", args.frames, args.calib)
    wheel = None if args.probe_only else build_wheel(work / "wheel")
    pins = locked_pins()
    print(f"{len(versions)} onnxruntime releases: {', '.join(versions)}", file=sys.stderr)

    reference = {"name": "locked"}
    if not (args.probe_only or args.no_locked):
        venv = work / "venv-locked"
        make_venv(venv, [], wheel, lock=True)
        reference = measure("locked", venv, args, work)
        if not args.keep:
            shutil.rmtree(venv)
    entries = []
    for version in versions:
        started = time.monotonic()
        venv = work / f"venv-{version}"
        try:
            if args.probe_only:
                make_venv(
                    venv,
                    requirements_for(version, pins)[:1]
                    + [f"numpy=={pins['numpy']}" if version_tuple(version)[:2] >= NUMPY_2_FROM else "numpy<2"],
                    None,
                )
                entry = {"name": version, "fp32_rows": "-", "int8_rows": "-"}
                entry.update(
                    run_json([str(venv / "bin" / "python"), __file__, "--worker", "--probe", str(work / "probe")])
                )
            else:
                make_venv(venv, requirements_for(version, pins), wheel)
                entry = measure(version, venv, args, work)
        except subprocess.CalledProcessError as error:
            entry = {
                "name": version,
                "onnxruntime": version,
                "fp32_rows": f"install failed ({error})",
                "int8_rows": "install failed",
            }
        entries.append(entry)
        if args.json:  # after every release, so that an interrupted run keeps what it measured
            args.json.write_text(json.dumps({"machine": "(interrupted)", "reference": reference, "entries": entries}))
        if not args.keep:
            shutil.rmtree(venv, ignore_errors=True)
        print(f"onnxruntime {version}: {time.monotonic() - started:.0f} s", file=sys.stderr)

    machine = (
        f"{time.strftime('%Y-%m-%d')}, {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, {args.runs} timed runs per model (median)"
    )
    if args.json:
        args.json.write_text(json.dumps({"machine": machine, "reference": reference, "entries": entries}, indent=1))
    print(f"{machine}\n")
    print(table([reference] + entries, reference))
    bad = (
        []
        if args.probe_only
        else [
            e["name"]
            for e in entries
            if not all(isinstance(e.get(f"{k}_rows"), dict) or e.get(f"{k}_rows") == "-" for k in KINDS)
        ]
    )
    if bad:
        print(f"\ndo not open or run: {', '.join(bad)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
