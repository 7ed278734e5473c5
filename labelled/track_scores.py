"""Per-wheel-track scores of `siwnet eval`: each track's metrics, and split detection.

A frame is *split* when its tracks' friction differs by more than SPLIT_THRESHOLD (the
issue's |f_left - f_right| > 0.2): the estimate says split when the estimated frictions do,
the labels when the labelled ones do. Recall is counted over the frames labelled split, false
alarms over the frames labelled *uniform* (|difference| at most UNIFORM_LIMIT); frames in
between are neither, since a label's own noise can put them on either side (counted apart).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from siwnet.labelled import metrics
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, TRACK_NAMES

SPLIT_THRESHOLD = 0.2
UNIFORM_LIMIT = 0.1


def split_detection(target: dict[str, np.ndarray], friction: dict[str, np.ndarray]) -> dict[str, Any]:
    """Recall on labelled-split frames and false alarms on labelled-uniform ones."""
    true_gap = np.abs(target["left"] - target["right"])
    estimated_gap = np.abs(friction["left"] - friction["right"])
    said_split = estimated_gap > SPLIT_THRESHOLD
    split, uniform = true_gap > SPLIT_THRESHOLD, true_gap <= UNIFORM_LIMIT
    return {
        "threshold": SPLIT_THRESHOLD,
        "uniform_limit": UNIFORM_LIMIT,
        "split_frames": int(split.sum()),
        "uniform_frames": int(uniform.sum()),
        "between_frames": int((~split & ~uniform).sum()),
        "recall": float(said_split[split].mean()) if split.any() else None,
        "false_alarm_rate": float(said_split[uniform].mean()) if uniform.any() else None,
    }


def track_scores(
    target: dict[str, np.ndarray],
    outputs: dict[str, dict[str, np.ndarray]],
    whole_mae: float,
    level: float = DEFAULT_INTERVAL_LEVEL,
) -> dict[str, Any]:
    """Scores per track and of both together, their MAE against the whole ROI's, and split detection."""
    scores = {}
    for name in TRACK_NAMES:
        out = outputs[name]
        scores[name] = metrics.score(
            target[name], out["friction"], out["lower"], out["upper"], level, out["sigma"]
        ).as_dict()
    both = {key: np.concatenate([outputs[name][key] for name in TRACK_NAMES]) for key in outputs["left"]}
    together = metrics.score(
        np.concatenate([target[name] for name in TRACK_NAMES]),
        both["friction"],
        both["lower"],
        both["upper"],
        level,
        both["sigma"],
    ).as_dict()
    return {
        **scores,
        "both": together,
        "mae_ratio_to_whole_roi": together["mae"] / whole_mae if whole_mae > 0 else None,
        "split": split_detection(target, {name: outputs[name]["friction"] for name in TRACK_NAMES}),
    }


def format_tracks(result: dict[str, Any]) -> list[str]:
    """Lines of the `siwnet eval` table for a per-track evaluation."""
    tracks = result["tracks"]
    lines = []
    for name in (*TRACK_NAMES, "both"):
        s = tracks[name]
        lines.append(
            f"{'track ' + name:<14} {s['mae']:7.4f} {s['rmse']:7.4f} {s['interval_score']:7.4f} "
            f"{s['crps']:7.4f} {s['coverage']:7.3f} {s['width']:7.4f}"
        )
    split = tracks["split"]
    recall = "-" if split["recall"] is None else f"{split['recall']:.3f}"
    alarms = "-" if split["false_alarm_rate"] is None else f"{split['false_alarm_rate']:.3f}"
    ratio = tracks["mae_ratio_to_whole_roi"]
    lines.append(
        f"per-track MAE {'-' if ratio is None else f'{ratio:.3f}'}x the whole ROI's; split "
        f"(|f_left - f_right| > {split['threshold']:g}): recall {recall} on {split['split_frames']} split "
        f"frames, false alarms {alarms} on {split['uniform_frames']} uniform frames (<= "
        f"{split['uniform_limit']:g}; {split['between_frames']} in between not counted)"
    )
    return lines
