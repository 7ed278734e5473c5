"""An ONNX model on a labelled set, scored as in the paper's Tables II-IV (`siwnet eval`).

Frames run through FrictionEstimator, the class siwnet-infer uses, so the scores are
those of the deployed pipeline (decode, reduced JPEG decode where the calibration allows
it, warp, model). Scores: MAE, RMSE, mean interval score, mean CRPS, coverage and mean
width of the interval for SIWNet and for the static e90 baseline (point estimate +- the
90th percentile of absolute validation errors). With a per-track model, a camera file with
wheel tracks and labels with grip_left,grip_right, each track is scored too, with split
detection (labelled/track_scores.py).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siwnet.labelled import metrics
from siwnet.labelled.labels import Labels, read_labels
from siwnet.labelled.track_scores import format_tracks, track_scores
from siwnet.model_contract import OUTPUT_NAMES, ModelOutputError
from siwnet.runtime.estimator import FrictionEstimator, UnusableFrameError
from siwnet.runtime.frames import DEFAULT_MAX_PIXELS, FrameError
from siwnet.runtime.session import SessionSettings


@dataclass
class Predictions:
    target: np.ndarray  # friction factors from the labels
    friction: np.ndarray
    sigma: np.ndarray  # after the model's sigma scale
    lower: np.ndarray
    upper: np.ndarray
    frames: list = field(default_factory=list)  # the labelled frames scored, in label order
    refused: list[str] = field(default_factory=list)  # "image: reason" of each frame the frame checks refused
    # Per wheel track: its labels ("target") and outputs (friction, sigma, lower, upper), where both exist.
    tracks: dict[str, dict[str, np.ndarray]] | None = None


def predict(estimator: FrictionEstimator, labels: Labels, batch_size: int = 8) -> Predictions:
    """The model's outputs for every labelled frame the frame checks accept, in label order (float64).

    A frame the checks refuse (no view of the road, damage the decoder did not report) is
    left out of the scores and listed in `refused`, as siwnet-infer would give it an error row;
    any other unreadable frame is an error for the whole evaluation.
    """
    columns: dict[str, list[np.ndarray]] = {name: [] for name in OUTPUT_NAMES}
    with_tracks = estimator.tracks is not None and labels.has_tracks
    track_columns: dict[str, dict[str, list[np.ndarray]]] = {}
    scored, refused = [], []
    frames = labels.frames
    for start in range(0, len(frames), batch_size):
        chosen, bevs, scales = [], [], []
        for frame in frames[start : start + batch_size]:
            try:
                bev, scale = estimator.load_bev(frame.image)
                bevs.append(bev)
                scales.append(scale)
            except UnusableFrameError as error:
                refused.append(f"{frame.image}: {error}")
                continue
            except (FrameError, ValueError) as error:
                raise FrameError(f"{labels.path} line {frame.line}: {frame.image}: {error}") from None
            chosen.append(frame)
        if not chosen:
            continue
        estimates = estimator.estimate_bevs(np.stack(bevs), picture_scales=scales)
        for index, frame in enumerate(chosen):
            # Scores of values the contract rules out would mean nothing.
            if (problem := estimates[index].problem) is not None:
                raise ModelOutputError(f"{labels.path} line {frame.line}: {frame.image}: {problem}")
        for name, values in columns.items():
            values.append(getattr(estimates, name).astype(np.float64))
        for track, track_estimates in (estimates.tracks or {}).items() if with_tracks else ():
            for name in OUTPUT_NAMES:
                track_columns.setdefault(track, {}).setdefault(name, []).append(
                    getattr(track_estimates, name).astype(np.float64)
                )
        scored += chosen
    if not scored:
        raise FrameError(f"{labels.path}: the frame checks refused every frame ({refused[0]})")
    target = np.array([f.friction for f in scored], dtype=np.float64)
    tracks = None
    if with_tracks:
        tracks = {
            track: {
                "target": np.array([f.track_friction[track] for f in scored], dtype=np.float64),
                **{name: np.concatenate(values) for name, values in outputs.items()},
            }
            for track, outputs in track_columns.items()
        }
    return Predictions(
        target, *(np.concatenate(values) for values in columns.values()), frames=scored, refused=refused, tracks=tracks
    )


def write_predictions(
    path: str | Path, labels: Labels, predictions: Predictions, self_test_skipped: bool = False
) -> None:
    """One row per frame, for analysis beyond the summary (e.g. sigma against occlusion); with
    self_test_skipped a `self_test` column of `skipped` is appended, as siwnet-infer's rows get."""
    mark = ["skipped"] if self_test_skipped else []
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["image", "target", "friction", "sigma", "lower", "upper", *(["self_test"] if mark else [])])
        for frame, *values in zip(
            predictions.frames,
            predictions.target,
            predictions.friction,
            predictions.sigma,
            predictions.lower,
            predictions.upper,
        ):
            writer.writerow([frame.image, *(f"{v:.6f}" for v in values), *mark])


