"""Frame checks between decode and warp: is there a usable, undamaged picture of the road?

A decoded frame can look like a picture and still be no view of the road, or a damaged one
that no decoder reports. Each check refuses such a frame with UnusableFrameError, whose
text says what is wrong in words (never a number), so that the frame gets an error row or
record instead of a friction that looks normal:

- road view: the ROI (sampled on a grid of the frame pixels the warp reads) is black,
  white, uniform (a covered or painted-over view, a test picture), or too dark or too
  washed out to show the road. The whole frame is sampled too, so that the reason can say
  "the whole frame" (a dead camera) rather than "the road region" (a covered lens area).
- scene (camera frames only, not BEV images): the whole picture has no contrast (fog, or a
  covered or misted lens: the brightest and darkest percent of a 64 x 64 grid of the frame
  lie close together), or is dark throughout (even its brightest percent is dim: night
  without lights, or a failing exposure). The road cannot be read from such a picture, so
  a friction from it would look normal and mean nothing. The scene's sharpness is measured
  too where a model's picture-quality bands read it (siwnet.picture_quality), never refused here.
- resynchronised scan damage (JPEG frames only): after a bit error in the entropy-coded
  data, the Huffman decoder falls back into step some bits later with a wrong DC
  prediction, and every later block of that component (to the end of the scan or the
  next restart marker) is brighter or darker, or shifted in colour, by one constant. In
  raster order that leaves a step at the MCU-row boundary above exactly one MCU row's worth
  of consecutive MCUs, starting anywhere (scan_damage_scores). The check reads the six
  pixel rows around every MCU boundary from the top of the frame to two MCU rows below the
  ROI's bottom: damage below the ROI's last MCU row cannot reach the ROI, since the scan is
  decoded in raster order and a DC error only travels forwards; damage above it can,
  however far; the two rows more let a step in the ROI's last rows be told from a slope.

What they cannot see: damage that leaves the decoder in step with every DC value (a flip in
an AC coefficient changes the texture of one block only); a DC error of a level or two,
which natural pictures step by too; a shift that a restart marker ends within its row; and,
in progressive JPEG frames, damage in a refinement scan. Costs and measured rates:
docs/frame-files.md.
"""

from __future__ import annotations

import functools
import math
import struct

import numpy as np

from siwnet.calibration.calibration import Calibration, FrameError

# Road view thresholds, on 8-bit luma of the ROI samples (benchmarks/README.md, Frame checks:
# the range over siwnet synth frames of every road state, lighting, exposure and fog, and
# scikit-image's photographs).
DARK_MEAN = 12.0  # mean luma below this: too dark (clean frames: from 20.5)
BRIGHT_MEAN = 253.0  # mean luma above this: washed out (clean frames: up to 251.0, sunlit snow)
CLIPPED_SHARE = 0.99  # share of samples at 0-4 or 251-255 above this: black or white (clean: up to 0.95)
MIN_SPREAD = 2.5  # standard deviation of the samples below this: uniform (sensor noise alone is about 1)
ROI_GRID = 40  # ROI samples per side, on the BEV grid
FRAME_GRID = 24  # whole-frame samples per side
ROI_MARGIN_ROWS = 32  # scan damage rows read below the ROI (see _Plan)

# Scene thresholds, on 8-bit luma of a SCENE_GRID x SCENE_GRID grid of the whole camera frame
# (benchmarks/README.md, Frame checks: clean frames against fog and low light from `siwnet
# robustness`). Each is the clean frames' extreme divided by 1.25: range of p1 ... p99 from 82
# (photographs; synth from 85), p99 from 143 (photographs; synth from 157).
SCENE_GRID = 64
MIN_SCENE_RANGE = 64.0  # p99 - p1 below this: no contrast (fog at 60% contrast loss: 34-92, median 60)
MIN_SCENE_BRIGHTEST = 112.0  # p99 below this: too dark (low light x0.3: 90-153; x0.15: 64-114)
# Sharpness: mean |luma difference| at SHARPNESS_STEP px over that at 4 x SHARPNESS_STEP px, across
# and down, at a SCENE_GRID x SCENE_GRID grid of a full-resolution frame (benchmarks/README.md,
# Picture-quality bands): a blur of sigma 3 px takes the short step's detail first (synth frames:
# clear 0.32-0.54, blur 1 px 0.27-0.41, blur 3 px 0.23-0.28); JPEG, exposure and fog hardly move it.
SHARPNESS_STEP = 2

