"""The pixel-code stem's weights fitted to the pictures it sees, under one zero point for all channels.

onnxruntime 1.15 ... 1.26 run a U8U8 QLinearConv only when every output channel's weights
share one zero point. With that zero point at 128 (symmetric), a stem channel whose folded
weights are mostly of one sign uses about half its 256 codes. Here, from the stem's own
input on the activation frames (pixel codes, padded as the network sees them):

- the shared zero point is the one that lets the channels' codes, each with its own scale,
  span their weights most finely (the sum over channels of the squared scale, smallest);
- each channel's weights are rounded GPTQ-style (Frantar et al., 2023): one weight at a
  time, the rounding error of each pushed onto the weights not yet rounded through the
  inverse of the input patches' covariance, so that the channel's output error, not each
  weight's, is small; the scale per channel is the best of a few clipping factors by that
  same output error;
- the mean output shift the rounding leaves (the patches' mean through the weight error)
  is folded into each channel's bias (bias correction), so the objective above is the
  covariance and not the second moment, which the large mean pixel would dominate.

An S8S8 model's stem (int8 weights, what Arm runs natively) keeps the zero point 0 of
onnxruntime's int8 weights and gets the same scales, rounding and bias correction.

Everything is numpy on 147-long patches (7 x 7 x 3), about a minute for 240 frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import onnx
from onnx import helper, numpy_helper
from onnxruntime.quantization import QuantType

CODES = 255  # uint8 codes 0 ... 255
UNSIGNED = (0, CODES)
SIGNED = (-127, 127)  # int8 weights: symmetric, zero point 0, as onnxruntime quantises them
CENTRE = 128.0
# Clipping factors tried for each channel's scale (1: the codes just span its weights).
CLIP_FACTORS = (1.0, 0.97, 0.94, 0.91, 0.88, 0.85)
# GPTQ's damping of the covariance's diagonal, as a fraction of its mean (keeps the inverse stable).
DAMPING = 0.01


@dataclass(frozen=True)
class PatchMoments:
    """Mean and covariance of the stem's input patches (flattened in the weight's C, H, W order)."""

    mean: np.ndarray  # [K]
    covariance: np.ndarray  # [K, K]
    count: int


@dataclass(frozen=True)
class StemCodes:
    """uint8 codes of the stem's weights, their per-channel scales, the shared zero point and the corrected bias."""

    codes: np.ndarray  # uint8 [O, C, H, W]
    scales: np.ndarray  # float32 [O]
    zero_point: int
    bias: np.ndarray  # float32 [O]

    def weights(self) -> np.ndarray:
        """The weights the codes stand for: scale * (code - zero point), float32."""
        values = (self.codes.astype(np.float64) - self.zero_point) * self.scales[:, None, None, None].astype(np.float64)
        return values.astype(np.float32)


def patches(x: np.ndarray, kernel: int, stride: int) -> np.ndarray:
    """[N * positions, C * kernel * kernel] patches of an NCHW batch, for a convolution without padding."""
    c = x.shape[1]
    windows = np.lib.stride_tricks.sliding_window_view(x, (kernel, kernel), axis=(2, 3))[:, :, ::stride, ::stride]
    # [N, C, OH, OW, kh, kw] -> [N, OH, OW, C, kh, kw]
    return windows.transpose(0, 2, 3, 1, 4, 5).reshape(-1, c * kernel * kernel)


def patch_moments(batches, kernel: int, stride: int) -> PatchMoments:
    """The stem input patches' mean and covariance over NCHW batches of pixel codes."""
    total, outer, count = None, None, 0
    for x in batches:
        for frame in x:
            # Centred on the middle code, float32 sums of one frame are exact enough and twice as fast.
            p = patches(frame[None].astype(np.float32) - CENTRE, kernel, stride)
            frame_total, frame_outer = p.sum(axis=0, dtype=np.float64), (p.T @ p).astype(np.float64)
            total = frame_total if total is None else total + frame_total
            outer = frame_outer if outer is None else outer + frame_outer
            count += len(p)
    if total is None or outer is None:
        raise ValueError("no activation frames for the stem's moments")
    centred = total / count
    return PatchMoments(centred + CENTRE, outer / count - np.outer(centred, centred), count)


def channel_scales(weight: np.ndarray, zero_point: int, codes: tuple[int, int] = UNSIGNED) -> np.ndarray:
    """Each channel's smallest scale whose codes (0 ... 255 unless given) around `zero_point` cover all its weights."""
    flat = weight.reshape(len(weight), -1).astype(np.float64)
    high, low = np.maximum(flat.max(axis=1), 0.0), np.minimum(flat.min(axis=1), 0.0)
    up, down = codes[1] - zero_point, zero_point - codes[0]
    above = high / up if up > 0 else np.where(high > 0, np.inf, 0.0)
    below = -low / down if down > 0 else np.where(low < 0, np.inf, 0.0)
    return np.maximum(np.maximum(above, below), 1e-12)


def shared_zero_point(weight: np.ndarray) -> int:
    """The zero point (1 ... 254) under which the channels' scales are finest: the least sum of squared
    scales relative to each channel's own asymmetric (per-channel zero point) scale."""
    flat = weight.reshape(len(weight), -1).astype(np.float64)
    own = np.maximum(np.maximum(flat.max(axis=1), 0.0) - np.minimum(flat.min(axis=1), 0.0), 1e-12) / CODES
    cost = {z: float(np.sum((channel_scales(weight, z) / own) ** 2)) for z in range(1, CODES)}
    return min(cost, key=lambda z: cost[z])


