"""`siwnet split`: train/val/test CSVs in which no group, or no run of close frames, crosses two sets.

Frames from one place and time look alike; if they fall into both training and test sets
the test score flatters the model. So whole units are assigned to sets: a `group` value,
or with `--by timestamp` a run of frames whose consecutive timestamps are at most `--gap`
seconds apart. Units are shuffled with the seed, then each goes to the set furthest
below its target frame count, which keeps every set within one unit of its target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siwnet.labelled.labels import LabelledFrame, Labels, LabelsError

SET_NAMES = ("train", "val", "test")
DEFAULT_RATIOS = (0.7, 0.15, 0.15)
DEFAULT_GAP_S = 60.0


@dataclass(frozen=True)
class Split:
    """Frames per set, in input order, and the units each set received."""

    sets: dict[str, list[LabelledFrame]]
    units: dict[str, list[str]]


def units_by_group(frames: tuple[LabelledFrame, ...] | list[LabelledFrame]) -> dict[str, list[LabelledFrame]]:
    units: dict[str, list[LabelledFrame]] = {}
    for frame in frames:
        units.setdefault(frame.group, []).append(frame)
    return units


def units_by_timestamp(
    frames: tuple[LabelledFrame, ...] | list[LabelledFrame], gap_s: float
) -> dict[str, list[LabelledFrame]]:
    """Runs of frames in time order, cut wherever consecutive timestamps differ by more than gap_s."""
    ordered = sorted(frames, key=lambda frame: (frame.timestamp, frame.line))
    units: dict[str, list[LabelledFrame]] = {}
    run: list[LabelledFrame] = []
    for frame in ordered:
        if run and frame.timestamp - run[-1].timestamp > gap_s:
            units[f"run{len(units):06d}"] = run
            run = []
        run.append(frame)
    if run:
        units[f"run{len(units):06d}"] = run
    return units


def assign_units(unit_sizes: dict[str, int], ratios: tuple[float, ...], seed: int) -> list[int]:
    """Set index per unit (in sorted unit order): shuffled, then greedy by largest deficit.

    A set only receives a unit while it is below its target, so it ends less than one
    unit above it; and as the overshoots of the others pay for any shortfall, no set ends
    a whole unit below it either.
    """
    names = sorted(unit_sizes)
    order = np.random.default_rng(seed).permutation(len(names))
    total = sum(unit_sizes.values())
    targets = np.array(ratios, dtype=np.float64) * total
    counts = np.zeros(len(ratios))
    assignment = [0] * len(names)
    for position in order:
        deficits = targets - counts
        chosen = int(np.argmax(deficits))  # ties go to the earlier set
        assignment[position] = chosen
        counts[chosen] += unit_sizes[names[position]]
    return assignment


def split_labels(labels: Labels, by: str, ratios: tuple[float, ...], seed: int, gap_s: float = DEFAULT_GAP_S) -> Split:
    if by == "group":
        if not labels.has_groups:
            raise LabelsError(
                labels.path, "no group column; add a header image,grip,group (or timestamp) or split by timestamp"
            )
        units = units_by_group(labels.frames)
    elif by == "timestamp":
        if not labels.has_timestamps:
            raise LabelsError(labels.path, "no timestamp column; add a header image,grip,timestamp or split by group")
        units = units_by_timestamp(labels.frames, gap_s)
    else:
        raise ValueError(f"split by {by!r}: by group or timestamp")
    needed = sum(1 for ratio in ratios if ratio > 0)
    if len(units) < needed:
        raise LabelsError(
            labels.path,
            f"{len(units)} {'group' if by == 'group' else 'run'}(s) cannot fill "
            f"{needed} sets; each unit goes to one set",
        )
    names = sorted(units)
    assignment = assign_units({name: len(units[name]) for name in names}, ratios, seed)
    chosen_units = {set_name: [] for set_name in SET_NAMES}
    for name, index in zip(names, assignment):
        chosen_units[SET_NAMES[index]].append(name)
    sets = {}
    for set_name in SET_NAMES:
        members = {frame.line for name in chosen_units[set_name] for frame in units[name]}
        sets[set_name] = [frame for frame in labels.frames if frame.line in members]
    return Split(sets=sets, units=chosen_units)
