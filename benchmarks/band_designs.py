"""Picture-quality band designs side by side, replayed from one pass of the model over each set.

    python benchmarks/band_designs.py MODEL CAMERA FIT/labels.csv TUNE1/labels.csv [TUNE2/labels.csv ...]

The model runs once over every version of every frame (the fitting set: clean and two draws per
degradation kind from the widest severities any design fits on; each tuning set: clean and the
robustness kinds at fixed severities), and each design (edges, fitting severities) is then
fitted and scored from those outputs as `siwnet picture-bands` and `siwnet robustness` would:
the same frame checks, the same split-conformal rank at the clean coverage, a frame in two bands
taking the larger scale. Give a model without bands (benchmarks/without_bands.py). Draws differ
from the commands' own, so the figures are near, not equal, to theirs; a design is then measured
by the commands on fresh seeds (`make demo-bands`).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from siwnet.export.picture_bands import MEASURE_OF, Span, band_spans
from siwnet.labelled import corruptions, metrics
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import read_labels
from siwnet.picture_quality import MAX_SCALE, PictureBand
from siwnet.runtime import frames, truncnorm
from siwnet.runtime.estimator import FrictionEstimator, UnusableFrameError
from siwnet.runtime.frame_checks import FrameChecks

LEVEL = 0.9
WIDEST = {"fog": (0.3, 0.8), "low-light": (0.15, 0.6), "blur": (1.5, 4.0)}
TUNING = (("fog", 0.4), ("fog", 0.6), ("low-light", 0.5), ("low-light", 0.3), ("blur", 3.0))
EDGES = {"range": (72.0, 80.0, 90.0), "brightest": (125.0, 135.0, 148.0), "sharpness": (0.27, 0.3)}
DESIGNS = {
    "bands of 2026-12-24 (fog 50-80%, low light x0.15-0.4)": (
        EDGES,
        {"fog": (0.5, 0.8), "low-light": (0.15, 0.4), "blur": (1.5, 4.0)},
    ),
    "fog 30-80%, low light x0.15-0.6": (EDGES, WIDEST),
    "the same, brightest to 160": ({**EDGES, "brightest": (125.0, 135.0, 148.0, 160.0)}, WIDEST),
    "the same, range to 100": ({**EDGES, "range": (72.0, 80.0, 90.0, 100.0)}, WIDEST),
    "fog 30-80%, low light x0.15-0.6, grainy 148-190 (bundled)": ({**EDGES, "grainy": (190.0,)}, WIDEST),
}


class Version:
    """One version of a frame: what it is, its scene measures (None: refused by the checks), and the
    model's target, friction and sigma."""

    def __init__(self, kind, severity, measures, target, friction, sigma):
        self.kind, self.severity, self.measures = kind, severity, measures
        self.target, self.friction, self.sigma = target, float(friction), float(sigma)


def run_set(estimator: FrictionEstimator, path: str, draws) -> list[Version]:
    """Every frame of the set, clean and as `draws(number)` changes it, through the checks and the model."""
    checks = FrameChecks(estimator.calibration)
    out = []
    for number, labelled in enumerate(read_labels(path).frames):
        data = frames.read_frame_bytes(labelled.image)
        frame = estimator.decode(data)
        try:
            versions = [("clean", 0.0, frame, checks.check(frame, data))]
        except UnusableFrameError:
            continue
        for kind, severity, rng in draws(number):
            changed = corruptions.corrupt(frame, Corruption(kind, severity), rng)
            try:
                versions.append((kind, severity, changed, checks.check(changed)))
            except UnusableFrameError:
                versions.append((kind, severity, changed, None))
        estimates = estimator.estimate_bevs(np.stack([estimator.warp(v[2]).copy() for v in versions]))
        for (kind, severity, _, measures), f, s in zip(versions, estimates.friction, estimates.sigma):
            out.append(Version(kind, severity, measures, labelled.friction, f, s))
    return out


def fitting_draws(number: int):
    for index, kind in enumerate(list(WIDEST) * 2):
        rng = np.random.default_rng([131, number, index])
        low, high = WIDEST[kind]
        severity = (
            math.exp(rng.uniform(math.log(low), math.log(high))) if kind == "low-light" else rng.uniform(low, high)
        )
        yield kind, float(severity), rng


def tuning_draws(number: int):
    for index, (kind, severity) in enumerate(TUNING):
        yield kind, severity, np.random.default_rng([number, index])


def arrays(versions: list[Version]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.array([getattr(v, name) for v in versions]) for name in ("target", "friction", "sigma"))


def fit_design(versions: list[Version], edges, severities) -> tuple[list[PictureBand], float]:
    kept = [v for v in versions if v.measures is not None]
    fitting = [v for v in kept if v.kind == "clean" or severities[v.kind][0] <= v.severity <= severities[v.kind][1]]
    clean = [v for v in kept if v.kind == "clean"]
    clean_coverage = float(np.mean(metrics.covering_scales(*arrays(clean), LEVEL) <= 1.0))
    coverage = max(LEVEL, min(clean_coverage, len(clean) / (len(clean) + 1)))
    bands = []
    for span in band_spans(edges):
        band = _band(span)
        members = [v for v in fitting if band.holds(v.measures)]
        scales = np.sort(metrics.covering_scales(*arrays(members), LEVEL, high=MAX_SCALE))
        rank = metrics.conformal_rank(len(scales), coverage)
        scale = float(scales[rank - 1])
        bands.append(_band(span, max(1.0, scale) if math.isfinite(scale) else None, len(scales)))
    return bands, clean_coverage