def gptq_round(
    weight: np.ndarray,
    covariance: np.ndarray,
    scales: np.ndarray,
    zero_point: int,
    codes_range: tuple[int, int] = UNSIGNED,
) -> np.ndarray:
    """Codes [O, K] (uint8 range unless given) of the weights [O, K], rounded one input at a time with the
    error fed forward.

    Minimises each row's output error e^T S e (S the covariance of the inputs) greedily, as GPTQ
    does: the upper Cholesky factor U of S^-1 gives, for input k, the update of the inputs after k
    that best absorbs the rounding error of input k."""
    rows, k = weight.shape
    # The floor keeps a flat picture's zero covariance invertible (then this is plain rounding).
    s = covariance + (DAMPING * np.mean(np.diag(covariance)) + 1e-6) * np.eye(k)
    upper = np.linalg.cholesky(np.linalg.inv(s)).T  # S^-1 = U^T U, U upper triangular
    w = weight.astype(np.float64).copy()
    codes = np.zeros((rows, k), np.int64)
    for j in range(k):
        codes[:, j] = np.clip(np.round(w[:, j] / scales) + zero_point, *codes_range)
        error = (w[:, j] - (codes[:, j] - zero_point) * scales) / upper[j, j]
        w[:, j + 1 :] -= np.outer(error, upper[j, j + 1 :])
    return codes


def output_error(weight: np.ndarray, approx: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """Each row's output error variance (w - q)^T S (w - q)."""
    e = weight - approx
    return np.einsum("ok,kl,ol->o", e, covariance, e)


def fit_stem(
    weight: np.ndarray, bias: np.ndarray, moments: PatchMoments, rounding: str = "gptq", signed: bool = False
) -> StemCodes:
    """Codes for the stem [O, C, H, W] with one zero point, per-channel scales and a bias that
    takes the rounding's mean shift. rounding: "gptq" (above) or "nearest" (plain rounding, the
    clipping factor still chosen by output error). signed: int8 codes with the zero point 0 (the
    S8S8 model's stem), else uint8 codes under the shared zero point."""
    if rounding not in ("gptq", "nearest"):
        raise ValueError(f"unknown stem rounding {rounding!r}")
    flat = weight.reshape(len(weight), -1).astype(np.float64)
    codes_range = SIGNED if signed else UNSIGNED
    zero_point = 0 if signed else shared_zero_point(weight)
    full = channel_scales(weight, zero_point, codes_range)
    best_codes = np.zeros(flat.shape, np.int64)
    best_scales = full.copy()
    best_error = np.full(len(flat), np.inf)
    for factor in CLIP_FACTORS:
        scales = full * factor
        if rounding == "gptq":
            codes = gptq_round(flat, moments.covariance, scales, zero_point, codes_range)
        else:
            codes = np.clip(np.round(flat / scales[:, None]) + zero_point, *codes_range).astype(np.int64)
        error = output_error(flat, (codes - zero_point) * scales[:, None], moments.covariance)
        better = error < best_error
        best_codes[better], best_scales[better], best_error[better] = codes[better], scales[better], error[better]
    scales32 = best_scales.astype(np.float32)
    approx = (best_codes - zero_point) * scales32[:, None].astype(np.float64)
    # Bias correction: E[w x + b] = E[q x + b'] for the patches' mean.
    corrected = bias.astype(np.float64) + (flat - approx) @ moments.mean
    return StemCodes(
        best_codes.astype(np.int8 if signed else np.uint8).reshape(weight.shape),
        scales32,
        zero_point,
        corrected.astype(np.float32),
    )


def fit_prepared_stem(
    prepared: onnx.ModelProto, stem: onnx.NodeProto, batches, rounding: str = "gptq", signed: bool = False
) -> list[dict]:
    """Fit the stem of the prepared (BN-folded) network in place and return its per-channel weight overrides.

    The stem's float weights become exactly the values its codes stand for, so the quantiser's own
    rounding with the returned scales and zero point gives back those codes, and the activation
    ranges are calibrated on the stem as it will run; the bias takes the bias correction."""
    attributes = {a.name: helper.get_attribute_value(a) for a in stem.attribute}
    kernel, strides = list(attributes.get("kernel_shape", [])), list(attributes.get("strides", [1, 1]))
    if len(set(kernel)) != 1 or len(set(strides)) != 1 or any(attributes.get("pads", [0])) or len(stem.input) < 3:
        raise ValueError("the stem to fit must be a square, unpadded convolution with a bias")
    values = {tensor.name: tensor for tensor in prepared.graph.initializer}
    weight = numpy_helper.to_array(values[stem.input[1]])
    bias = numpy_helper.to_array(values[stem.input[2]])
    # The network's input codes are the rounded pixels: the moments of what the int8 stem sees.
    moments = patch_moments((np.clip(np.round(x), 0, CODES) for x in batches), kernel[0], strides[0])
    fitted = fit_stem(weight, bias, moments, rounding, signed)
    values[stem.input[1]].CopyFrom(numpy_helper.from_array(fitted.weights(), stem.input[1]))
    values[stem.input[2]].CopyFrom(numpy_helper.from_array(fitted.bias, stem.input[2]))
    return [
        {
            "quant_type": QuantType.QInt8 if signed else QuantType.QUInt8,
            "axis": 0,
            "scale": np.array(scale, np.float32),
            "zero_point": np.array(fitted.zero_point, np.int8 if signed else np.uint8),
        }
        for scale in fitted.scales
    ]
