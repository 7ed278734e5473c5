"""The per-track goals of benchmarks/README.md from `siwnet eval --json` results of fresh test sets.

    python benchmarks/track_goals.py work/tracks/eval-201.json work/tracks/eval-202.json ...

One row per set and the median and range over them: split recall and false alarms, per-track
MAE against the whole ROI's, per-track coverage, and whether each goal holds on every set
and, for two or more sets, recall and coverage pooled over them with their standard errors
(a report: the exit code is 0 either way, 2 for files that are not such results).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

GOALS = {
    "recall": (lambda v: v >= 0.9, ">= 0.9"),
    "false_alarms": (lambda v: v <= 0.05, "<= 0.05"),
    "mae_ratio": (lambda v: v <= 1.1, "<= 1.1"),
    "coverage": (lambda v: 0.88 <= v <= 0.92, "0.88-0.92"),
}


def row(result: dict) -> dict:
    tracks = result["tracks"]
    return {
        "set": Path(result["data"]).parent.name,
        "frames": result["frames"],
        "split_frames": tracks["split"]["split_frames"],
        "uniform_frames": tracks["split"]["uniform_frames"],
        "recall": tracks["split"]["recall"],
        "false_alarms": tracks["split"]["false_alarm_rate"],
        "whole_mae": result["siwnet"]["mae"],
        "track_mae": tracks["both"]["mae"],
        "mae_ratio": tracks["mae_ratio_to_whole_roi"],
        "coverage": tracks["both"]["coverage"],
        "whole_coverage": result["siwnet"]["coverage"],
    }


def main(paths: list[str]) -> int:
    try:
        rows = [row(json.loads(Path(p).read_text())) for p in paths]
    except (OSError, ValueError, KeyError, TypeError) as error:
        print(f"track_goals: expected `siwnet eval --json` results of a per-track model ({error})", file=sys.stderr)
        return 2
    if not rows:
        print("track_goals: give one or more `siwnet eval --json` result files", file=sys.stderr)
        return 2
    columns = list(rows[0])
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        print("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r.values()) + " |")
    for name, (test, text) in GOALS.items():
        values = sorted(r[name] for r in rows)
        ok = all(test(v) for v in values)
        print(
            f"{name}: median {values[len(values) // 2]:.3f}, range {values[0]:.3f}-{values[-1]:.3f}, goal {text}: "
            f"{'held on every set' if ok else 'NOT held on every set'}"
        )
    if len(rows) > 1:
        print(pooled(rows))
    return 0


def pooled(rows: list[dict]) -> str:
    """Recall and coverage over all the sets' frames together, each with its binomial standard error:
    how far the model's own rate may lie from what the sets measured. Frames are taken as
    independent, and a frame's two tracks as one sample (they are covered or missed together
    more often than not); two frames of one drive are not quite independent either."""
    split = sum(r["split_frames"] for r in rows)
    recall = sum(r["recall"] * r["split_frames"] for r in rows) / split
    frames = sum(r["frames"] for r in rows)
    coverage = sum(r["coverage"] * r["frames"] for r in rows) / frames
    return (
        f"pooled over {len(rows)} sets: recall {recall:.3f} +- {(recall * (1 - recall) / split) ** 0.5:.3f} "
        f"({split} split frames), per-track coverage {coverage:.3f} +- "
        f"{(coverage * (1 - coverage) / frames) ** 0.5:.3f} ({frames} frames)"
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
