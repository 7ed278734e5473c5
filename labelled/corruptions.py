"""What a camera, its encoder and its windshield do to a frame: the corruption kinds of `siwnet robustness`.

Each kind changes a full BGR frame (before the warp, where the camera changes it) at a
severity in the kind's own unit. The same functions make the training side's
augmentations (siwnet.training.augment_frames), which apply them to a crop of the frame
around the ROI: `origin` and `frame_size` say where the crop lies, so that what depends
on the position (drops on the glass, the JPEG and H.264 block grid) is drawn in frame
coordinates. Inside a crop aligned to 16 pixels with a margin wider than a kernel, the
ROI's pixels are those of the full-frame corruption, except the noise draws.

Deterministic for a generator: every random draw comes from `rng`.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import cv2
import numpy as np

from siwnet.runtime import frames

AIRLIGHT_BGR = (214.0, 208.0, 200.0)  # a cold grey sky, what fog blends the scene towards


@dataclass(frozen=True)
class Corruption:
    """One kind at one severity (the kind's own unit: `UNITS`)."""

    kind: str
    severity: float

    @property
    def label(self) -> str:
        return f"{self.kind} {self.severity:g}"


# The benchmark's kinds and severities (the list); "benign" ones a model should not move for.
SEVERITIES: dict[str, tuple[float, ...]] = {
    "jpeg": (95, 75, 60, 40, 25),
    "exposure": (0.7, 0.8, 0.9, 1.1, 1.25),
    "gamma": (0.7, 0.8, 0.9, 1.1, 1.25),
    "noise": (1, 2, 3, 5, 8),
    "blur": (0.5, 1, 2, 3),
    "motion": (3, 5, 9, 15),
    "shake": (1, 2, 3),
    "fog": (0.2, 0.4, 0.6, 0.8),
    "low-light": (0.5, 0.3, 0.15),
    "h264": (8, 2),
    "drops": (0.03, 0.1, 0.25),
    "snow": (0.03, 0.1, 0.25),
}
UNITS = {
    "jpeg": "quality",
    "exposure": "gain in linear light",
    "gamma": "exponent on [0, 1] values",
    "noise": "sigma, 8-bit levels",
    "blur": "Gaussian sigma, px",
    "motion": "streak length, px",
    "shake": "shift, px",
    "fog": "contrast lost toward the airlight",
    "low-light": "gain in linear light, plus noise",
    "h264": "Mbit/s at 30 frames/s",
    "drops": "share of the glass covered",
    "snow": "share of the glass covered",
}


# The severities a kind accepts (inclusive): beyond them a change means nothing, or costs without bound.
LIMITS: dict[str, tuple[float, float]] = {
    "jpeg": (1, 100),
    "exposure": (0.01, 10),
    "gamma": (0.1, 10),
    "noise": (0, 100),
    "blur": (0.1, 20),
    "motion": (1, 64),
    "shake": (0, 64),
    "fog": (0, 1),
    "low-light": (0.01, 1),
    "h264": (0.05, 100),
    "drops": (0, 1),
    "snow": (0, 1),
}


def is_benign(corruption: Corruption) -> bool:
    """The changes a camera makes all the time, which must not move the friction (issue goals)."""
    kind, s = corruption.kind, corruption.severity
    return (
        (kind == "jpeg" and s >= 40)
        or (kind == "exposure" and 0.9 <= s <= 1.1)
        or (kind == "noise" and s <= 3)
        or (kind == "blur" and s <= 1)
        or (kind == "shake" and s <= 2)
    )


class CorruptionError(ValueError):
    """A corruption that cannot be made here (unknown kind, PyAV missing for H.264)."""


def h264_available() -> bool:
    try:
        import av
    except ImportError:
        return False
    return "libx264" in av.codecs_available


def corrupt(
    frame: np.ndarray,
    corruption: Corruption,
    rng: np.random.Generator,
    origin: tuple[int, int] = (0, 0),
    frame_size: tuple[int, int] | None = None,
) -> np.ndarray:
    """A changed copy of a uint8 BGR frame (or of a crop of one at `origin`, of a frame of `frame_size` (w, h))."""
    kind, s = corruption.kind, float(corruption.severity)
    size = frame_size or (frame.shape[1], frame.shape[0])
    if kind == "jpeg":
        return jpeg(frame, int(s), origin)
    if kind == "exposure":
        return exposure(frame, s)
    if kind == "gamma":
        return gamma(frame, s)
    if kind == "noise":
        return noise(frame, s, rng)
    if kind == "blur":
        return cv2.GaussianBlur(frame, (0, 0), s, borderType=cv2.BORDER_REPLICATE)
    if kind == "motion":
        return motion_blur(frame, s, rng.uniform(0.0, math.pi))
    if kind == "shake":
        return shake(frame, s, rng.uniform(0.0, 2.0 * math.pi))
    if kind == "fog":
        return fog(frame, s)
    if kind == "low-light":
        return noise(exposure(frame, s), low_light_noise(s), rng)
    if kind == "h264":
        return h264(frame, s, origin)
    if kind in ("drops", "snow"):
        return glass(frame, s, rng, kind == "snow", origin, size)
    raise CorruptionError(f"unknown corruption {kind!r}; known: {', '.join(SEVERITIES)}")


def jpeg(frame: np.ndarray, quality: int, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Encoded at this quality (4:2:0, as cameras do) and decoded as the runtime decodes."""
    _check_grid(origin, 16, "JPEG")
    ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise CorruptionError(f"JPEG encoding at quality {quality} failed")
    return frames.decode_frame(data.tobytes())


def _check_grid(origin: tuple[int, int], grid: int, what: str) -> None:
    if origin[0] % grid or origin[1] % grid:
        raise CorruptionError(f"{what} of a crop needs an origin on the {grid}-pixel block grid, not {origin}")


def _linear_lut(function: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(function), 0, 255).astype(np.uint8)


def _srgb_to_linear(v: np.ndarray) -> np.ndarray:
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(v: np.ndarray) -> np.ndarray:
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


def exposure(frame: np.ndarray, gain: float) -> np.ndarray:
    """Exposure times `gain`: a gain on scene light (linear sRGB), clipped where the sensor saturates."""
    levels = np.arange(256, dtype=np.float64) / 255.0
    lut = _linear_lut(255.0 * _linear_to_srgb(gain * _srgb_to_linear(levels)))
    return cv2.LUT(frame, lut)


def gamma(frame: np.ndarray, exponent: float) -> np.ndarray:
    """A tone curve v ** exponent on [0, 1] values (a camera's or a recorder's gamma setting)."""
    lut = _linear_lut(255.0 * (np.arange(256, dtype=np.float64) / 255.0) ** exponent)
    return cv2.LUT(frame, lut)


def noise(frame: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian sensor noise of this sigma (8-bit levels), independent per pixel and channel."""
    if sigma <= 0:
        return frame.copy()
    noisy = frame.astype(np.float32)
    noisy += rng.standard_normal(frame.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def low_light_noise(gain: float) -> float:
    """The noise sigma of a camera that raised its gain to make up for 1/gain less light (8-bit levels)."""
    return 2.0 / math.sqrt(gain)


def motion_blur(frame: np.ndarray, length: float, angle: float) -> np.ndarray:
    """A streak of `length` px at `angle` (radians): the camera moving during the exposure."""
    size = math.ceil(length) | 1
    kernel = np.zeros((size, size), np.float32)
    centre = (size - 1) / 2.0
    half = (length - 1) / 2.0
    for t in np.linspace(-half, half, 4 * size):
        x, y = centre + t * math.cos(angle), centre + t * math.sin(angle)
        kernel[round(y), round(x)] += 1.0
    kernel /= kernel.sum()
    return cv2.filter2D(frame, -1, kernel, borderType=cv2.BORDER_REPLICATE)


def shake(frame: np.ndarray, pixels: float, angle: float) -> np.ndarray:
    """The picture shifted by `pixels` in direction `angle`: the camera moved on its mount."""
    matrix = np.array([[1.0, 0.0, pixels * math.cos(angle)], [0.0, 1.0, pixels * math.sin(angle)]])
    return cv2.warpAffine(
        frame, matrix, (frame.shape[1], frame.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )


def fog(frame: np.ndarray, loss: float) -> np.ndarray:
    """Contrast lost toward the airlight: I (1 - loss) + A loss (Koschmieder's model, one depth)."""
    airlight = np.array(AIRLIGHT_BGR, np.float32) * np.float32(loss)
    fogged = frame.astype(np.float32) * np.float32(1.0 - loss) + airlight
    return np.clip(np.rint(fogged), 0, 255).astype(np.uint8)


def h264(frame: np.ndarray, megabits: float, origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Encoded by x264 (PyAV) as the first frame of a stream at this bitrate, 30 frames/s, and decoded."""
    if not h264_available():
        raise CorruptionError("H.264 needs PyAV with libx264: pip install 'siwnet[video]'")
    _check_grid(origin, 16, "H.264")
    import av

    height, width = frame.shape[:2]
    even = frame[: height - height % 2, : width - width % 2]
    buffer = io.BytesIO()
    with av.open(buffer, "w", format="matroska") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = even.shape[1], even.shape[0], "yuv420p"
        stream.bit_rate = int(megabits * 1e6)
        # One thread: the same bytes on any core count.
        stream.options = {"preset": "veryfast", "tune": "zerolatency", "threads": "1"}
        for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(even), format="bgr24")):
            container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    buffer.seek(0)
    with av.open(buffer, "r") as container:
        decoded = next(container.decode(video=0)).to_ndarray(format="bgr24")
    out = frame.copy()
    out[: decoded.shape[0], : decoded.shape[1]] = decoded
    return out


def glass(
    frame: np.ndarray,
    share: float,
    rng: np.random.Generator,
    snow: bool,
    origin: tuple[int, int],
    frame_size: tuple[int, int],
) -> np.ndarray:
    """Drops (defocused, lighter) or snow (white, soft-edged) covering `share` of the glass in front of the lens.

    Drawn over the whole frame of `frame_size`, in its coordinates, and rendered in the part at `origin`.
    """
    width, height = frame_size
    radii = rng.uniform(6.0, 28.0, size=max(1, int(share * width * height / (math.pi * 17.0**2) * 1.3)))
    centres = rng.uniform((0.0, 0.0), (width, height), size=(len(radii), 2)) - np.asarray(origin, np.float64)
    mask = np.zeros(frame.shape[:2], np.float32)
    for (x, y), radius in zip(centres, radii):
        cv2.circle(mask, (round(x), round(y)), round(radius), 1.0, -1, cv2.LINE_AA)
    mask = cv2.GaussianBlur(np.minimum(mask, 1.0), (0, 0), 2.0)[..., None]
    if snow:
        cover = np.full(frame.shape, 235.0, np.float32)
    else:  # a drop is a lens out of focus: the scene blurred and lighter
        cover = cv2.GaussianBlur(frame, (0, 0), 9.0, borderType=cv2.BORDER_REPLICATE).astype(np.float32) * 1.08 + 12.0
    mixed = frame.astype(np.float32) * (1.0 - mask) + cover * mask
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def parse_kinds(text: str | None) -> dict[str, tuple[float, ...]]:
    """ "jpeg,fog" or "jpeg:60/40,fog" -> the severities to run, per kind (empty or None: every kind).

    A kind named twice ("blur:1,blur:3") runs the severities of both, each once.
    """
    if not text:
        return dict(SEVERITIES)
    chosen: dict[str, tuple[float, ...]] = {}
    for item in text.split(","):
        kind, _, levels = item.strip().partition(":")
        if kind not in SEVERITIES:
            raise CorruptionError(f"unknown corruption {kind!r}; known: {', '.join(SEVERITIES)}")
        try:
            severities = tuple(float(v) for v in levels.split("/")) if levels else SEVERITIES[kind]
        except ValueError:
            raise CorruptionError(f"{item!r}: severities are numbers separated by '/'") from None
        low, high = LIMITS[kind]
        if not all(low <= v <= high for v in severities):
            raise CorruptionError(f"{item!r}: {kind} severities must lie in [{low:g}, {high:g}] ({UNITS[kind]})")
        chosen[kind] = tuple(dict.fromkeys(chosen.get(kind, ()) + severities))
    return chosen
