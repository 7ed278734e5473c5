"""Fitting a model's picture-quality bands (siwnet.picture_quality) on a labelled set of camera frames.

Each frame of the fitting set is run clean and once degraded by each kind of DEGRADATIONS,
its severity drawn uniformly (low light: log-uniformly) from the kind's range with a
generator seeded by (seed, frame, kind), on the full frame before the warp as a camera
degrades it (siwnet.labelled.corruptions). Each measure's bands run between edges: from the
frame checks' refusal limit to the first edge, and so on; the grainy bands, of brightest where
the sharpness is above GRAINY_SHARPNESS, from the last brightest edge on. Every version the frame checks
accept and whose scene measure lies in a band is one of that band's fitting frames. A band's scale
is the split-conformal rank ceil((n + 1) * coverage) of its frames' smallest covering scales
(siwnet.labelled.metrics), relative to the sigma the model already gives (its graph's own
conformal scale included); never below 1, so a band only widens. The coverage is the share of
the fitting set's clean frames the model's own interval covers, where that is above the level:
a degraded frame is then covered as often as a clear one (the graph's conformal scale, fitted on
a small set at a conservative rank, usually covers clear frames more than the level asks). A
band whose rank falls on a frame no scale up to MAX_SCALE covers becomes a refusal.

The versions of one frame are not independent of each other, so the set should hold many
scenes (one frame per drive) rather than many frames of a few.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import onnx

from siwnet.export import ExportError
from siwnet.labelled import corruptions, metrics
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import Labels
from siwnet.picture_quality import HIGHEST, MAX_SCALE, PICTURE_BANDS_KEY, PictureBand, bands_metadata
from siwnet.regular_files import replacing
from siwnet.runtime import frames
from siwnet.runtime.estimator import FrictionEstimator, UnusableFrameError
from siwnet.runtime.frame_checks import MIN_SCENE_BRIGHTEST, MIN_SCENE_RANGE, FrameChecks

# Kind -> (low, high) severity drawn per frame: the degradations the bands answer for.
DEGRADATIONS: dict[str, tuple[float, float]] = {"fog": (0.3, 0.8), "low-light": (0.15, 0.6), "blur": (1.5, 4.0)}
# Where each family's bands end, 8-bit luma (sharpness: its ratio; benchmarks/README.md,
# Picture-quality bands): the last edge below nearly every clear frame (range from 85, brightest
# from 157, sharpness from 0.32 on synthetic frames). "grainy": bands of brightest for frames
# whose sharpness is above GRAINY_SHARPNESS, which no clear frame reaches (0.54 at most; the
# gain noise of a dim frame: 0.56-0.79), so they may reach up among clear frames' brightest.
DEFAULT_EDGES = {
    "range": (72.0, 80.0, 90.0),
    "brightest": (125.0, 135.0, 148.0),
    "sharpness": (0.27, 0.3),
    "grainy": (190.0,),
}
GRAINY_SHARPNESS = 0.55
# Where the frame checks refuse: the lowest band starts there (sharpness is never refused by them;
# the grainy bands start where the brightest bands end, or there without them).
REFUSAL_LIMITS = {"range": MIN_SCENE_RANGE, "brightest": MIN_SCENE_BRIGHTEST, "sharpness": 0.0}
# Family -> the measure its bands limit, and the second span a frame must also lie in.
FAMILIES: dict[str, tuple[str, tuple[str, float, float] | None]] = {
    "range": ("range", None),
    "brightest": ("brightest", None),
    "sharpness": ("sharpness", None),
    "grainy": ("brightest", ("sharpness", GRAINY_SHARPNESS, HIGHEST["sharpness"])),
}


@dataclass
class BandFit:
    """What fitting found: the bands, and per band the covering scales of its frames."""

    bands: tuple[PictureBand, ...]
    frames: int  # fitting-set frames the checks accepted clean
    refused_clean: int
    versions: dict[str, int] = field(default_factory=dict)  # kind -> versions the checks accepted
    refused_versions: dict[str, int] = field(default_factory=dict)  # kind -> versions the checks refused
    clean_coverage: float = 0.0  # of the clean versions, by the model's own interval
    coverage: float = 0.0  # what each band's scale is fitted to: the level, or the clean coverage where higher


def _severity(kind: str, rng: np.random.Generator) -> float:
    low, high = DEGRADATIONS[kind]
    if kind == "low-light":  # a gain: equal steps in its logarithm
        return float(math.exp(rng.uniform(math.log(low), math.log(high))))
    return float(rng.uniform(low, high))


def fit(
    estimator: FrictionEstimator,
    labels: Labels,
    edges: dict[str, tuple[float, ...]] | None = None,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> BandFit:
    """The bands for this model (its own bands, if any, are not used while fitting)."""
    spans = band_spans(DEFAULT_EDGES if edges is None else edges)
    if estimator.calibration is None or estimator.baked is not None:
        raise ExportError("picture bands are fitted on camera frames: give the frames' camera file and a plain model")
    level = estimator.contract.interval_level
    checks = FrameChecks(estimator.calibration)  # every scene measure, whichever bands the model has now
    members: list[list[tuple[float, float, float]]] = [[] for _ in spans]  # (target, friction, sigma)
    clear: list[tuple[float, float, float]] = []  # the clean versions, whose coverage the bands match
    result = BandFit((), 0, 0, {k: 0 for k in DEGRADATIONS}, {k: 0 for k in DEGRADATIONS})
    for number, labelled in enumerate(labels.frames):
        try:
            data = frames.read_frame_bytes(labelled.image)
            frame = estimator.decode(data)
            measures = checks.check(frame, data)
        except UnusableFrameError:
            result.refused_clean += 1
            continue
        except (frames.FrameError, ValueError) as error:  # as in `siwnet eval`: an error for the whole fit
            raise frames.FrameError(f"{labels.path} line {labelled.line}: {labelled.image}: {error}") from None
        result.frames += 1
        versions, bevs = [measures], [estimator.warp(frame).copy()]
        for index, kind in enumerate(DEGRADATIONS):
            rng = np.random.default_rng([seed, number, index])
            changed = corruptions.corrupt(frame, Corruption(kind, _severity(kind, rng)), rng)
            try:
                versions.append(checks.check(changed))
            except UnusableFrameError:
                result.refused_versions[kind] += 1
                continue
            result.versions[kind] += 1
            bevs.append(estimator.warp(changed).copy())
        estimates = estimator.estimate_bevs(np.stack(bevs))
        clear.append((labelled.friction, float(estimates.friction[0]), float(estimates.sigma[0])))
        for row, scene in enumerate(versions):
            assert scene is not None  # camera frames always have scene measures
            for index, span in enumerate(spans):
                if span.holds(scene):
                    members[index].append(
                        (labelled.friction, float(estimates.friction[row]), float(estimates.sigma[row]))
                    )
        if progress is not None:
            progress(number + 1, len(labels.frames))
    result.clean_coverage, result.coverage = fitting_coverage(clear, level)
    result.bands = tuple(fit_band(span, found, level, result.coverage) for span, found in zip(spans, members))
    return result


def fitting_coverage(clear: list[tuple[float, float, float]], level: float) -> tuple[float, float]:
    """(the share of the clean (target, friction, sigma) versions the model's interval covers, the
    coverage every band is fitted to: that share where above the level, at most n / (n + 1), since a
    set where every clear frame is covered asks for no rank past its size)."""
    if not clear:
        return 0.0, level
    target, friction, sigma = (np.array(column) for column in zip(*clear))
    covered = float(np.mean(metrics.covering_scales(target, friction, sigma, level) <= 1.0))
    return covered, max(level, min(covered, len(clear) / (len(clear) + 1)))


def first_edge(family: str, edges: dict[str, tuple[float, ...]]) -> tuple[float, str]:
    """Where a family's lowest band starts, and what that level is: the frame checks' refusal limit,
    or for the grainy bands the last brightest edge."""
    if family == "grainy" and edges.get("brightest"):
        return edges["brightest"][-1], "the last brightest edge"
    return REFUSAL_LIMITS[FAMILIES[family][0]], "the frame checks' limit"


def band_spans(edges: dict[str, tuple[float, ...]]) -> list[PictureBand]:
    """The bands to fit, from each family's first edge up through its edges: not fitted yet (no
    scale, no frames)."""
    spans = []
    for family, ends in edges.items():
        (measure, when), (start, where) = FAMILIES[family], first_edge(family, edges)
        if list(ends) != sorted(set(ends)) or not ends or ends[0] <= start or ends[-1] > HIGHEST[measure]:
            raise ExportError(
                f"band edges of {family} {', '.join(f'{e:g}' for e in ends)}: expected rising levels "
                f"above {where} {start:g} and at most {HIGHEST[measure]:g}"
            )
        for above, below in zip((start, *ends[:-1]), ends):
            spans.append(PictureBand(measure, float(above), float(below), None, 0, 0, when))
    return spans


def fit_band(
    span: PictureBand, members: list[tuple[float, float, float]], level: float, coverage: float
) -> PictureBand:
    """The band: the smallest scale that gives the `level` HDI of its frames `coverage`, split-conformally."""
    needed = metrics.conformal_set_size(coverage)
    if len(members) < needed:
        raise ExportError(
            f"only {len(members)} fitting frames fell in the band of {span.name}, too few for "
            f"a {coverage:.3g} conformal scale (at least {needed}): use a larger fitting set or other band edges"
        )
    target, friction, sigma = (np.array(column) for column in zip(*members))
    scales = np.sort(metrics.covering_scales(target, friction, sigma, level, high=MAX_SCALE))
    rank = metrics.conformal_rank(len(scales), coverage)
    scale = float(scales[rank - 1])
    if not math.isfinite(scale):
        return replace(span, scale=None, frames=len(scales), rank=0)
    return replace(span, scale=max(1.0, math.ceil(scale * 1e4) / 1e4), frames=len(scales), rank=rank)


def write_bands(model_path: str | os.PathLike, bands: tuple[PictureBand, ...], level: float, output: str | os.PathLike):
    """A copy of the model with the bands in its metadata (any earlier bands replaced; no bands: none
    left); atomic write."""
    model = onnx.load(str(model_path))
    for prop in list(model.metadata_props):
        if prop.key == PICTURE_BANDS_KEY:
            model.metadata_props.remove(prop)
    if bands:
        model.metadata_props.add(key=PICTURE_BANDS_KEY, value=bands_metadata(bands, level))
    path = Path(output)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as file:
        file.write(model.SerializeToString())
