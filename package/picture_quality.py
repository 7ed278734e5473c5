"""Picture-quality bands: a wider interval where the camera's picture is degraded, or a refusal.

Fog, low light and heavy blur move the friction further than the model's sigma says
(benchmarks/README.md, Robustness to the camera): the interval that covers 90% of clear
frames covers about half of fogged ones. A model may therefore carry bands (bins) of the
whole frame's scene measures (the frame checks' 1st ... 99th percentile luma of a 64 x 64
grid, siwnet.runtime.frame_checks.scene_measures) in its metadata (PICTURE_BANDS_KEY):

- "range", p99 - p1: low in fog or behind a misted lens (a hazy picture);
- "brightest", p99: low in low light or underexposure (a dim picture);
- "sharpness", the short-step over the long-step luma detail: low behind a blur (a soft focus,
  a smeared windshield, motion); high in sensor noise. It is measured on full-resolution
  frames only, so a model with bands that read it has its JPEG frames decoded at full scale
  (a reduced decode has lost the detail it reads);
- "brightest" of a grainy picture: a band may also ask for a second measure in a span (its
  `when`), e.g. brightest where the sharpness is above every clear frame's: a dim picture whose
  camera raised its gain, and so its noise, which the short-step detail sees (a band of
  brightest alone that high would widen the interval of clear frames as bright as well).

Each band is an interval [above, below) of one measure. A frame in a band gets the band's
sigma scale, on top of the graph's own conformal scale, and its interval is recomputed
from the scaled sigma (the same closed-form truncated-normal HDI). Each band's scale is
fitted split-conformally on degraded frames that fall in it (siwnet.export.picture_bands):
coverage then holds per band, on frames exchangeable with the band's fitting frames
(group-conditional, "Mondrian", conformal prediction). A band whose fitting frames no
scale covers at the level is a refusal instead: the picture cannot support an answer. A
frame in two bands takes the larger scale, a refusal before either. Frames outside every
band, BEV images and models without bands keep the graph's interval.

The frame checks refuse the worst pictures outright (frame_checks.py); the bands sit
between those limits and clear pictures.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass

from siwnet.model_contract import ModelContractError, _shown

PICTURE_BANDS_KEY = "siwnet.picture_bands"
MEASURES = ("range", "brightest", "sharpness")  # the scene measures a band may limit
HIGHEST = {"range": 255.0, "brightest": 255.0, "sharpness": 10.0}  # no band reaches past: luma levels; a ratio
MAX_SCALE = 1000.0  # beyond it the interval is [0, 1] to float precision: a refusal says so honestly
REFUSALS = {
    "range": "too hazy to read the road with a known interval: fog or a misted lens",
    "brightest": "too dim to read the road with a known interval: low light or underexposure",
    "sharpness": "too blurred to read the road with a known interval: a soft focus, a smeared windshield or motion",
}


@dataclass(frozen=True)
class PictureBand:
    """Frames whose `measure` lies in [above, below) get sigma times `scale` (None: refused)."""

    measure: str
    above: float  # 8-bit luma levels (sharpness: its ratio)
    below: float
    scale: float | None
    frames: int  # the fitting frames that fell in the band
    rank: int  # the scale is the rank-th smallest of their covering scales (0 for a refusal)
    when: tuple[str, float, float] | None = None  # (measure, above, below) a frame must also lie in

    @property
    def name(self) -> str:
        name = f"{self.measure} {self.above:g}-{self.below:g}"
        if self.when is None:
            return name
        measure, above, below = self.when
        return f"{name} where {measure} {above:g}-{below:g}"

    @property
    def refusal(self) -> str:
        return f"{REFUSALS[self.measure]}; the frame was not used"

    @property
    def reads(self) -> tuple[str, ...]:
        """The measures the band reads: its own, and its `when`'s."""
        return (self.measure,) if self.when is None else (self.measure, self.when[0])

    def holds(self, measures: dict[str, float]) -> bool:
        if not self.above <= measures.get(self.measure, math.nan) < self.below:  # not measured: not in it
            return False
        if self.when is None:
            return True
        measure, above, below = self.when
        return above <= measures.get(measure, math.nan) < below

    def as_dict(self) -> dict[str, object]:
        entry: dict[str, object] = {
            "measure": self.measure,
            "above": self.above,
            "below": self.below,
            "scale": self.scale,
            "frames": self.frames,
            "rank": self.rank,
        }
        if self.when is not None:
            measure, above, below = self.when
            entry["when"] = {"measure": measure, "above": above, "below": below}
        return entry


