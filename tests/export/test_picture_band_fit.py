"""A picture-quality band's scale from its fitting frames (siwnet.export.picture_bands): the
split-conformal rank at the coverage the clear frames get, never under the level."""

from __future__ import annotations

import math

import numpy as np
import pytest

from siwnet.labelled import metrics
from siwnet.picture_quality import PictureBand

pytest.importorskip("onnx")

from siwnet.export.picture_bands import GRAINY_SHARPNESS, band_spans, fit_band
from siwnet.runtime.frame_checks import MIN_SCENE_BRIGHTEST

RANGE_80_90 = PictureBand("range", 80.0, 90.0, None, 0, 0)  # a band to fit


def members(n: int, seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    friction = rng.uniform(0.1, 0.9, n)
    sigma = rng.uniform(0.03, 0.1, n)
    target = np.clip(friction + rng.normal(0, 1.5, n) * sigma, 0.0, 1.0)  # errors wider than sigma says
    return list(zip(target.tolist(), friction.tolist(), sigma.tolist()))


def test_the_scale_is_the_conformal_rank_at_the_coverage_asked_for():
    found = members(300, 3)
    target, friction, sigma = (np.array(c) for c in zip(*found))
    scales = np.sort(metrics.covering_scales(target, friction, sigma, 0.9, high=1000.0))
    at_level = fit_band(RANGE_80_90, found, 0.9, 0.9)
    at_clear = fit_band(RANGE_80_90, found, 0.9, 0.93)  # clear frames covered 93% of the time
    assert at_level.rank == math.ceil(301 * 0.9) == 271 and at_clear.rank == math.ceil(301 * 0.93) == 280
    for band in (at_level, at_clear):
        assert band.scale == max(1.0, math.ceil(scales[band.rank - 1] * 1e4) / 1e4) and band.frames == 300
    assert at_clear.scale > at_level.scale > 1.0
    # On fresh frames of the same kind, each scale covers about as often as it was fitted to.
    fresh = members(20000, 4)
    target, friction, sigma = (np.array(c) for c in zip(*fresh))
    covering = metrics.covering_scales(target, friction, sigma, 0.9, high=1000.0)
    assert abs(np.mean(covering <= at_level.scale) - 0.9) < 0.03
    assert abs(np.mean(covering <= at_clear.scale) - 0.93) < 0.03


def test_grainy_bands_start_where_the_brightest_bands_end_and_read_sharpness():
    grainy = ("sharpness", GRAINY_SHARPNESS, 10.0)
    spans = [
        (b.measure, b.above, b.below, b.when)
        for b in band_spans({"brightest": (125.0, 148.0), "grainy": (170.0, 190.0)})
    ]
    assert spans == [
        ("brightest", MIN_SCENE_BRIGHTEST, 125.0, None),
        ("brightest", 125.0, 148.0, None),
        ("brightest", 148.0, 170.0, grainy),
        ("brightest", 170.0, 190.0, grainy),
    ]
    (only,) = band_spans({"grainy": (190.0,)})
    assert (only.measure, only.above, only.below, only.when) == ("brightest", MIN_SCENE_BRIGHTEST, 190.0, grainy)
