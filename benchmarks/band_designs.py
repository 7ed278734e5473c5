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

from siwnet.export.picture_bands import band_spans, fit_band, fitting_coverage
from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import read_labels
from siwnet.picture_quality import PictureBand, band_of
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


def triples(versions: list[Version]) -> list[tuple[float, float, float]]:
    return [(v.target, v.friction, v.sigma) for v in versions]


def fit_design(versions: list[Version], edges, severities) -> list[PictureBand]:
    """The design's bands, fitted as `siwnet picture-bands` fits them (siwnet.export.picture_bands)."""
    kept = [v for v in versions if v.measures is not None]
    fitting = [v for v in kept if v.kind == "clean" or severities[v.kind][0] <= v.severity <= severities[v.kind][1]]
    coverage = fitting_coverage(triples([v for v in kept if v.kind == "clean"]), LEVEL)[1]
    return [
        fit_band(span, triples([v for v in fitting if span.holds(v.measures)]), LEVEL, coverage)
        for span in band_spans(edges)
    ]


def score(versions: list[Version], bands: list[PictureBand]) -> dict[tuple[str, float], tuple[float, int]]:
    """Per kind and severity: coverage of the versions still `ok` and how many were refused; and the
    clean interval score's change under the bands (key ("clean IS90", 0))."""
    result = {}
    clean_scores = []
    for key in sorted({(v.kind, v.severity) for v in versions}):
        covered, refused = [], 0
        for v in (v for v in versions if (v.kind, v.severity) == key):
            band = None if v.measures is None else band_of(tuple(bands), v.measures)
            if v.measures is None or (band is not None and band.scale is None):
                refused += 1
                continue
            scale = 1.0 if band is None else band.scale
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
        bands = fit_design(fitting, edges, severities)
        shown = ", ".join(f"{b.name} {'refused' if b.scale is None else f'x{b.scale:.2f}'}" for b in bands)
        scores = [score(versions, bands) for versions in tuning]
        cells = [" / ".join(f"{s[key][0]:.3f}" for s in scores) for key in columns]
        change = " / ".join(f"{s[('clean IS90', 0.0)][0]:+.1%}" for s in scores)
        print(f"| {name} | {shown} | " + " | ".join(cells) + f" | {change} |")
    print()
    edges, severities = next(iter(DESIGNS.values()))
    explain(fitting, tuning, fit_design(fitting, edges, severities))


if __name__ == "__main__":
    main(sys.argv[1:])
