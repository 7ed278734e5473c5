"""What waiting on a watch folder costs: CPU seconds per second with N old files and nothing new.

    python benchmarks/watch_folder_cost.py [--files 50000] [--seconds 3]

Three ways of waiting, each in its own process, alternated, medians of --repeats:
inotify (the default on Linux), the fallback without inotify (the folder listed again only
when its modification time changes), and listing the folder on every poll (20 times a second).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MODES = ("inotify", "no-inotify", "list-every-poll")


def measure(folder: Path, mode: str, seconds: float) -> float:
    from siwnet.stream import folder_source

    if mode != "inotify":
        folder_source.FolderEvents.open = staticmethod(lambda folder: None)
    source = folder_source.FolderSource(folder, settle_s=0.25)
    if mode == "list-every-poll":
        wait = source._wait

        def relist():
            wait()
            source._relist = True

        source._wait = relist
    time.sleep(1.1)  # past the fallback's one-second window after the files were written
    start, wall = time.process_time(), time.monotonic()
    while time.monotonic() - wall < seconds:
        source.read()
    return (time.process_time() - start) / (time.monotonic() - wall)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=50_000)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--one", nargs=2, metavar=("FOLDER", "MODE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(measure(Path(args.one[0]), args.one[1], args.seconds))
        return
    with tempfile.TemporaryDirectory() as folder:
        for i in range(args.files):
            open(Path(folder) / f"{i:06d}.jpg", "wb").close()
        results = {mode: [] for mode in MODES}
        for _ in range(args.repeats):
            for mode in MODES:
                out = subprocess.run(
                    [sys.executable, __file__, "--one", folder, mode, "--seconds", str(args.seconds)],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                results[mode].append(float(out.stdout))
    print(f"{args.files} old files, nothing new, {args.seconds:g} s per run, median of {args.repeats}:")
    print("| waiting | CPU (share of one core) |\n| --- | --- |")
    for mode in MODES:
        print(f"| {mode} | {100 * statistics.median(results[mode]):.1f}% |")


if __name__ == "__main__":
    main()