# Scan damage: the steps of a DC error (scan_damage_scores), in 8-bit levels, above which a
# frame is refused: luma, chroma. Each is 1.25 times the largest seen on the 2,646 clean
# decodes of benchmarks/frame_checks.py (4.71 and 5.49; benchmarks/README.md).
SCAN_DAMAGE_LIMITS = np.array([5.9, 6.9])
STEP_CLIP = 12.0  # no one MCU's step counts for more than this
SHRINK = 8.0  # MCUs: a part of a run shorter than this counts for less


class UnusableFrameError(FrameError):
    """A decoded frame that shows no usable view of the road or carries damage the decoder did not report."""


def jpeg_mcu_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels of a JPEG's MCU from its frame header, or None when not a colour JPEG."""
    if not data.startswith(b"\xff\xd8"):
        return None
    position = 2
    while position + 4 <= len(data):
        if data[position] != 0xFF:
            return None
        marker = data[position + 1]
        if marker == 0xFF:
            position += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):
            position += 2
            continue
        if marker in (0xD9, 0xDA):
            return None
        (length,) = struct.unpack_from(">H", data, position + 2)
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            count = data[position + 9] if position + 10 <= len(data) else 0
            if count < 3 or position + 10 + 3 * count > len(data):
                return None
            factors = data[position + 10 : position + 10 + 3 * count]
            horizontal = max(factors[1 + 3 * i] >> 4 for i in range(count))
            vertical = max(factors[1 + 3 * i] & 15 for i in range(count))
            return 8 * max(horizontal, 1), 8 * max(vertical, 1)
        position += 2 + length
    return None


class _Plan:
    """What the checks read from frames of one size: sample positions and the rows the ROI depends on."""

    def __init__(self, calibration: Calibration | None, width: int, height: int, measure_sharpness: bool):
        self.frame_samples = _flat(*_grid(width, height, FRAME_GRID), width)
        self.scene_samples: np.ndarray | None = None
        self.sharpness_samples: np.ndarray | None = None
        if calibration is None:  # the frame is the BEV itself: a road alone may be uniform, no scene check
            self.roi_samples = _flat(*_grid(width, height, ROI_GRID), width)
            self.last_row = height
            return
        self.scene_samples = _flat(*_grid(width, height, SCENE_GRID), width)
        scale = calibration.image_width / width  # the decode reduction (1, 2, 4 or 8)
        if measure_sharpness and scale == 1:  # a reduced decode has lost the detail it reads
            self.sharpness_samples = sharpness_samples(width, height)
        bev_width, bev_height = calibration.bev_size
        u, v = np.meshgrid(np.linspace(0, bev_width - 1, ROI_GRID), np.linspace(0, bev_height - 1, ROI_GRID))
        points = calibration.frame_from_bev_points(np.stack([u.ravel(), v.ravel()], axis=1))
        points = (points - (scale - 1) / 2) / scale  # full-size pixel centres -> this scale's pixels
        x = np.clip(np.rint(points[:, 0]), 0, width - 1).astype(np.intp)
        y = np.clip(np.rint(points[:, 1]), 0, height - 1).astype(np.intp)
        self.roi_samples = _flat(y, x, width)
        # Two 16-pixel MCU rows more than the ROI reaches: a DC error in the ROI's last MCU rows
        # steps at a boundary that needs the boundaries below it to be told from a slope.
        self.last_row = int(min(height, y.max() + 2 + ROI_MARGIN_ROWS))


