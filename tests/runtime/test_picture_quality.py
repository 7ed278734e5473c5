"""Picture-quality bands: read from a model's metadata, chosen by a frame's scene measures, and the
interval recomputed from the widened sigma (siwnet.picture_quality, Estimates.with_sigma_scaled)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from siwnet.model_contract import ModelContractError
from siwnet.picture_quality import (
    PICTURE_BANDS_KEY,
    PictureBand,
    band_of,
    bands_metadata,
    needs_full_resolution,
    read_bands,
)
from siwnet.runtime import truncnorm
from siwnet.runtime.estimate import Estimates

HAZY = PictureBand("range", 80.0, 100.0, 2.5, 120, 109)
DIM = PictureBand("brightest", 135.0, 160.0, 4.0, 80, 73)


def metadata(bands, level=0.9):
    return {PICTURE_BANDS_KEY: bands_metadata(tuple(bands), level)}


def test_bands_read_back_as_written():
    assert read_bands(metadata([HAZY, DIM]), 0.9) == (HAZY, DIM)
    assert read_bands({}, 0.9) == ()


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"measure": "smoke"}, "unknown measure"),
        ({"scale": 0.5}, "scale 0.5"),
        ({"scale": float("nan")}, "scale nan"),
        ({"scale": 1e9}, "scale"),
        ({"above": -3}, "[-3.0, 100.0)"),
        ({"below": 900}, "[80.0, 900.0)"),
        ({"above": 120}, "[120.0, 100.0)"),
        ({"below": float("nan")}, "[80.0, nan)"),
        ({"rank": 500}, "rank 500 of 120"),
    ],
)
def test_malformed_bands_are_refused_in_one_line(change, words):
    entry = {**HAZY.as_dict(), **change}
    text = json.dumps({"level": 0.9, "bands": [entry]})
    with pytest.raises(ModelContractError) as caught:
        read_bands({PICTURE_BANDS_KEY: text}, 0.9, "m.onnx")
    assert words in str(caught.value) and "\n" not in str(caught.value)
    assert str(caught.value).startswith("m.onnx: metadata siwnet.picture_bands")


def test_bands_of_another_level_or_named_twice_or_not_json_are_refused():
    with pytest.raises(ModelContractError, match="fitted for level 0.8"):
        read_bands(metadata([HAZY], level=0.8), 0.9)
    with pytest.raises(ModelContractError, match="overlapping bands of range"):
        read_bands(metadata([HAZY, PictureBand("range", 64.0, 90.0, 3.0, 50, 46)]), 0.9)
    assert len(read_bands(metadata([HAZY, PictureBand("range", 64.0, 80.0, None, 50, 0)]), 0.9)) == 2
    with pytest.raises(ModelContractError, match="malformed"):
        read_bands({PICTURE_BANDS_KEY: "{not json"}, 0.9)
    with pytest.raises(ModelContractError, match="malformed"):
        read_bands({PICTURE_BANDS_KEY: '{"level": 0.9, "bands": [{"name": "hazy"}]}'}, 0.9)


def test_a_frame_takes_a_refusal_first_then_the_largest_scale():
    refused = PictureBand("brightest", 135.0, 160.0, None, 80, 0)
    clear = {"range": 150.0, "brightest": 220.0}
    hazy = {"range": 80.0, "brightest": 220.0}  # the lower end is in the band, the upper one not
    both = {"range": 80.0, "brightest": 140.0}
    assert band_of((HAZY, DIM), clear) is None
    assert band_of((HAZY,), {"range": 100.0, "brightest": 220.0}) is None
    assert band_of((HAZY, DIM), hazy) == HAZY
    assert band_of((HAZY, DIM), both) == DIM  # 4.0 > 2.5
    assert band_of((HAZY, refused), both) == refused
    assert band_of((HAZY, refused), hazy) == HAZY
    assert band_of((), both) is None
    assert "too dim" in refused.refusal


def estimates(rng, n=6, tracks=True):
    friction = rng.uniform(0.02, 0.98, n).astype(np.float32)
    sigma = rng.uniform(0.03, 0.3, n).astype(np.float32)
    lower, upper = (v.astype(np.float32) for v in truncnorm.hdi(friction.astype(np.float64), sigma, 0.9))
    grip = 0.09 + friction * 0.73
    inner = Estimates(friction, sigma, lower, upper, grip) if tracks else None
    return Estimates(friction, sigma, lower, upper, grip, {"left": inner, "right": inner} if tracks else None)


def test_scaled_rows_get_the_hdi_of_the_wider_sigma_and_the_others_stay_bit_for_bit():
    rng = np.random.default_rng(3)
    before = estimates(rng)
    scales = np.array([1.0, 2.5, 1.0, 4.0, 1.0, 1.7])
    after = before.with_sigma_scaled(scales, 0.9)
    kept = scales == 1.0
    for name in ("friction", "grip"):
        assert np.array_equal(getattr(after, name), getattr(before, name))
    for name in ("sigma", "lower", "upper"):
        assert np.array_equal(getattr(after, name)[kept], getattr(before, name)[kept])
    sigma = before.sigma.astype(np.float64) * scales
    lower, upper = truncnorm.hdi(before.friction.astype(np.float64), sigma, 0.9)
    assert np.allclose(after.sigma[~kept], sigma[~kept], rtol=1e-6)
    assert np.allclose(after.lower[~kept], lower[~kept], atol=1e-6)
    assert np.allclose(after.upper[~kept], upper[~kept], atol=1e-6)
    # Wider on every scaled row, and still holding the friction.
    width_before, width_after = before.upper - before.lower, after.upper - after.lower
    assert np.all(width_after[~kept] > width_before[~kept])
    assert np.all((after.lower <= after.friction) & (after.friction <= after.upper))
    for track in after.tracks.values():
        assert np.array_equal(track.sigma, after.sigma) and np.array_equal(track.upper, after.upper)
    assert all(after[i].valid for i in range(len(after)))


def test_all_scales_one_is_the_same_object():
    before = estimates(np.random.default_rng(4), tracks=False)
    assert before.with_sigma_scaled(np.ones(len(before)), 0.9) is before


def test_sharpness_bands_are_ratios_and_need_full_resolution_frames():
    blurred = PictureBand("sharpness", 0.0, 0.3, 1.6, 90, 82)
    assert read_bands(metadata([HAZY, blurred]), 0.9) == (HAZY, blurred)
    assert needs_full_resolution((HAZY, blurred)) and not needs_full_resolution((HAZY, DIM))
    with pytest.raises(ModelContractError, match=r"\[0.0, 12.0\): expected 0 <= above < below <= 10"):
        read_bands(metadata([PictureBand("sharpness", 0.0, 12.0, 1.6, 90, 82)]), 0.9)
    clear = {"range": 150.0, "brightest": 220.0, "sharpness": 0.42}
    assert band_of((HAZY, blurred), clear) is None
    assert band_of((HAZY, blurred), {**clear, "sharpness": 0.25}) == blurred
    assert band_of((blurred,), {**clear, "sharpness": float("nan")}) is None  # the estimator refuses that case
    assert "too blurred" in PictureBand("sharpness", 0.0, 0.3, None, 90, 0).refusal


GRAINY = PictureBand("brightest", 148.0, 190.0, 3.1, 220, 201, ("sharpness", 0.55, 10.0))


def test_a_band_with_a_second_span_holds_only_frames_in_both():
    assert read_bands(metadata([DIM, GRAINY]), 0.9) == (DIM, GRAINY)
    assert GRAINY.name == "brightest 148-190 where sharpness 0.55-10"
    assert needs_full_resolution((GRAINY,))  # it reads sharpness, though its own measure is brightest
    dim_clear = {"range": 120.0, "brightest": 170.0, "sharpness": 0.47}
    assert band_of((DIM, GRAINY), dim_clear) is None
    assert band_of((DIM, GRAINY), {**dim_clear, "sharpness": 0.62}) == GRAINY
    assert band_of((DIM, GRAINY), {**dim_clear, "brightest": 195.0, "sharpness": 0.62}) is None
    assert band_of((GRAINY,), {**dim_clear, "sharpness": float("nan")}) is None
    # Bands of one measure overlap only among those of the same second span.
    assert len(read_bands(metadata([PictureBand("brightest", 135.0, 160.0, 4.0, 80, 73), GRAINY]), 0.9)) == 2
    grainier = PictureBand("brightest", 170.0, 200.0, 2.0, 90, 82, GRAINY.when)
    with pytest.raises(ModelContractError, match="overlapping bands of brightest"):
        read_bands(metadata([GRAINY, grainier]), 0.9)


@pytest.mark.parametrize(
    ("when", "words"),
    [
        ({"measure": "brightest", "above": 0, "below": 10}, "limited by brightest again"),
        ({"measure": "smoke", "above": 0, "below": 1}, "unknown measure"),
        ({"measure": "sharpness", "above": 0.6, "below": 0.5}, "[0.6, 0.5)"),
        ("sharpness", "malformed"),
    ],
)
def test_a_malformed_second_span_is_refused_in_one_line(when, words):
    text = json.dumps({"level": 0.9, "bands": [{**GRAINY.as_dict(), "when": when}]})
    with pytest.raises(ModelContractError) as caught:
        read_bands({PICTURE_BANDS_KEY: text}, 0.9, "m.onnx")
    assert words in str(caught.value) and "\n" not in str(caught.value)