def _band(span: Span, scale: float | None = None, count: int = 0) -> PictureBand:
    measure, above, below, when = span
    return PictureBand(measure, above, below, scale, count, 0, when)


def score(versions: list[Version], bands: list[PictureBand]) -> dict[tuple[str, float], tuple[float, int]]:
    """Per kind and severity: coverage of the versions still `ok` and how many were refused; and the
    clean interval score's change under the bands (key ("clean IS90", 0))."""
    result = {}
    clean_scores = []
    for key in sorted({(v.kind, v.severity) for v in versions}):
        group = [v for v in versions if (v.kind, v.severity) == key]
        covered, refused = [], 0
        for v in group:
            inside = [b for b in bands if v.measures is not None and b.holds(v.measures)]
            if v.measures is None or any(b.scale is None for b in inside):
                refused += 1
                continue
            scale = max([b.scale for b in inside if b.scale is not None], default=1.0)
            lower, upper = truncnorm.hdi(np.array(v.friction), np.array(v.sigma * scale), LEVEL)
            covered.append(lower <= v.target <= upper)
            if key[0] == "clean":
                plain = truncnorm.hdi(np.array(v.friction), np.array(v.sigma), LEVEL)
                clean_scores.append(
                    (truncnorm.interval_score(v.target, lower, upper), truncnorm.interval_score(v.target, *plain))
                )
        result[key] = (float(np.mean(covered)) if covered else math.nan, refused)
    widened, plain = np.sum(clean_scores, axis=0)
    result[("clean IS90", 0.0)] = (float(widened / plain - 1.0), 0)
    return result


def explain(fitting: list[Version], tuning: list[list[Version]], bands: list[PictureBand]) -> None:
    """Where the first design misses dim frames, and what tells them from clear ones."""
    for kind, severity in (("low-light", 0.3), ("low-light", 0.5)):
        kept = [v for vs in tuning for v in vs if (v.kind, v.severity) == (kind, severity) and v.measures]
        outside = [v for v in kept if not any(b.holds(v.measures) for b in bands)]
        covered = [truncnorm.hdi(np.array(v.friction), np.array(v.sigma), LEVEL) for v in outside]
        share = np.mean([lo <= v.target <= hi for v, (lo, hi) in zip(outside, covered)])
        brightest = np.percentile([v.measures["brightest"] for v in outside], [5, 95])
        print(
            f"- {kind} {severity:g}: {len(outside)} of {len(kept)} kept versions in no band, covered {share:.2f}, "
            f"brightest p5-p95 {brightest[0]:.0f}-{brightest[1]:.0f}"
        )
    clean = [v.measures for v in fitting if v.kind == "clean" and v.measures]
    print(
        "- clear fitting frames' brightest p1 / p5: "
        + " / ".join(f"{q:.0f}" for q in np.percentile([m["brightest"] for m in clean], [1, 5]))
    )
    for kind in ("clean", "low-light"):
        scenes = [v.measures for v in fitting if v.kind == kind and v.measures]
        grain = [m["sharpness"] for m in scenes if 148.0 <= m["brightest"] < 190.0]
        spread = "-".join(f"{q:.2f}" for q in np.percentile(grain, [5, 95]))
        print(f"- {kind} fitting versions of brightest 148-190: sharpness p5-p95 {spread} ({len(grain)})")


def main(argv: list[str]) -> None:
    model, camera, fitting_set, *tuning_sets = argv
    estimator = FrictionEstimator(model, camera, decode="full")
    assert not estimator.picture_bands, "give the model without its bands (benchmarks/without_bands.py)"
    fitting = run_set(estimator, fitting_set, fitting_draws)
    tuning = [run_set(estimator, path, tuning_draws) for path in tuning_sets]
    columns = [("clean", 0.0), *TUNING]
    print(
        "| design | bands | "
        + " | ".join(k if k == "clean" else f"{k} {s:g}" for k, s in columns)
        + " | clean IS90 change |"
    )
    print("|" + "---|" * (3 + len(columns)))
    for name, (edges, severities) in DESIGNS.items():
        assert set(edges) <= set(MEASURE_OF)
        bands, _ = fit_design(fitting, edges, severities)
        shown = ", ".join(f"{b.name} {'refused' if b.scale is None else f'x{b.scale:.2f}'}" for b in bands)
        scores = [score(versions, bands) for versions in tuning]
        cells = [" / ".join(f"{s[key][0]:.3f}" for s in scores) for key in columns]
        change = " / ".join(f"{s[('clean IS90', 0.0)][0]:+.1%}" for s in scores)
        print(f"| {name} | {shown} | " + " | ".join(cells) + f" | {change} |")
    print()
    edges, severities = next(iter(DESIGNS.values()))
    explain(fitting, tuning, fit_design(fitting, edges, severities)[0])


if __name__ == "__main__":
    main(sys.argv[1:])