def _grid(width: int, height: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    y, x = np.meshgrid(
        np.linspace(0, height - 1, count).astype(np.intp),
        np.linspace(0, width - 1, count).astype(np.intp),
        indexing="ij",
    )
    return y.ravel(), x.ravel()


def sharpness_samples(width: int, height: int, short: int = SHARPNESS_STEP) -> np.ndarray | None:
    """Flat byte indices (5, samples, 3): grid points, one short step right and down, one long step
    (4 x short) right and down."""
    long = 4 * short
    if width <= long or height <= long:
        return None
    y, x = _grid(width - long, height - long, SCENE_GRID)
    return np.stack(
        [
            _flat(y, x, width),
            _flat(y, x + short, width),
            _flat(y + short, x, width),
            _flat(y, x + long, width),
            _flat(y + long, x, width),
        ]
    )


def _flat(y: np.ndarray, x: np.ndarray, width: int) -> np.ndarray:
    """Flat byte indices (samples, 3) of BGR pixels (y, x): numpy copies bytes faster than 3-byte pixels."""
    indices: np.ndarray = ((y * width + x) * 3)[:, None] + np.arange(3)
    return indices


class FrameChecks:
    """The checks for frames of one calibrated camera (or BEV images, calibration None).

    measure_sharpness: off where no picture-quality band reads it, which saves its gathers (NaN then).
    """

    def __init__(self, calibration: Calibration | None, measure_sharpness: bool = True):
        self.calibration = calibration
        self.measure_sharpness = measure_sharpness
        self._plans: dict[tuple[int, int], _Plan] = {}

    def _plan(self, frame: np.ndarray) -> _Plan:
        key = (frame.shape[1], frame.shape[0])
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = _Plan(self.calibration, *key, self.measure_sharpness)
        return plan

    def check(self, frame: np.ndarray, data: bytes | None = None) -> dict[str, float] | None:
        """UnusableFrameError when the decoded BGR frame shows no usable road or carries scan damage;
        else the frame's scene measures (scene_measures), None for BEV images, which have no scene.

        data: the frame file's bytes, where the frame was decoded from them (the scan damage
        check needs the JPEG's block layout; without it only the road view is checked).
        """
        plan = self._plan(frame)
        check_road_view(frame, plan.roi_samples, plan.frame_samples)
        measures = None
        if plan.scene_samples is not None:
            measures = check_scene(frame, plan.scene_samples)
            measures["sharpness"] = sharpness(frame, plan.sharpness_samples)
        if data is None:
            return measures
        mcu = jpeg_mcu_size(data)
        if mcu is None:
            return measures
        full_width = frame.shape[1] if self.calibration is None else self.calibration.image_width
        reduction = max(1, round(full_width / frame.shape[1]))
        scores = scan_damage_scores(frame[: plan.last_row], mcu[0] // reduction, mcu[1] // reduction)
        if np.any(scores > SCAN_DAMAGE_LIMITS):
            raise UnusableFrameError(
                "damaged JPEG data the decoder did not report: from one block on, the rest of the picture is "
                "shifted in brightness or colour (a bit error in storage or transfer); the frame was not used"
            )
        return measures


def _luma(frame: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Luma (BT.601, as JPEG) of a BGR frame at sample positions (_flat's byte indices)."""
    pixels = np.take(np.ascontiguousarray(frame).reshape(-1), samples)
    luma: np.ndarray = pixels.astype(np.float32) @ np.array([0.114, 0.587, 0.299], np.float32)
    return luma


def road_view_measures(frame: np.ndarray, samples: np.ndarray) -> dict[str, float]:
    """Mean, spread and clipped shares of the frame's luma at sample positions (_flat's byte indices)."""
    luma = _luma(frame, samples)
    return {
        "mean": float(luma.mean()),
        "spread": float(luma.std()),
        "dark": float(np.mean(luma < 4.5)),
        "bright": float(np.mean(luma > 250.5)),
    }


def check_road_view(frame: np.ndarray, roi_samples: np.ndarray, frame_samples: np.ndarray) -> None:
    """UnusableFrameError with the reason when the ROI shows no usable picture of the road."""
    roi = road_view_measures(frame, roi_samples)
    problem = _view_problem(roi)
    if problem is None:
        return
    whole = road_view_measures(frame, frame_samples)
    where = "the whole frame is" if _view_problem(whole) == problem else "the road region is"
    raise UnusableFrameError(f"no view of the road: {where} {problem}; the frame was not used")


def scene_measures(frame: np.ndarray, samples: np.ndarray) -> dict[str, float]:
    """1st and 99th percentiles of the frame's luma at sample positions (_flat's byte indices), and their range."""
    darkest, brightest = (float(v) for v in np.percentile(_luma(frame, samples), [1.0, 99.0]))
    return {"darkest": darkest, "brightest": brightest, "range": brightest - darkest}


def sharpness(frame: np.ndarray, samples: np.ndarray | None) -> float:
    """The frame's sharpness at sharpness_samples' positions (NaN without them: not measured)."""
    if samples is None:
        return math.nan
    centre, short_x, short_y, long_x, long_y = _luma(frame, samples)
    near = np.abs(short_x - centre).mean() + np.abs(short_y - centre).mean()
    far = np.abs(long_x - centre).mean() + np.abs(long_y - centre).mean()
    return float(near / max(far, 1e-3))


def check_scene(frame: np.ndarray, samples: np.ndarray) -> dict[str, float]:
    """The scene measures, or UnusableFrameError when the whole picture is too dark or has no contrast
    to read the road from."""
    measures = scene_measures(frame, samples)
    if measures["brightest"] < MIN_SCENE_BRIGHTEST:
        raise UnusableFrameError(
            "too dark to see the road: even the brightest parts of the picture are dim "
            "(night without lights, or underexposed); the frame was not used"
        )
    if measures["range"] < MIN_SCENE_RANGE:
        raise UnusableFrameError(
            "no contrast: fog or a covered lens (the whole picture is one haze of brightness); the frame was not used"
        )
    return measures


def _view_problem(measures: dict[str, float]) -> str | None:
    if measures["dark"] > CLIPPED_SHARE:
        return "black (lens covered, camera dark or failing?)"
    if measures["bright"] > CLIPPED_SHARE:
        return "white (overexposed: sun in the lens or a failing exposure?)"
    if measures["spread"] < MIN_SPREAD:
        return "uniform, with no detail (covered, painted over, or a test picture?)"
    if measures["mean"] < DARK_MEAN:
        return "too dark to show the road (underexposed)"
    if measures["mean"] > BRIGHT_MEAN:
        return "too bright to show the road (overexposed)"
    return None


def scan_damage_scores(frame: np.ndarray, mcu_width: int, mcu_height: int) -> np.ndarray:
    """Evidence of a DC error, in 8-bit levels: [luma, chroma].

    frame: the decoded rows to check (from the top); mcu_width, mcu_height: the MCU in pixels
    at this decode scale. A DC error shifts every later block of a component by one constant,
    to the end of the scan: at the MCU boundary above the MCU where it starts, the step is
    there from that MCU column to the end of the row, and at the next boundary from the
    start of the row up to that column. Each score is the largest, over every boundary and
    column, of the smaller of those two parts' mean steps (with the same sign), each mean
    shrunk towards 0 by SHRINK cells: a step along a whole row (a horizon, a sky that the
    quantiser turned into a staircase) or over a few cells (an edge crossing the boundary)
    stays low; so does, for the same reason, a DC error that starts within SHRINK MCUs of
    a row's start or end (measured: natural pictures step along whole rows by the most a
    step may count, STEP_CLIP). Zeros where the MCU is under 4 pixels high at this scale
    (too few rows to tell a step from the gradient).
    """
    layout = _sample_layout(frame.shape[0], frame.shape[1], mcu_width, mcu_height)
    if layout is None:
        return np.zeros(2)
    indices, columns = layout
    net = _boundary_steps(np.take(np.ascontiguousarray(frame).reshape(-1), indices))
    split = np.arange(1, columns, dtype=np.float32)
    prefix = np.cumsum(net, axis=-1)  # prefix[k, b, c]: the sum over columns 0 ... c
    tail = (prefix[:, :-1, -1:] - prefix[:, :-1, :-1]) / (columns - split + SHRINK)  # boundary b, columns c ... end
    head = prefix[:, 1:, :-1] / (split + SHRINK)  # boundary b + 1, columns 0 ... c - 1
    smaller = np.minimum(tail, head)  # both parts' shift, with one sign: the smaller magnitude
    larger = np.maximum(tail, head, out=tail)
    run = np.maximum(smaller, np.negative(larger, out=larger), out=smaller).reshape(3, -1).max(axis=1)
    return np.array([run[0], run[1:].max()])


@functools.lru_cache(maxsize=16)
def _sample_layout(height: int, width: int, mcu_width: int, mcu_height: int) -> tuple[np.ndarray, int] | None:
    """The bytes of a frame the scan damage check reads, as flat indices, and the MCU columns.

    One pixel per MCU, its middle column (a block's DC lifts all its pixels alike; two per
    MCU detected no better, measured), in the six rows around each MCU boundary:
    (indices (6 rows, 3 channels, boundaries, columns), columns). Flat byte indices copy
    fastest (numpy copies strided 3-byte pixels one by one), and in this order the steps are
    one matrix product without a transposed copy. None where the MCU is under 4 pixels high
    (too few rows to tell a step from the gradient) or the frame too small.
    """
    columns = width // mcu_width if mcu_width >= 2 else 0
    boundaries = np.arange(mcu_height, height - 2, mcu_height) if mcu_height >= 4 else np.arange(0)
    if len(boundaries) < 4 or columns < 2:
        return None
    rows = np.arange(-3, 3)[:, None] + boundaries[None, :]  # (6, boundaries)
    xs = np.arange(columns) * mcu_width + mcu_width // 2
    indices = rows[:, None, :, None] * (3 * width) + np.arange(3)[None, :, None, None] + 3 * xs[None, None, None, :]
    return indices.astype(np.intp), columns


def _boundary_steps(samples: np.ndarray) -> np.ndarray:
    """(3, boundaries - 2, columns): luma, Cb and Cr steps at each MCU boundary, per MCU column.

    samples: (6, 3, boundaries, columns) BGR pixels of the three rows above and below each
    boundary. Luma: the step between the two rows at the boundary net of the steps beside it
    (a DC step is sharp; a natural edge in perspective spreads over rows). Chroma: the step
    between the two rows' means on each side net of the gradient one row further out, which
    keeps a chroma step that the decoder's upsampling spread over two rows. Each is then net
    of the same step one boundary above and below (a slope steps at every boundary alike) and
    clipped at STEP_CLIP (one strong edge cannot make a run). All of it is linear up to the
    clip: one matrix product.
    """
    per_mcu = np.tensordot(_STEP_WEIGHTS, samples.astype(np.float32), axes=([0, 1], [0, 1]))  # (3, boundaries, columns)
    net = per_mcu[:, 1:-1] - 0.5 * (per_mcu[:, :-2] + per_mcu[:, 2:])
    steps: np.ndarray = np.clip(net, -STEP_CLIP, STEP_CLIP)
    return steps


def _step_weights() -> np.ndarray:
    """(6, 3, 3): per row around the boundary, BGR -> its share of the luma, Cb and Cr steps (of the pixels' sum)."""
    luma = np.array([0.114, 0.587, 0.299])  # BGR -> Y (ITU-R BT.601, as JPEG)
    to_components = np.stack([luma, np.array([1.0, 0, 0]) - luma, np.array([0, 0, 1.0]) - luma], axis=1)
    sharp = np.array([0, 0.5, -1.5, 1.5, -0.5, 0])  # rows -3 ... 2 around the boundary
    wide = np.array([1, -1.5, -0.5, 0.5, 1.5, -1])
    weights = np.zeros((6, 3, 3))
    for component, rows in enumerate((sharp, wide, wide)):
        weights[:, :, component] = rows[:, None] * to_components[None, :, component]
    return weights.astype(np.float32)


_STEP_WEIGHTS = _step_weights()
