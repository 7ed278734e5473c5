"""`siwnet split`: train/val/test CSVs in which no group, or no run of close frames, crosses two sets.

Frames from one place and time look alike; if they fall into both training and test sets
the test score flatters the model. So whole units are assigned to sets: a `group` value,
or with `--by timestamp` a run of frames whose consecutive timestamps are at most `--gap`
seconds apart. Units are shuffled with the seed, then each goes to the set furthest
below its target frame count, which keeps every set within one unit of its target.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siwnet.commands.options import UsageError
from siwnet.labelled.labels import LabelsError, read_labels, write_labels
from siwnet.labelled.split import DEFAULT_GAP_S, SET_NAMES, split_labels


def main(argv: list[str], prog: str = "siwnet split") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("labels", type=Path, help="labels CSV (reference format with a header giving group/timestamp)")
    parser.add_argument("--by", choices=("group", "timestamp"), required=True, help="what keeps frames together")
    parser.add_argument(
        "--gap",
        type=float,
        default=DEFAULT_GAP_S,
        help="with --by timestamp: seconds that end a run (default %(default)s)",
    )
    parser.add_argument(
        "--ratios", default="0.7,0.15,0.15", help="train,val,test fractions of frames (default %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="shuffle seed (default %(default)s)")
    parser.add_argument(
        "--out-dir", type=Path, default=None, help="where train/val/test.csv go (default: the CSV's folder)"
    )
    parser.add_argument("--force", action="store_true", help="replace existing train/val/test CSVs")
    args = parser.parse_args(argv)

    try:
        if not args.gap >= 0:
            raise UsageError(f"--gap {args.gap}: must be zero or more seconds")
        ratios = parse_ratios(args.ratios)
        labels = read_labels(args.labels)
        out_dir = args.out_dir if args.out_dir is not None else args.labels.resolve().parent
        outputs = {name: out_dir / f"{name}.csv" for name in SET_NAMES}
        _check_outputs(outputs, args.labels, args.force)
        split = split_labels(labels, args.by, ratios, args.seed, args.gap)
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, frames in split.sets.items():
            write_labels(outputs[name], labels, frames)
    except (UsageError, LabelsError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{prog}: cannot write {error.filename}: {error.strerror}", file=sys.stderr)
        return 2

    total = len(labels)
    unit_word = "group" if args.by == "group" else "run"
    for (name, frames), ratio in zip(split.sets.items(), ratios):
        units = len(split.units[name])
        print(
            f"{name}: {len(frames)} frames ({len(frames) / total:.1%}, target {ratio:.1%}), "
            f"{units} {unit_word}{'' if units == 1 else 's'} -> {outputs[name]}"
        )
        if not frames and ratio > 0:
            print(f"{prog}: warning: the {name} set is empty; more {unit_word}s are needed", file=sys.stderr)
    return 0


def _check_outputs(outputs: dict[str, Path], source: Path, force: bool) -> None:
    for path in outputs.values():
        if path.exists() and path.resolve() == source.resolve():
            raise UsageError(f"{path} is the input; choose another --out-dir")
        if path.exists() and not force:
            raise UsageError(f"{path} exists; use --force to replace it or choose another --out-dir")


def parse_ratios(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"--ratios {text!r}: expected three numbers like 0.7,0.15,0.15") from None
    if len(values) != 3 or any(not (0 <= value <= 1) for value in values):
        raise UsageError(f"--ratios {text!r}: expected three numbers in 0 ... 1 (train, val, test)")
    if abs(sum(values) - 1) > 1e-6:
        raise UsageError(f"--ratios {text!r}: they add up to {sum(values):g}; they must add up to 1")
    return values
