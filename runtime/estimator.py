"""FrictionEstimator: a checked SIWNet model plus a camera calibration, frame in, friction out.

    estimator = FrictionEstimator("siwnet.onnx", "camera.yaml")
    estimate = estimator.estimate(frame)          # one BGR frame of the calibrated camera
    estimate.friction, estimate.lower, estimate.upper, estimate.grip

The stages are separate methods (decode, check, warp, estimate_bevs) so that the folder
pipeline runs them on its worker threads and the profiler can time each one. `siwnet-infer`,
`siwnet eval` and `siwnet profile` all run frames through this class, so what is scored
and timed is what is deployed.

Without a calibration the inputs are taken as BEV images already cut from frames (the
reference data sets' format) and resized to the model's input.

A baked model (`siwnet bake`) carries its camera: the calibration comes from the model, a
calibration given as well must be the same file, and the frame itself is the model's input
(the warp runs inside the graph; `warp` only checks the frame and converts it to the
model's pixel format).
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from siwnet.calibration.calibration import DECODE_REDUCTIONS, Calibration, CalibrationError, FrameError
from siwnet.calibration.reading import calibration_from_text, load_calibration
from siwnet.calibration.sampling import sampling_at_edges
from siwnet.calibration.warp import BevWarp, resize_bev_image
from siwnet.model_contract import (
    FRAME_INPUT_NAME,
    INPUT_NAME,
    OUTPUT_NAMES,
    BakedInput,
    ModelContractError,
    check_output_shapes,
    is_baked,
    read_baked_contract,
    read_contract,
)
from siwnet.picture_quality import PictureBand, band_of, needs_full_resolution, read_bands
from siwnet.runtime import baked_frames, frames
from siwnet.runtime.estimate import Estimate, Estimates
from siwnet.runtime.frame_checks import FrameChecks, UnusableFrameError
from siwnet.runtime.known_answers import check_model
from siwnet.runtime.machine import cpu_model
from siwnet.runtime.session import ProviderError, SessionSettings, open_session
from siwnet.runtime.track_outputs import output_names, run_tracks, track_estimates
from siwnet.trust import SignedFile, TrustPolicy, UntrustedFileError, read_signed

DECODE_CHOICES = ("auto", "full")  # auto: the largest decode reduction the calibration allows


def choose_reduction(calibration: Calibration) -> int:
    """Largest JPEG decode reduction at which the ROI is still sampled at least once per BEV pixel.

    Across the road, the ROI's far edge is the most coarsely sampled: at reduction k its
    s frame pixels per BEV pixel become s/k, so k may not exceed s. (In depth, a long
    ROI's far rows are magnified at any scale; there the camera limits the detail.)
    """
    coarsest = min(sampling_at_edges(calibration))
    return max(k for k in DECODE_REDUCTIONS if k == 1 or coarsest / k >= 1.0)


class FrictionEstimator:
    """An onnxruntime session checked against the model contract, with the camera's warp."""

    def __init__(
        self,
        model_path: str | Path,
        calibration: Calibration | str | Path | None,
        threads: int = 2,
        provider: str = "cpu",
        settings: SessionSettings | None = None,
        decode: str = "auto",
        max_pixels: int = frames.DEFAULT_MAX_PIXELS,
        fallback_calibration: str | Path | None = None,
        self_test: bool = True,
        trust: TrustPolicy | None = None,
    ):
        """fallback_calibration: the camera of a plain model given no calibration (a baked one has its own).
        self_test: off only for experiments: the model's known answers are then not known to hold here.
        trust: the policy the model and camera files must meet (package/trust.py; UntrustedFileError
        before any session opens); None: files are taken as they are."""
        if decode not in DECODE_CHOICES:
            raise ValueError(f"decode must be one of {', '.join(DECODE_CHOICES)}, not {decode!r}")
        self.model_path = Path(model_path)
        self.settings = settings or SessionSettings(intra_op_threads=threads)
        self.provider = provider
        self.max_pixels = max_pixels
        # Under a policy each file is read once, checked, and its checked bytes are what is used.
        self.model_file: SignedFile | None = None
        self.calibration_file: SignedFile | None = None
        model_data = fallback_refused = None
        if trust is not None:
            self.model_file = _read_signed_model(self.model_path)
            model_data = trust.check(self.model_file, "model")
            if isinstance(calibration, (str, Path)):
                self.calibration_file = _read_signed_calibration(calibration)
                trust.check(self.calibration_file, "camera file")
            elif calibration is None and fallback_calibration is not None:
                # Checked now, told only if the model turns out to be a plain one that needs it.
                try:
                    self.calibration_file = _read_signed_calibration(fallback_calibration)
                    trust.check(self.calibration_file, "camera file")
                except (UntrustedFileError, CalibrationError) as error:
                    fallback_refused = error
        self.session = open_model(self.model_path, self.settings, provider, model_data)
        self.baked: BakedInput | None = None
        self.input_name = INPUT_NAME
        self.reduction = 1
        self._warps: dict[tuple[int, int], BevWarp] = {}
        self.calibration: Calibration | None = None
        self.tracks = None  # the model's wheel tracks, when this run reports them (track_outputs.py)
        self._shown_warp: BevWarp | None = None  # a baked model's warp for pictures, built when first needed
        self._shown_lock = threading.Lock()
        if is_baked(self.session):
            self.contract, self.baked = read_baked_contract(self.session, str(self.model_path))
            self.input_name = FRAME_INPUT_NAME
            self.calibration = calibration_from_text(
                self.baked.calibration_text, f"{self.model_path} (its calibration)"
            )
            if isinstance(calibration, (str, Path)) and self.calibration_file is not None:
                baked_frames.check_same_calibration_bytes(
                    self.baked, self.calibration_file.data, str(calibration), str(self.model_path)
                )
            else:
                baked_frames.check_same_calibration(self.baked, calibration, self.calibration, str(self.model_path))
            self.calibration_file = None if calibration is None else self.calibration_file
            self.reduction = self.baked.scale
        else:
            self.contract = read_contract(self.session, str(self.model_path))
            if calibration is None and fallback_refused is not None:
                raise fallback_refused  # a plain model needs the camera it falls back to: refused before it runs
        self.picture_bands: tuple[PictureBand, ...] = read_bands(
            self.session.get_modelmeta().custom_metadata_map, self.contract.interval_level, str(self.model_path)
        )
        self.full_resolution = needs_full_resolution(self.picture_bands)
        if self.full_resolution and self.reduction > 1:
            raise ModelContractError(
                f"{self.model_path} is baked for frames at 1/{self.reduction} scale, but its sharpness bands "
                "read full-resolution frames: bake it at full scale"
            )
        self.self_tested = self_test  # False: the outputs say so (--skip-self-test), their numbers unchecked here
        if self_test:
            check_model(
                self.session,
                model_data if model_data is not None else self.model_path.read_bytes(),
                self.session.get_modelmeta().custom_metadata_map,
                self.contract.quantization != "none",
                str(self.model_path),
                f"this CPU ({cpu_model()}, onnxruntime {ort.__version__}, {self.session.get_providers()[0]})",
            )
        if self.baked is not None:
            self.checks = FrameChecks(self.calibration, self.full_resolution)
            self.tracks = run_tracks(self.session, self.calibration, str(self.model_path))
            return
        if calibration is None:
            calibration = fallback_calibration
        if self.calibration_file is not None:
            calibration = _calibration_of(self.calibration_file)
        elif calibration is not None and not isinstance(calibration, Calibration):
            calibration = load_calibration(calibration)
        self.calibration = calibration
        self.checks = FrameChecks(calibration, self.full_resolution)
        if calibration is None:
            return
        size = self.contract.input_size
        if tuple(calibration.bev_size) != (size, size):
            width, height = calibration.bev_size
            raise CalibrationError(
                f"{self.model_path} expects a {size}x{size} BEV but the calibration gives {width}x{height}: "
                f"set bev_size: [{size}, {size}] in the calibration file"
            )
        self.tracks = run_tracks(self.session, calibration, str(self.model_path))
        self.reduction = choose_reduction(calibration) if decode == "auto" and not self.full_resolution else 1
        # One warp per decode scale, built once: the hot loop only picks one.
        self._warps = {(calibration.image_width, calibration.image_height): BevWarp(calibration)}
        if self.reduction > 1:
            scaled = calibration.scaled(self.reduction)
            self._warps[(scaled.image_width, scaled.image_height)] = BevWarp(scaled)

    # Stages -----------------------------------------------------------------------

    def decode(self, data: bytes, out: np.ndarray | None = None) -> np.ndarray:
        """Frame bytes to a BGR frame, at the reduced scale where it applies (FrameError otherwise).

        out: an array of the decoded frame's shape (decode_shape) to decode a JPEG into,
        so that a loop over frames allocates nothing; the result may then be out itself.
        """
        header = frames.probe_header(data)
        frames.check_pixel_limit(header, self.max_pixels)
        if self.calibration is None:
            return frames.decode_frame(data, 1, self.max_pixels, header, out)
        expected = (self.calibration.image_width, self.calibration.image_height)
        if (header.width, header.height) != expected:
            # Checked from the header: a frame of another camera is not worth decoding.
            if self.baked is not None:
                raise frames.FrameError(
                    f"frame is {header.width}x{header.height} but {self.model_path.name} is baked for "
                    f"{expected[0]}x{expected[1]} frames: use this camera's frames or bake the model for this camera"
                )
            raise frames.FrameError(
                f"frame is {header.width}x{header.height} but the calibration is for "
                f"{expected[0]}x{expected[1]}: use this camera's calibration file (frames are never resized)"
            )
        return frames.decode_frame(data, self.reduction, self.max_pixels, header, out)

    def check(self, frame: np.ndarray, data: bytes | None = None) -> np.ndarray:
        """The decoded frame itself, or UnusableFrameError when it shows no usable road, carries
        damage the decoder did not report (frame_checks.py) or lies in a picture-quality band the
        model refuses (siwnet.picture_quality). data: the bytes it was decoded from."""
        return self.check_frame(frame, data)[0]

    def check_frame(self, frame: np.ndarray, data: bytes | None = None) -> tuple[np.ndarray, float]:
        """check's frame and its picture's sigma scale (1.0 outside the model's picture-quality bands),
        to hand to estimate_bevs with the frame's BEV."""
        measures = self.checks.check(frame, data)
        if measures is None or not self.picture_bands:
            return frame, 1.0
        if self.full_resolution and math.isnan(measures["sharpness"]):
            raise frames.FrameError(
                f"no sharpness can be measured on this {frame.shape[1]}x{frame.shape[0]} frame (a reduced "
                f"decode?), but the sharpness bands of {self.model_path.name} need it: decode frames at full scale"
            )
        band = band_of(self.picture_bands, measures)
        if band is None:
            return frame, 1.0
        if band.scale is None:
            raise UnusableFrameError(band.refusal)
        return frame, band.scale

    @property
    def decode_shape(self) -> tuple[int, int, int] | None:
        """(H, W, 3) of a decoded frame of the calibrated camera, at its decode reduction."""
        if self.calibration is None:
            return None
        k = self.reduction
        return (-(-self.calibration.image_height // k), -(-self.calibration.image_width // k), 3)

    def warp(self, frame: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The BEV of a full-size (or reduced-decoded) frame; FrameError for any other size.

        For a baked model: the frame itself, checked against the model's frame size and
        converted to its pixel format (the warp is in the graph).
        """
        if self.baked is not None:
            return baked_frames.model_frame(frame, self.baked, str(self.model_path))
        if self.calibration is None:
            return resize_bev_image(frame, self.contract.input_size)
        warp = self._warps.get((frame.shape[1], frame.shape[0]))
        if warp is None:
            warp = self._warps[(self.calibration.image_width, self.calibration.image_height)]
        return warp.warp(frame, out=out)

    def shown_bev(self, frame: np.ndarray, model_input: np.ndarray) -> np.ndarray:
        """The BEV (BGR) a picture shows as the model's input, for a frame and what `warp` made of it:
        that itself for a plain model; for a baked model, whose input is the frame, the BEV its graph
        computes (the frame warped with the model's own calibration)."""
        if self.baked is None:
            return model_input
        with self._shown_lock:  # an anti-aliased BevWarp has one buffer
            if self._shown_warp is None:
                assert self.calibration is not None  # a baked model carries its own
                calibration = self.calibration if self.reduction == 1 else self.calibration.scaled(self.reduction)
                self._shown_warp = BevWarp(calibration, antialias="anti-aliased" in self.baked.warp)
            return baked_frames.bev_to_show(frame, self.baked, self._shown_warp)

    def load_bev(self, path: str | Path) -> tuple[np.ndarray, float]:
        """Read, decode, check and warp one frame file: its BEV and picture sigma scale (FrameError with a reason)."""
        data = frames.read_frame_bytes(path)
        frame, scale = self.check_frame(self.decode(data), data)
        return self.warp(frame), scale

    def estimate_bevs(
        self, bevs: np.ndarray, run_options: ort.RunOptions | None = None, picture_scales: Any = None
    ) -> Estimates:
        """Run the model on a uint8 batch [N, S, S, 3] of BGR BEVs.

        ModelOutputError when an output is not of shape [N]; each frame's values are checked
        by its Estimate (`problem`). run_options: an onnxruntime RunOptions, whose `terminate`
        flag another thread may set to abort this run (the frame time limit). picture_scales:
        each frame's sigma scale from check_frame ([N]; None: the graph's interval as it is,
        for BEV images and timing).
        """
        bevs = np.ascontiguousarray(bevs, dtype=np.uint8)
        if self.baked is not None:
            # onnxruntime's own shape error is no message for a user.
            bevs = baked_frames.check_batch(bevs, self.baked, str(self.model_path))
        elif bevs.ndim == 3:
            bevs = bevs[None]
        outputs = self.session.run(list(OUTPUT_NAMES) + output_names(self.tracks), {self.input_name: bevs}, run_options)
        check_output_shapes(outputs[:4], len(bevs))
        friction, sigma, lower, upper = (np.asarray(o, dtype=np.float32) for o in outputs[:4])
        grip = self.contract.grip_from_friction(friction.astype(np.float64))
        tracks = None if self.tracks is None else track_estimates(outputs[4:], self.contract, len(bevs))
        estimates = Estimates(friction, sigma, lower, upper, grip, tracks)
        if picture_scales is None:
            return estimates
        return estimates.with_sigma_scaled(np.broadcast_to(picture_scales, (len(bevs),)), self.contract.interval_level)

    def estimate(self, frame: np.ndarray) -> Estimate:
        """Friction, sigma, interval and grip for one BGR frame of the calibrated camera, checked."""
        frame, scale = self.check_frame(frame)
        return self.estimate_bevs(self.warp(frame)[None], picture_scales=[scale])[0]

    def estimate_file(self, path: str | Path) -> Estimate:
        bev, scale = self.load_bev(path)
        return self.estimate_bevs(bev[None], picture_scales=[scale])[0]


def open_model(path: Path, settings: SessionSettings, provider: str, data: bytes | None = None) -> ort.InferenceSession:
    """An onnxruntime session for a model file (or for its bytes already read and checked: data);
    one-line ModelContractError when it cannot load."""
    if data is None and not path.is_file():
        raise ModelContractError(f"{path}: model file not found")
    try:
        return open_session(path if data is None else data, settings, provider, source_name=str(path))
    except (ProviderError, ModelContractError):
        raise  # already says what to do (a provider to install, an onnxruntime to upgrade to)
    except Exception as error:  # onnxruntime's own exception types for unreadable graphs
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ModelContractError(f"{path}: not a loadable ONNX model ({reason[:200]})") from None


def _read_signed_model(path: Path) -> SignedFile:
    try:
        return read_signed(path)
    except UntrustedFileError as error:
        raise ModelContractError(f"model file {error}") from None


def _read_signed_calibration(path: str | Path) -> SignedFile:
    try:
        return read_signed(path, baked_frames.MAX_CALIBRATION_BYTES)
    except UntrustedFileError as error:
        raise CalibrationError(f"calibration file {error}") from None


def _calibration_of(signed: SignedFile) -> Calibration:
    """The calibration a checked camera file holds, parsed from the bytes that were checked."""
    try:
        text = signed.data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise CalibrationError(f"{signed.name}: is not UTF-8 text (byte {error.start}); expected a YAML file") from None
    return calibration_from_text(text, signed.name)


__all__ = [
    "DECODE_CHOICES",
    "CalibrationError",
    "FrameError",
    "FrictionEstimator",
    "UnusableFrameError",
    "choose_reduction",
    "open_model",
]