def bands_metadata(bands: tuple[PictureBand, ...], level: float) -> str:
    """The metadata value of PICTURE_BANDS_KEY."""
    return json.dumps({"level": level, "bands": [band.as_dict() for band in bands]}, sort_keys=True)


def read_bands(metadata: dict[str, str], level: float, model_name: str = "model") -> tuple[PictureBand, ...]:
    """The model's bands (empty without PICTURE_BANDS_KEY); ModelContractError, one line, when malformed."""
    text = metadata.get(PICTURE_BANDS_KEY)
    if text is None:
        return ()
    problem = f"{model_name}: metadata {PICTURE_BANDS_KEY} {_shown(text)!r}"
    try:
        value = json.loads(text)
        entries = value["bands"]
        fitted_level = float(value["level"])
        bands = tuple(_band(entry) for entry in entries)
    except (ValueError, TypeError, KeyError, AttributeError) as error:
        raise ModelContractError(f"{problem} is malformed ({error}); refit it with `siwnet picture-bands`") from None
    if not math.isclose(fitted_level, level):
        raise ModelContractError(f"{problem} was fitted for level {fitted_level:g}, the model's interval is {level:g}")
    for measure, when in {(band.measure, band.when) for band in bands}:
        spans = sorted((band.above, band.below) for band in bands if (band.measure, band.when) == (measure, when))
        if any(low < previous_high for (_, previous_high), (low, _) in itertools.pairwise(spans)):
            raise ModelContractError(f"{problem} has overlapping bands of {measure}")
    return bands


def _span(entry: dict[str, object]) -> tuple[str, float, float]:
    measure = entry["measure"]
    if measure not in MEASURES:
        raise ValueError(f"unknown measure {measure!r}")
    above, below = float(entry["above"]), float(entry["below"])  # type: ignore[arg-type]
    if not 0.0 <= above < below <= HIGHEST[measure]:  # also refuses nan
        raise ValueError(f"band of {measure} [{above}, {below}): expected 0 <= above < below <= {HIGHEST[measure]:g}")
    return str(measure), above, below


def _band(entry: dict[str, object]) -> PictureBand:
    measure, above, below = _span(entry)
    when = entry.get("when")
    if when is not None:
        when = _span(when)  # type: ignore[arg-type]
        if when[0] == measure:
            raise ValueError(f"band of {measure} limited by {measure} again")
    scale = entry["scale"]
    if scale is not None:
        scale = float(scale)  # type: ignore[arg-type]
        if not 1.0 <= scale <= MAX_SCALE:  # also refuses nan and inf
            raise ValueError(f"band of {measure} scale {scale}: expected 1 ... {MAX_SCALE:g}")
    frames, rank = int(entry["frames"]), int(entry["rank"])  # type: ignore[call-overload]
    if frames < 0 or not 0 <= rank <= frames:
        raise ValueError(f"band of {measure}: rank {rank} of {frames} frames")
    return PictureBand(measure, above, below, scale, frames, rank, when)


def needs_full_resolution(bands: tuple[PictureBand, ...]) -> bool:
    """Whether a frame's band can only be known from its full-resolution pixels (a band that reads sharpness)."""
    return any("sharpness" in band.reads for band in bands)


def band_of(bands: tuple[PictureBand, ...], measures: dict[str, float]) -> PictureBand | None:
    """The band that rules a frame with these scene measures: a refusal first, else the largest scale."""
    inside = [band for band in bands if band.holds(measures)]
    refused = [band for band in inside if band.scale is None]
    if refused:
        return refused[0]
    return max(inside, key=lambda band: band.scale or 0.0, default=None)