def evaluate(
    model_path,
    data_csv,
    calib=None,
    val_csv=None,
    threads: int = 2,
    predictions_csv=None,
    decode: str = "auto",
    provider: str = "cpu",
    max_pixels: int = DEFAULT_MAX_PIXELS,
    self_test: bool = True,
    trust=None,
) -> dict:
    """Scores of SIWNet and of the e90 baseline, as a JSON-ready dict.

    calib None: the labelled images are BEVs already (resized to the model's input).
    trust: a TrustPolicy (package/trust.py) the model and camera file must meet, or None.
    """
    estimator = FrictionEstimator(
        model_path,
        calib,
        provider=provider,
        settings=SessionSettings(intra_op_threads=threads),
        decode=decode,
        max_pixels=max_pixels,
        self_test=self_test,
        trust=trust,
    )
    contract = estimator.contract
    test_labels = read_labels(data_csv)
    test = predict(estimator, test_labels)
    if predictions_csv:
        write_predictions(predictions_csv, test_labels, test, self_test_skipped=not self_test)
    level = contract.interval_level

    siwnet = metrics.score(test.target, test.friction, test.lower, test.upper, level, test.sigma)
    if val_csv:
        val = predict(estimator, read_labels(val_csv))
        half_width = metrics.e90_half_width(val.target, val.friction, level)
        e90_source = "validation set"
    else:
        half_width = metrics.e90_half_width(test.target, test.friction, level)
        e90_source = "test set itself (no validation set given: optimistic)"
    lower, upper = metrics.e90_interval(test.friction, half_width)
    e90 = metrics.score(test.target, test.friction, lower, upper, level)

    # Coverage with the sigma the network predicts, before the model's sigma scale.
    unscaled = metrics.coverage_with_scale(test.target, test.friction, test.sigma / contract.sigma_scale, 1.0, level)
    result = {
        "model": str(model_path),
        "self_test": "passed" if self_test else "skipped",  # skipped: the numbers are not known to hold here
        "data": str(data_csv),
        "frames": int(len(test.target)),
        "frames_refused": len(test.refused),  # by the frame checks; not in the scores
        "refused": test.refused[:20],
        "interval_level": level,
        "sigma_scale": contract.sigma_scale,
        "coverage_unscaled": unscaled,
        "mean_target_predictor_mae": float(np.mean(np.abs(test.target - test.target.mean()))),
        "e90_half_width": half_width,
        "e90_from": e90_source,
        "siwnet": siwnet.as_dict(),
        "e90": e90.as_dict(),
    }
    if test.tracks is not None:
        target = {name: values["target"] for name, values in test.tracks.items()}
        outputs = {name: {k: v for k, v in values.items() if k != "target"} for name, values in test.tracks.items()}
        result["tracks"] = track_scores(target, outputs, siwnet.mae, level)
    return result


def format_table(result: dict) -> str:
    level = int(round(result["interval_level"] * 100))
    rows = [("SIWNet", result["siwnet"]), (f"e{level} baseline", result["e90"])]
    header = f"{'method':<14} {'MAE':>7} {'RMSE':>7} {f'IS{level}':>7} {'CRPS':>7} {'cover':>7} {'width':>7}"
    lines = [
        f"{result['frames']} frames of {result['data']}"
        + ("; model self-test skipped" if result.get("self_test") == "skipped" else ""),
        header,
        "-" * len(header),
    ]
    if result.get("frames_refused"):
        lines[0] += (
            f"; {result['frames_refused']} more refused by the frame checks and not scored "
            f"(first: {result['refused'][0]})"
        )
    for name, s in rows:
        crps = f"{s['crps']:7.4f}" if s["crps"] is not None else f"{'-':>7}"
        lines.append(
            f"{name:<14} {s['mae']:7.4f} {s['rmse']:7.4f} {s['interval_score']:7.4f} {crps} "
            f"{s['coverage']:7.3f} {s['width']:7.4f}"
        )
    lines.append(
        f"{level}% coverage with the network's own sigma: {result['coverage_unscaled']:.3f}; "
        f"with the model's sigma scale {result['sigma_scale']:g}: {result['siwnet']['coverage']:.3f}"
    )
    lines.append(f"e{level} half width {result['e90_half_width']:.4f}, from the {result['e90_from']}")
    lines.append(f"MAE of always predicting the test mean: {result['mean_target_predictor_mae']:.4f}")
    if "tracks" in result:
        lines += format_tracks(result)
    return "\n".join(lines)
