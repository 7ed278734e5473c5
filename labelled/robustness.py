"""The corruption benchmark of `siwnet robustness`: how far the friction moves when only the camera changes.

Every labelled frame is decoded in full, checked and run as it is (the clean answer), then
changed by each corruption kind at each severity (siwnet.labelled.corruptions) on the full
frame, before the warp, and run through the same frame checks, warp and model as the
deployed FrictionEstimator. Per kind and severity: p50 and p99 of |friction change| against
the clean answer of the same frame, MAE, mean interval score, coverage and median sigma
ratio of the rows still `ok`, and the frames the checks refused. A frame the checks refuse
clean is left out of every row (counted in `clean_refused`).

Deterministic for a seed: each frame's draws for each corruption come from a generator
seeded with (seed, frame number, kind, severity), whichever kinds are chosen.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import Labels
from siwnet.runtime import frames, truncnorm
from siwnet.runtime.estimator import FrictionEstimator, UnusableFrameError

CLEAN = Corruption("clean", 0.0)


@dataclass
class Row:
    """The scores of one kind at one severity over the frames."""

    kind: str
    severity: float
    benign: bool
    frames: int  # rows still `ok`
    refused: int  # by the frame checks
    change_p50: float | None  # |friction - clean friction|
    change_p99: float | None
    mae: float | None
    interval_score: float | None
    coverage: float | None
    sigma_ratio: float | None  # median sigma / clean sigma of the same frame

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class Result:
    model: str
    data: str
    seed: int
    frames: int  # frames scored clean
    clean_refused: int
    clean: Row
    rows: list[Row] = field(default_factory=list)
    refusals: dict[str, str] = field(default_factory=dict)  # first reason per corruption label

    def as_dict(self) -> dict[str, object]:
        return {
            "model": self.model,
            "data": self.data,
            "seed": self.seed,
            "frames": self.frames,
            "clean_refused": self.clean_refused,
            "clean": self.clean.as_dict(),
            "rows": [row.as_dict() for row in self.rows],
            "refusals": self.refusals,
        }


@dataclass
class _Outputs:
    friction: list[float] = field(default_factory=list)
    sigma: list[float] = field(default_factory=list)
    lower: list[float] = field(default_factory=list)
    upper: list[float] = field(default_factory=list)
    target: list[float] = field(default_factory=list)
    frame: list[int] = field(default_factory=list)  # index into the clean outputs
    refused: int = 0


def corruption_list(kinds: dict[str, tuple[float, ...]]) -> list[Corruption]:
    return [Corruption(kind, float(s)) for kind, levels in kinds.items() for s in levels]


def _rng(seed: int, frame: int, corruption: Corruption) -> np.random.Generator:
    kind = list(corruptions.SEVERITIES).index(corruption.kind)
    # The severity as an integer key (thousandths), so that every (kind, severity) draws its own numbers.
    return np.random.default_rng([seed, frame, kind, round(corruption.severity * 1000)])


def run(
    estimator: FrictionEstimator,
    labels: Labels,
    kinds: dict[str, tuple[float, ...]],
    seed: int = 0,
    limit: int | None = None,
    progress=None,
) -> Result:
    """The benchmark of one model on a labelled set (the first `limit` frames)."""
    chosen = corruption_list(kinds)
    if any(c.kind == "h264" for c in chosen) and not corruptions.h264_available():
        raise corruptions.CorruptionError("the h264 corruption needs PyAV with libx264: pip install 'siwnet[video]'")
    outputs = {c: _Outputs() for c in [CLEAN, *chosen]}
    refusals: dict[str, str] = {}
    clean_refused = 0
    labelled = labels.frames[:limit] if limit else labels.frames
    for number, labelled_frame in enumerate(labelled):
        try:
            data = frames.read_frame_bytes(labelled_frame.image)
            frame, scale = estimator.check_frame(estimator.decode(data), data)
            bevs, scales, kept = [estimator.warp(frame).copy()], [scale], [CLEAN]
        except UnusableFrameError:
            clean_refused += 1
            continue
        except (frames.FrameError, ValueError) as error:  # as in `siwnet eval`: an error for the whole run
            raise frames.FrameError(
                f"{labels.path} line {labelled_frame.line}: {labelled_frame.image}: {error}"
            ) from None
        for corruption in chosen:
            changed = corruptions.corrupt(frame, corruption, _rng(seed, number, corruption))
            try:
                _, scale = estimator.check_frame(changed)
            except UnusableFrameError as error:
                outputs[corruption].refused += 1
                refusals.setdefault(corruption.label, str(error))
                continue
            bevs.append(estimator.warp(changed).copy())
            scales.append(scale)
            kept.append(corruption)
        estimates = estimator.estimate_bevs(np.stack(bevs), picture_scales=scales)
        clean_index = len(outputs[CLEAN].friction)
        for index, corruption in enumerate(kept):
            out = outputs[corruption]
            out.friction.append(float(estimates.friction[index]))
            out.sigma.append(float(estimates.sigma[index]))
            out.lower.append(float(estimates.lower[index]))
            out.upper.append(float(estimates.upper[index]))
            out.target.append(labelled_frame.friction)
            out.frame.append(clean_index)
        if progress is not None:
            progress(number + 1, len(labelled))
    clean = outputs[CLEAN]
    if not clean.friction:
        raise frames.FrameError(f"{labels.path}: the frame checks refused every clean frame")
    level = estimator.contract.interval_level
    rows = [_row(c, outputs[c], clean, level) for c in chosen]
    return Result(
        str(estimator.model_path),
        str(labels.path),
        seed,
        len(clean.friction),
        clean_refused,
        _row(CLEAN, clean, clean, level),
        rows,
        refusals,
    )


def _row(corruption: Corruption, out: _Outputs, clean: _Outputs, level: float) -> Row:
    benign = corruption.kind != "clean" and corruptions.is_benign(corruption)
    if not out.friction:
        return Row(corruption.kind, corruption.severity, benign, 0, out.refused, None, None, None, None, None, None)
    index = np.asarray(out.frame)
    friction, sigma = np.asarray(out.friction), np.asarray(out.sigma)
    lower, upper, target = np.asarray(out.lower), np.asarray(out.upper), np.asarray(out.target)
    change = np.abs(friction - np.asarray(clean.friction)[index])
    ratio = sigma / np.maximum(np.asarray(clean.sigma)[index], 1e-6)
    return Row(
        corruption.kind,
        corruption.severity,
        benign,
        len(friction),
        out.refused,
        float(np.quantile(change, 0.5)),
        float(np.quantile(change, 0.99)),
        float(np.mean(np.abs(friction - target))),
        float(np.mean(truncnorm.interval_score(target, lower, upper, level))),
        float(np.mean((target >= lower) & (target <= upper))),
        float(np.median(ratio)),
    )


def _number(value: float | None, digits: int = 4) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def format_table(result: Result) -> str:
    """A Markdown table, one row per kind and severity, the clean row first."""
    lines = [
        f"{result.frames} frames of {result.data}, model {result.model}, seed {result.seed}"
        + (f"; {result.clean_refused} refused clean and left out" if result.clean_refused else ""),
        "",
        "| corruption | unit | ok | refused | p50 change | p99 change | MAE | IS90 | coverage | sigma ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in [result.clean, *result.rows]:
        unit = corruptions.UNITS.get(row.kind, "")
        name = "clean" if row.kind == "clean" else f"{row.kind} {row.severity:g}" + (" (benign)" if row.benign else "")
        lines.append(
            f"| {name} | {unit} | {row.frames} | {row.refused} | {_number(row.change_p50)} | "
            f"{_number(row.change_p99)} | {_number(row.mae)} | {_number(row.interval_score)} | "
            f"{_number(row.coverage, 3)} | {_number(row.sigma_ratio, 2)} |"
        )
    for label, reason in result.refusals.items():
        lines.append(f"first refusal, {label}: {reason}")
    return "\n".join(lines)
