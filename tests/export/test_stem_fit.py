"""The pixel-code stem's weight fit (siwnet.export.stem_fit): one zero point, GPTQ rounding, bias correction."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

from siwnet.export import stem_fit


def smooth_pictures(rng: np.random.Generator, count: int, side: int = 23) -> np.ndarray:
    """NCHW pixel codes 0 ... 255: blurred noise around a bright mean, neighbouring pixels correlated as in a road."""
    noise = rng.normal(0, 1, (count, 3, side + 4, side + 4))
    blurred = sum(noise[:, :, i : i + side, j : j + side] for i in range(5) for j in range(5)) / 5
    return np.clip(np.round(140 + 40 * blurred), 0, 255)


def direct_patches(x: np.ndarray, kernel: int, stride: int) -> np.ndarray:
    rows = []
    for frame in x:
        for top in range(0, x.shape[2] - kernel + 1, stride):
            for left in range(0, x.shape[3] - kernel + 1, stride):
                rows.append(frame[:, top : top + kernel, left : left + kernel].ravel())
    return np.array(rows)


def test_patch_moments_equal_the_patches_own_mean_and_covariance():
    x = smooth_pictures(np.random.default_rng(0), 4)
    moments = stem_fit.patch_moments([x[:2], x[2:]], kernel=7, stride=2)
    p = direct_patches(x, 7, 2)
    assert moments.count == len(p)
    assert np.allclose(moments.mean, p.mean(axis=0), atol=1e-6)
    assert np.allclose(moments.covariance, np.cov(p.T, bias=True), rtol=1e-5, atol=1e-3)


def test_the_shared_zero_point_follows_the_weights_and_keeps_every_weight_in_range():
    rng = np.random.default_rng(1)
    mostly_positive = rng.uniform(-0.1, 1.0, (16, 3, 7, 7))
    zero_point = stem_fit.shared_zero_point(mostly_positive)
    assert zero_point < 40  # 128 would leave almost half the codes unused
    scales = stem_fit.channel_scales(mostly_positive, zero_point)
    codes = mostly_positive.reshape(16, -1) / scales[:, None] + zero_point
    assert codes.min() >= -1e-9 and codes.max() <= 255 + 1e-9
    # With one channel of each sign, the middle is best.
    both = np.concatenate([mostly_positive, -mostly_positive])
    assert abs(stem_fit.shared_zero_point(both) - 128) <= 2


def test_gptq_rounding_lowers_the_output_error_of_correlated_pixels():
    rng = np.random.default_rng(2)
    moments = stem_fit.patch_moments([smooth_pictures(rng, 16)], kernel=7, stride=2)
    weight = rng.normal(0, 0.01, (8, 3, 7, 7))
    flat = weight.reshape(8, -1)
    errors = {}
    for rounding in ("nearest", "gptq"):
        fitted = stem_fit.fit_stem(weight, np.zeros(8), moments, rounding)
        assert fitted.codes.dtype == np.uint8 and fitted.scales.shape == (8,)
        approx = fitted.weights().reshape(8, -1).astype(np.float64)
        errors[rounding] = stem_fit.output_error(flat, approx, moments.covariance)
    # Measured: about a tenth of plain rounding's error on these pictures.
    assert np.all(errors["gptq"] < 0.5 * errors["nearest"])


def test_bias_correction_takes_the_mean_output_shift_of_the_rounding():
    """On a bright picture the rounding errors of 147 weights add up to a mean shift; the corrected
    bias brings the quantised stem's mean output back to the float stem's."""
    rng = np.random.default_rng(3)
    x = smooth_pictures(rng, 8)
    moments = stem_fit.patch_moments([x], kernel=7, stride=2)
    weight = rng.normal(0.004, 0.01, (8, 3, 7, 7))  # mostly positive, like a brightness channel
    bias = rng.normal(0, 0.1, 8)
    fitted = stem_fit.fit_stem(weight, bias, moments, "nearest")
    p = direct_patches(x, 7, 2)
    exact = p @ weight.reshape(8, -1).T + bias
    quantised = p @ fitted.weights().reshape(8, -1).astype(np.float64).T
    shift_uncorrected = np.abs((quantised + bias).mean(axis=0) - exact.mean(axis=0))
    shift_corrected = np.abs((quantised + fitted.bias).mean(axis=0) - exact.mean(axis=0))
    assert shift_uncorrected.max() > 1e-3
    assert np.all(shift_corrected < 1e-5)


def test_the_s8s8_stems_int8_codes_keep_the_zero_point_0_and_the_gain():
    """An S8S8 model's stem: int8 codes -127 ... 127 around the zero point 0 (symmetric, as onnxruntime
    quantises int8 weights), with the same rounding and bias correction."""
    rng = np.random.default_rng(5)
    moments = stem_fit.patch_moments([smooth_pictures(rng, 16)], kernel=7, stride=2)
    weight = rng.normal(0.002, 0.01, (8, 3, 7, 7))
    flat = weight.reshape(8, -1)
    errors = {}
    for rounding in ("nearest", "gptq"):
        fitted = stem_fit.fit_stem(weight, np.zeros(8), moments, rounding, signed=True)
        assert fitted.codes.dtype == np.int8 and fitted.zero_point == 0
        assert fitted.codes.min() >= -127 and fitted.codes.max() <= 127
        approx = fitted.weights().reshape(8, -1).astype(np.float64)
        errors[rounding] = stem_fit.output_error(flat, approx, moments.covariance)
    assert np.all(errors["gptq"] < 0.5 * errors["nearest"])


def test_flat_pictures_give_plain_rounding_not_an_error():
    """Pixels that never vary (a covariance of zeros) leave nothing to fit: the codes are the nearest ones."""
    flat_pictures = np.full((2, 3, 23, 23), 90.0)
    moments = stem_fit.patch_moments([flat_pictures], kernel=7, stride=2)
    weight = np.random.default_rng(6).normal(0, 0.01, (4, 3, 7, 7))
    gptq = stem_fit.fit_stem(weight, np.zeros(4), moments, "gptq")
    nearest = stem_fit.fit_stem(weight, np.zeros(4), moments, "nearest")
    assert np.array_equal(gptq.codes, nearest.codes)
    assert np.all(np.isfinite(gptq.bias))


def test_unknown_rounding_is_refused():
    moments = stem_fit.PatchMoments(np.zeros(147), np.eye(147), 1)
    with pytest.raises(ValueError, match="rounding"):
        stem_fit.fit_stem(np.ones((2, 3, 7, 7)), np.zeros(2), moments, "stochastic")


def stem_model(weight: np.ndarray, bias: np.ndarray, side: int) -> onnx.ModelProto:
    conv = helper.make_node("Conv", ["x", "w", "b"], ["y"], kernel_shape=[7, 7], strides=[2, 2])
    relu = helper.make_node("Relu", ["y"], ["out"])
    graph = helper.make_graph(
        [conv, relu],
        "stem",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 3, side, side])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, None)],
        [
            numpy_helper.from_array(weight.astype(np.float32), "w"),
            numpy_helper.from_array(bias.astype(np.float32), "b"),
        ],
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def test_the_quantiser_writes_the_fitted_codes_with_one_zero_point_and_its_kernels_keep_them(tmp_path):
    """onnxruntime's quantiser, given the fit's overrides, writes exactly the fitted codes with one
    zero point in every channel (what onnxruntime 1.15 ... 1.26 need for a U8U8 QLinearConv), and the
    int8 kernels compute the QDQ graph's own arithmetic."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    rng = np.random.default_rng(4)
    pictures = smooth_pictures(rng, 6, side=39).astype(np.float32)
    weight, bias = rng.normal(0.002, 0.01, (16, 3, 7, 7)), rng.normal(0, 0.1, 16)
    model = stem_model(weight, bias, 39)
    stem = model.graph.node[0]
    overrides = {
        "x": [{"scale": np.array(1.0, np.float32), "zero_point": np.array(0, np.uint8)}],
        "w": stem_fit.fit_prepared_stem(model, stem, [pictures[:3], pictures[3:]], "gptq"),
    }
    fitted_weight = numpy_helper.to_array(model.graph.initializer[0])
    onnx.save(model, tmp_path / "fitted.onnx")

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.batches = iter([{"x": pictures}])

        def get_next(self):
            return next(self.batches, None)

    quantize_static(
        str(tmp_path / "fitted.onnx"),
        str(tmp_path / "int8.onnx"),
        Reader(),
        quant_format=QuantFormat.QDQ,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        extra_options={"TensorQuantOverrides": overrides},
    )
    int8 = onnx.load(str(tmp_path / "int8.onnx"))
    values = {t.name: numpy_helper.to_array(t) for t in int8.graph.initializer}
    dequantise = next(n for n in int8.graph.node if n.op_type == "DequantizeLinear" and values[n.input[0]].ndim == 4)
    codes, scales, zero_points = (values[name] for name in dequantise.input)
    assert codes.dtype == np.uint8 and len(set(np.ravel(zero_points).tolist())) == 1
    dequantised = (codes.astype(np.float64) - np.ravel(zero_points)[0]) * scales[:, None, None, None]
    assert np.allclose(dequantised, fitted_weight, rtol=0, atol=1e-7)
    assert codes.max() == 255 or codes.min() == 0  # the codes use their range

    def run(level):
        options = ort.SessionOptions()
        options.graph_optimization_level = level
        session = ort.InferenceSession(int8.SerializeToString(), options, providers=["CPUExecutionProvider"])
        return session.run(None, {"x": pictures})[0]

    kernels, arithmetic = (
        run(ort.GraphOptimizationLevel.ORT_ENABLE_ALL),
        run(ort.GraphOptimizationLevel.ORT_DISABLE_ALL),
    )
    output_scale = float(np.max(arithmetic)) / 255
    assert np.max(np.abs(kernels - arithmetic)) <= 1.01 * output_scale  # at most one output code apart
