"""The model's self-test at load: its graph's hash and its known answers on this CPU.

A board does not say which kernels onnxruntime picked for it: int8 kernels that sum pairs
of products in 16 bits, a provider that computes in reduced precision, or a file whose
weights were changed after export all give other numbers with nothing to show for it.
The export therefore stores, in the model's metadata, the SHA-256 of its graph and a few
known answers: BEVs that a seeded, integer-only generator makes again bit for bit on any
CPU and numpy version (road-like textures at the activation frames' brightness and
contrast), with the fp32 model's outputs on them. Opening a model checks both, and
refuses a model whose answers here differ by more than the contract's limits (the int8
drift limits for a quantised model, a much tighter one for a float model).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from siwnet.model_contract import OUTPUT_NAMES, TRACK_OUTPUT_NAMES, ModelContractError
from siwnet.onnx_versions import ModelFileError, fields

if TYPE_CHECKING:
    import onnxruntime as ort

KNOWN_ANSWERS_KEY = "siwnet.known_answers"
GRAPH_SHA256_KEY = "siwnet.graph_sha256"
GENERATOR_VERSION = 1
# Largest |difference| from the fp32 outputs: the int8 export's drift limits for friction
# and for each bound, and for a float model what kernels of different CPUs change (1e-6)
# with a wide margin.
QUANTISED_LIMITS = {"friction": 0.01, "bounds": 0.02}
FLOAT_LIMITS = {"friction": 1e-3, "bounds": 1e-3}
# Per-channel (B, G, R) mean and standard deviation of BEVs of `siwnet synth` frames of the
# bundled camera, for exports that are given no frames.
ROAD_MEAN: tuple[int, ...] = (164, 155, 149)
ROAD_SPREAD: tuple[int, ...] = (56, 53, 52)
GRAPH_FIELD = 7  # ModelProto.graph in onnx.proto
# Outputs a model's known answers may cover: the contract's four, and a per-track model's track outputs.
ANSWERED_NAMES = OUTPUT_NAMES + TRACK_OUTPUT_NAMES


class SelfTestError(ModelContractError):
    """A model that fails its self-test here: altered after export, or wrong on this CPU/build."""


@dataclass(frozen=True)
class TextureSpec:
    """One known-answer BEV: a seed and the per-channel (B, G, R) mean and spread of its pixels."""

    seed: int
    mean: tuple[int, ...]  # three, as a model's metadata is checked to hold
    spread: tuple[int, ...]


# SplitMix64 (Steele et al. 2014): a counter-based generator of plain integer arithmetic, so
# every platform and numpy version gives the same numbers, unlike numpy's Generator streams.
# Counter-based also means any stretch of the stream can be drawn on its own: a texture is
# drawn in bands of rows, and a frame-sized one costs a band's work arrays, not the frame's.
def _splitmix64(seed: int, count: int, start: int = 0) -> np.ndarray:
    """Values start + 1 ... start + count of the stream of `seed`."""
    with np.errstate(over="ignore"):
        z = np.arange(start + 1, start + count + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        mixed: np.ndarray = z ^ (z >> np.uint64(31))
        return mixed


def _noise(
    seed: int, rows: int, cols: int, height: int, width: int, top: int = 0, bottom: int | None = None
) -> np.ndarray:
    """Values in [-128, 127] on a rows x cols grid, each cell a block of a height x width image;
    only the image's rows top ... bottom - 1 (default: all)."""
    bottom = height if bottom is None else bottom
    block_height, block_width = -(-height // rows), -(-width // cols)
    first, last = top // block_height, (bottom - 1) // block_height + 1  # the grid rows those rows lie in
    values = (_splitmix64(seed, (last - first) * cols, first * cols) >> np.uint64(56)).astype(np.int64) - 128
    grid = values.reshape(last - first, cols)
    # Each pixel takes its cell's value: grid[row // block_height, column // block_width].
    grid = grid[:, np.arange(width) // block_width] if block_width > 1 else grid[:, :width]
    rows_shown: np.ndarray = grid[np.arange(top, bottom) // block_height - first] if block_height > 1 else grid
    return rows_shown


BAND_PIXELS = 1 << 18  # pixels drawn at a time: about 2 MB per int64 work array, whatever the frame's size


def texture(spec: TextureSpec, shape: tuple[int, ...], out: np.ndarray | None = None) -> np.ndarray:
    """A road-like uint8 texture of `shape`, (H, W, 3) BGR or (H, W) one plane: streaks along
    the road, patches and grain. One plane takes the green channel's mean and spread.
    out: a uint8 array of `shape` to draw into (the result is then out itself)."""
    height, width = shape[:2]
    out = np.empty(shape, np.uint8) if out is None else out
    channels = range(3) if len(shape) == 3 else (1,)
    streaks = _noise(spec.seed + 2, 1, width, 1, width)  # one value per column, the same on every row
    band = max(1, BAND_PIXELS // width)
    for top in range(0, height, band):
        bottom = min(top + band, height)
        grain = _noise(spec.seed, height, width, height, width, top, bottom)
        patches = _noise(spec.seed + 1, 27, 27, height, width, top, bottom)
        mix = 4 * patches + 2 * streaks + 2 * grain  # integer weights: the same pixels everywhere
        for index, channel in enumerate(channels):
            tint = _noise(spec.seed + 3 + channel, 9, 9, height, width, top, bottom)
            # mix * 7 + tint has a standard deviation of about 2,520: divided by it, one of `spread`.
            value = np.clip(spec.mean[channel] + (mix * 7 + tint) * spec.spread[channel] // 2520, 0, 255)
            if len(shape) == 3:
                out[top:bottom, :, index] = value
            else:
                out[top:bottom] = value
    return out


def known_inputs(specs: list[TextureSpec], shape: tuple[int, ...]) -> np.ndarray:
    """The known answers' inputs, [N, *shape] uint8 (shape: a model input's without the batch)."""
    inputs = np.empty((len(specs), *shape), np.uint8)
    for spec, out in zip(specs, inputs):
        texture(spec, shape, out)
    return inputs


# Known inputs larger than this together (a baked model of a large camera takes whole frames)
# run one at a time, in one buffer: a 16384x16384 frame is 805 MB, three of them 2.4 GB.
MAX_BATCH_BYTES = 64 << 20


def known_outputs(
    session: ort.InferenceSession, specs: list[TextureSpec], names: Sequence[str] = OUTPUT_NAMES
) -> dict[str, np.ndarray]:
    """The session's outputs `names` (name -> [N]) on the known inputs of `specs`."""
    shape = input_shape(session)
    name = session.get_inputs()[0].name
    if len(specs) * int(np.prod(shape)) <= MAX_BATCH_BYTES:
        runs = [session.run(list(names), {name: known_inputs(specs, shape)})]
    else:
        buffer = np.empty((1, *shape), np.uint8)
        runs = [session.run(list(names), {name: texture(spec, shape, buffer[0])[None]}) for spec in specs]
    return {
        output: np.concatenate([np.asarray(run[index]).reshape(-1) for run in runs])
        for index, output in enumerate(names)
    }


def texture_specs(bevs: np.ndarray | None = None, quantised: bool = True) -> list[TextureSpec]:
    """The known-answer textures for a model: one at the brightness and contrast of BEVs it is
    meant for (per channel; without BEVs, of the bundled camera's synthetic roads), and for a
    quantised model two of bright, low-contrast snow: there the stem's products are largest,
    which is where 16-bit pair sums saturate (benchmarks/README.md). A float model has no
    such weak spot, so one answer (and the graph's hash) keeps its start-up cost low."""
    if bevs is None:
        mean, spread = ROAD_MEAN, ROAD_SPREAD
    else:
        pixels = np.asarray(bevs, np.float64).reshape(-1, 3)
        mean = tuple(int(round(v)) for v in pixels.mean(axis=0))
        spread = tuple(int(round(v)) for v in pixels.std(axis=0))
    tint = tuple(v - max(mean) for v in mean)  # the frames' colour cast, kept on the snow
    snow = [
        TextureSpec(seed, tuple(int(np.clip(level + t, 0, 255)) for t in tint), (25, 25, 25))
        for seed, level in ((2000, 190), (3000, 230))
    ]
    return [TextureSpec(1000, mean, spread)] + (snow if quantised else [])


def graph_sha256(model_bytes: bytes) -> str:
    """SHA-256 of the serialised graph (nodes and weights) inside a serialised ONNX model.

    The metadata lies outside the graph, so storing the hash there does not change it.
    """
    try:
        graphs = [value for field, value in fields(model_bytes) if field == GRAPH_FIELD]
    except ModelFileError as error:
        raise SelfTestError(f"not an ONNX model file ({error})") from None
    if len(graphs) != 1 or not isinstance(graphs[0], memoryview):
        raise SelfTestError("not an ONNX model file (no graph)")
    return hashlib.sha256(graphs[0]).hexdigest()


def answers_metadata(specs: list[TextureSpec], outputs: dict[str, np.ndarray]) -> str:
    """The KNOWN_ANSWERS_KEY value: the generator's inputs and the fp32 model's outputs on them."""
    return json.dumps(
        {
            "generator": GENERATOR_VERSION,
            "textures": [{"seed": s.seed, "mean": list(s.mean), "spread": list(s.spread)} for s in specs],
            "outputs": {name: [float(v) for v in outputs[name]] for name in ANSWERED_NAMES if name in outputs},
        },
        separators=(",", ":"),
    )


def read_answers(text: str, model_name: str) -> tuple[list[TextureSpec], dict[str, np.ndarray]]:
    try:
        data = json.loads(text)
        if data["generator"] != GENERATOR_VERSION:
            raise SelfTestError(
                f"{model_name}: known answers of generator {data['generator']!r}, this runtime "
                f"makes {GENERATOR_VERSION}; use a matching runtime or re-export the model"
            )
        specs = [
            TextureSpec(int(t["seed"]), tuple(int(v) for v in t["mean"]), tuple(int(v) for v in t["spread"]))
            for t in data["textures"]
        ]
        outputs = {
            name: np.asarray(data["outputs"][name], np.float64)
            for name in ANSWERED_NAMES
            if name in OUTPUT_NAMES or name in data["outputs"]
        }
    except SelfTestError:
        raise
    except (ValueError, KeyError, TypeError) as error:
        raise SelfTestError(
            f"{model_name}: metadata {KNOWN_ANSWERS_KEY} is unreadable ({type(error).__name__}); re-export the model"
        ) from None
    good = 0 < len(specs) <= 16 and all(len(s.mean) == len(s.spread) == 3 for s in specs)
    if not good or any(len(v) != len(specs) or not np.all(np.isfinite(v)) for v in outputs.values()):
        raise SelfTestError(f"{model_name}: metadata {KNOWN_ANSWERS_KEY} is malformed; re-export the model")
    return specs, outputs


def input_shape(session: ort.InferenceSession) -> tuple[int, ...]:
    """The model's one input's shape without the batch: (324, 324, 3) for a contract model."""
    return tuple(int(v) for v in session.get_inputs()[0].shape[1:])


def check_model(
    session: ort.InferenceSession,
    model_bytes: bytes,
    metadata: dict[str, str],
    quantised: bool,
    model_name: str,
    where: str,
) -> float:
    """Check the graph's hash and run the known answers; SelfTestError with the worst output.

    where: this CPU, onnxruntime version and provider, for the message. Returns the largest
    difference found, in units of its limit (1.0 is the limit).
    """
    if GRAPH_SHA256_KEY not in metadata or KNOWN_ANSWERS_KEY not in metadata:
        missing = GRAPH_SHA256_KEY if GRAPH_SHA256_KEY not in metadata else KNOWN_ANSWERS_KEY
        raise SelfTestError(
            f"{model_name}: no self-test in the model ({missing} missing): re-export it with "
            "this version's export, or skip the self-test for experiments"
        )
    if graph_sha256(model_bytes) != metadata[GRAPH_SHA256_KEY]:
        raise SelfTestError(
            f"{model_name}: the graph's SHA-256 differs from the one its export recorded: the "
            "weights or nodes were changed after export; use the file as exported"
        )
    specs, expected = read_answers(metadata[KNOWN_ANSWERS_KEY], model_name)
    present = {o.name for o in session.get_outputs()}
    uncovered = [name for name in expected if name not in present]
    if uncovered:
        raise SelfTestError(
            f"{model_name}: its known answers cover output(s) {', '.join(uncovered)}, which the graph "
            "lacks: the model was changed after export; use the file as exported"
        )
    # A per-track model's answers must cover its tracks: the hash does not cover the metadata, so
    # answers without them would leave the track outputs unchecked.
    unanswered = [name for name in TRACK_OUTPUT_NAMES if name in present and name not in expected]
    if unanswered:
        raise SelfTestError(
            f"{model_name}: its known answers do not cover its output(s) {', '.join(unanswered)}: the "
            "metadata was changed after export, or an export without them wrote it; re-export the model"
        )
    names = list(expected)
    found = known_outputs(session, specs, names)
    limits = QUANTISED_LIMITS if quantised else FLOAT_LIMITS
    worst, worst_text = 0.0, ""
    for name in names:
        if name.startswith("sigma"):
            continue  # the bounds carry sigma, as in the export's drift check
        limit = limits["friction" if name.startswith("friction") else "bounds"]
        difference = np.abs(np.asarray(found[name], np.float64) - expected[name])
        index = int(np.argmax(np.where(np.isfinite(difference), difference, np.inf)))
        ratio = math.inf if not np.isfinite(difference[index]) else float(difference[index]) / limit
        if ratio > worst:
            worst = ratio
            worst_text = (
                f"{name} of known answer {index + 1} is {float(found[name][index]):.4f}, expected "
                f"{expected[name][index]:.4f} (difference {float(difference[index]):.4f}, limit {limit:g})"
            )
    if worst > 1.0:
        advice = (
            "the int8 kernels here do not keep the model's contract: run the fp32 model, or an int8 model "
            "exported by this version"
            if quantised
            else "this build or provider computes other numbers "
            "than the export's: use the CPU provider, or another onnxruntime build"
        )
        raise SelfTestError(f"{model_name}: fails its known-answer self-test on {where}: {worst_text}; {advice}")
    return worst
