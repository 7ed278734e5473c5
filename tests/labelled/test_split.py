"""`siwnet split`: no group (or run of close frames) in two sets, ratios within one unit, repeatable."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from siwnet.commands.split import main
from siwnet.labelled.labels import read_labels
from siwnet.labelled.split import assign_units, split_labels, units_by_timestamp

RATIOS = (0.7, 0.15, 0.15)


def write_drives(folder: Path, sizes: list[int], seed: int = 0, gap_s: float = 3600.0) -> Path:
    """A headed labels CSV of drives with the given frame counts, 2 s apart inside a drive."""
    rng = np.random.default_rng(seed)
    rows = ["image,grip,timestamp,group"]
    start = 1_700_000_000.0
    for drive, size in enumerate(sizes):
        for frame in range(size):
            name = f"frames/d{drive:03d}_{frame:03d}.jpg"
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_bytes(b"")
            rows.append(f"{name},{rng.uniform(0.09, 0.82):.2f},{start + 2.0 * frame:.1f},drive{drive:03d}")
        start += 2.0 * size + gap_s
    path = folder / "labels.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def uneven_sizes(count: int, seed: int) -> list[int]:
    return [int(size) for size in np.random.default_rng(seed).integers(1, 25, size=count)]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_groups_stay_whole_and_ratios_are_within_one_group(tmp_path, seed):
    sizes = uneven_sizes(60, seed)
    labels = read_labels(write_drives(tmp_path, sizes))
    split = split_labels(labels, "group", RATIOS, seed=seed)
    total = sum(sizes)
    largest = max(sizes)
    groups_per_set = {name: {frame.group for frame in frames} for name, frames in split.sets.items()}
    assert not groups_per_set["train"] & groups_per_set["val"]
    assert not groups_per_set["train"] & groups_per_set["test"]
    assert not groups_per_set["val"] & groups_per_set["test"]
    assert sum(len(frames) for frames in split.sets.values()) == total
    assert sorted(frame.line for frames in split.sets.values() for frame in frames) == [f.line for f in labels.frames]
    for (name, frames), ratio in zip(split.sets.items(), RATIOS):
        assert abs(len(frames) - ratio * total) < largest, name
        assert frames, name


def test_greedy_assignment_bound_holds_for_many_random_cases():
    rng = np.random.default_rng(7)
    for case in range(300):
        sizes = {f"u{i}": int(s) for i, s in enumerate(rng.integers(1, 40, size=rng.integers(3, 40)))}
        raw = rng.uniform(0.05, 1.0, size=3)
        ratios = tuple(raw / raw.sum())
        assignment = assign_units(sizes, ratios, seed=case)
        counts = np.zeros(3)
        for name, index in zip(sorted(sizes), assignment):
            counts[index] += sizes[name]
        total = sum(sizes.values())
        assert np.all(np.abs(counts - np.array(ratios) * total) < max(sizes.values())), (case, counts)


def test_same_seed_same_split_and_another_seed_differs(tmp_path):
    labels = read_labels(write_drives(tmp_path, uneven_sizes(40, 5)))
    first = split_labels(labels, "group", RATIOS, seed=11)
    again = split_labels(labels, "group", RATIOS, seed=11)
    other = split_labels(labels, "group", RATIOS, seed=12)
    assert first.units == again.units
    assert first.sets == again.sets
    assert first.units != other.units


def test_timestamp_runs_never_cross_sets(tmp_path):
    # Ten drives whose frames are 2 s apart, one hour between drives; the group column is
    # deliberately useless (one value) so only time can keep drives together.
    path = write_drives(tmp_path, [8] * 10)
    rows = path.read_text().splitlines()
    rows = [rows[0]] + [row.rsplit(",", 1)[0] + ",same" for row in rows[1:]]
    path.write_text("\n".join(rows) + "\n")
    labels = read_labels(path)
    runs = units_by_timestamp(labels.frames, gap_s=60)
    assert len(runs) == 10 and all(len(run) == 8 for run in runs.values())
    split = split_labels(labels, "timestamp", RATIOS, seed=0, gap_s=60)
    for frames in split.sets.values():
        times = sorted(frame.timestamp for frame in frames)
        starts = [t for i, t in enumerate(times) if i == 0 or t - times[i - 1] > 60]
        # each set holds whole runs: every run has all its 8 frames in it
        assert len(times) == 8 * len(starts)
    for frames, ratio in zip(split.sets.values(), RATIOS):
        assert abs(len(frames) - ratio * 80) < 8
    # a gap larger than the hour between drives joins everything into one run
    assert len(units_by_timestamp(labels.frames, gap_s=4000)) == 1


def test_cli_writes_three_csvs_in_the_input_format(tmp_path, capsys):
    source = write_drives(tmp_path, uneven_sizes(30, 3))
    out_dir = tmp_path / "splits"
    assert (
        main([str(source), "--by", "group", "--ratios", "0.7,0.15,0.15", "--seed", "4", "--out-dir", str(out_dir)]) == 0
    )
    printed = capsys.readouterr().out
    assert "train:" in printed and "val:" in printed and "test:" in printed
    header = source.read_text().splitlines()[0]
    all_images = set()
    for name in ("train", "val", "test"):
        text = (out_dir / f"{name}.csv").read_text()
        assert text.splitlines()[0] == header
        part = read_labels(out_dir / f"{name}.csv")  # relative paths still resolve from the new folder
        all_images |= {frame.image for frame in part.frames}
    assert all_images == {frame.image for frame in read_labels(source).frames}


def test_cli_refuses_to_overwrite_and_reports_bad_options(tmp_path, capsys):
    source = write_drives(tmp_path, uneven_sizes(10, 1))
    assert main([str(source), "--by", "group"]) == 0
    capsys.readouterr()
    assert main([str(source), "--by", "group"]) == 2
    assert "exists; use --force" in capsys.readouterr().err
    assert main([str(source), "--by", "group", "--force"]) == 0
    capsys.readouterr()
    assert main([str(source), "--by", "group", "--ratios", "0.7,0.2,0.2", "--force"]) == 2
    assert "add up to 1.1" in capsys.readouterr().err

    reference = tmp_path / "reference.csv"
    reference.write_text("frames/d000_000.jpg,0.5\n")
    assert main([str(reference), "--by", "group", "--out-dir", str(tmp_path / "r")]) == 2
    assert "no group column" in capsys.readouterr().err

    few = tmp_path / "few" / "labels.csv"
    few.parent.mkdir()
    (few.parent / "a.jpg").write_bytes(b"")
    few.write_text("image,grip,group\na.jpg,0.5,g1\na.jpg,0.5,g2\n")
    assert main([str(few), "--by", "group"]) == 2
    assert "2 group(s) cannot fill 3 sets" in capsys.readouterr().err


def test_cli_bad_labels_exit_2_in_one_line_without_traceback(tmp_path):
    source = tmp_path / "labels.csv"
    source.write_text("image,grip,group\nmissing.jpg,0.5,g1\nmissing.jpg,3,g2\n")
    result = subprocess.run(
        [sys.executable, "-m", "siwnet", "split", str(source), "--by", "group"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "line 2:" in lines[0] and "line 3:" in lines[0]
    assert not (tmp_path / "train.csv").exists()
