"""The int8 gate: drift of a quantised model from its fp32 model on held-out frames, with a bound for new frames.

Every int8 model is written only through this gate (`siwnet export --quantize`,
deploy/int8_model.py and so `make demo-int8`). It refuses to judge on too little
evidence: at least MIN_HELDOUT_FRAMES held-out frames, showing every road state and every
lighting of the synthetic scenes (their metadata.jsonl says which), at least
MIN_FRAMES_PER_CONDITION of each. On them it measures, both models run by onnxruntime on
the same BEVs, the 99th percentile of |friction difference| and of |bound difference| (the
larger of lower and upper) and, for each, an upper confidence bound on that percentile for
frames the gate never saw: the CONFIDENCE quantile of the p99 over BOOTSTRAP_RESAMPLES
resamples of the frames (seeded, so the same frames give the same bound). A model passes
when the bounds, not only the measured p99, keep the limits (friction 0.01, bounds 0.02)
and, where the frames have labels, its MAE changes by at most 0.005. A per-track model's
track outputs are held to the same p99 limits, each track on its own (the fp32 and int8
models must both have them or both lack them). The figures go into the model's metadata
(DRIFT_KEY), the tracks' under "tracks".
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from siwnet.export import ExportError
from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES, TRACK_NAMES, TRACK_OUTPUT_NAMES
from siwnet.runtime.known_answers import QUANTISED_LIMITS
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.synth.scene import LIGHTINGS, SURFACE_STATES

# The same limits hold each of the model's known answers on every CPU it runs on.
FRICTION_P99_LIMIT = QUANTISED_LIMITS["friction"]
BOUND_P99_LIMIT = QUANTISED_LIMITS["bounds"]
MAE_CHANGE_LIMIT = 0.005
MIN_HELDOUT_FRAMES = 200
MIN_FRAMES_PER_CONDITION = 5
BOOTSTRAP_RESAMPLES = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0
DRIFT_KEY = "siwnet.int8_drift_p99"
BATCH = 8


class HeldOutFramesError(ExportError):
    """Held-out frames too few, or not showing every road state and lighting, to support the gate's promise."""


@dataclass(frozen=True)
class Conditions:
    """What each held-out frame shows: its road state and its lighting (from the frames' metadata)."""

    road_states: tuple[str, ...]
    lightings: tuple[str, ...]

    def counts(self) -> tuple[dict[str, int], dict[str, int]]:
        states, lightings = Counter(self.road_states), Counter(self.lightings)
        return {s: states.get(s, 0) for s in SURFACE_STATES}, {light: lightings.get(light, 0) for light in LIGHTINGS}


def check_held_out(frames: int, conditions: Conditions | None, what: str = "held-out frames") -> None:
    """HeldOutFramesError unless there are enough frames and every state and lighting is among them."""
    if frames < MIN_HELDOUT_FRAMES:
        raise HeldOutFramesError(
            f"{what}: {frames} frames, the int8 gate needs at least {MIN_HELDOUT_FRAMES} to bound the drift on frames "
            "it never saw; give more held-out frames (a set of their own, or more activation frames, a quarter of "
            "which are held out)"
        )
    if conditions is None:
        raise HeldOutFramesError(
            f"{what}: no metadata.jsonl says which road state and lighting each frame shows, so the int8 gate cannot "
            f"check that they cover every state ({', '.join(SURFACE_STATES)}) and lighting ({', '.join(LIGHTINGS)}); "
            "give frames made by siwnet synth, or a metadata.jsonl beside the labels with image, road_state and "
            "lighting.kind for each frame"
        )
    if len(conditions.road_states) != frames:
        raise HeldOutFramesError(f"{what}: {len(conditions.road_states)} metadata records for {frames} frames")
    states, lightings = conditions.counts()
    short = [f"{name} {count}" for name, count in (states | lightings).items() if count < MIN_FRAMES_PER_CONDITION]
    if short:
        raise HeldOutFramesError(
            f"{what}: too few frames of {', '.join(short)} (the int8 gate needs at least {MIN_FRAMES_PER_CONDITION} of "
            "every road state and every lighting); give held-out frames that show them all"
        )


def p99_upper_bound(
    difference: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> float:
    """Upper confidence bound on the 99th percentile of |difference|: the `confidence` quantile of the
    p99 over bootstrap resamples of the frames (inf for a NaN anywhere: never a small difference)."""
    difference = np.abs(np.asarray(difference, np.float64))
    if not np.all(np.isfinite(difference)):
        return float("inf")
    rng = np.random.default_rng(seed)
    resampled = [
        np.percentile(difference[rng.integers(0, len(difference), (100, len(difference)))], 99, axis=1)
        for _ in range(resamples // 100)
    ]
    return float(np.quantile(np.concatenate(resampled), confidence))


@dataclass(frozen=True)
class DriftReport:
    frames: int
    friction_p99: float  # 99th percentile of |int8 - fp32| friction
    sigma_p99: float  # informative: sigma has no limit of its own, the bounds carry it
    lower_p99: float
    upper_p99: float
    mae_fp32: float | None  # None without labels
    mae_int8: float | None
    friction_p99_bound: float = float("inf")  # upper confidence bounds of the p99s for new frames
    bounds_p99_bound: float = float("inf")
    coverage: dict[str, dict[str, int]] = field(default_factory=dict)  # road states and lightings: frame counts
    # A per-track model's tracks: name -> {"friction", "friction_bound", "bounds", "bounds_bound"}, as above.
    tracks: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def bound_p99(self) -> float:
        return max(self.lower_p99, self.upper_p99)

    @property
    def mae_change(self) -> float | None:
        return None if self.mae_fp32 is None or self.mae_int8 is None else self.mae_int8 - self.mae_fp32

    @property
    def ok(self) -> bool:
        within = self.friction_p99_bound <= FRICTION_P99_LIMIT and self.bounds_p99_bound <= BOUND_P99_LIMIT
        tracks_within = all(
            t["friction_bound"] <= FRICTION_P99_LIMIT and t["bounds_bound"] <= BOUND_P99_LIMIT
            for t in self.tracks.values()
        )
        return within and tracks_within and (self.mae_change is None or abs(self.mae_change) <= MAE_CHANGE_LIMIT)

    def describe(self) -> str:
        text = (
            f"on {self.frames} held-out frames: p99 |friction diff| {self.friction_p99:.4f}, {CONFIDENCE:.0%} bound "
            f"{self.friction_p99_bound:.4f} (limit {FRICTION_P99_LIMIT}); p99 |bound diff| lower {self.lower_p99:.4f} "
            f"upper {self.upper_p99:.4f}, {CONFIDENCE:.0%} bound {self.bounds_p99_bound:.4f} "
            f"(limit {BOUND_P99_LIMIT}); "
            f"p99 |sigma diff| {self.sigma_p99:.4f}"
        )
        for name, track in self.tracks.items():
            text += (
                f"; {name} track: p99 |friction diff| {track['friction']:.4f}, bound {track['friction_bound']:.4f}, "
                f"p99 |bound diff| {track['bounds']:.4f}, bound {track['bounds_bound']:.4f}"
            )
        if self.mae_change is None:
            return text + "; MAE change not checked (no labels: the held-out frames are a folder of images)"
        return (
            text + f"; MAE {self.mae_fp32:.4f} -> {self.mae_int8:.4f} (change {self.mae_change:+.4f}, "
            f"limit {MAE_CHANGE_LIMIT})"
        )

    def metadata(self) -> str:
        """The DRIFT_KEY value: the measured p99s, their bounds, and the evidence behind them."""
        return json.dumps(
            {
                "friction": round(self.friction_p99, 6),
                "friction_bound": round(self.friction_p99_bound, 6),
                "bounds": round(self.bound_p99, 6),
                "bounds_bound": round(self.bounds_p99_bound, 6),
                "frames": self.frames,
                "confidence": CONFIDENCE,
                "resamples": BOOTSTRAP_RESAMPLES,
                "coverage": self.coverage,
            }
            | (
                {"tracks": {name: {k: round(v, 6) for k, v in t.items()} for name, t in self.tracks.items()}}
                if self.tracks
                else {}
            ),
            separators=(",", ":"),
        )


def predict(model, bevs: np.ndarray) -> dict[str, np.ndarray]:
    """The contract's outputs, and a per-track model's track outputs, of a model (proto or file) on the BEVs."""
    data = model.SerializeToString() if hasattr(model, "SerializeToString") else model
    session = open_session(data, SessionSettings(intra_op_threads=2))
    present = {o.name for o in session.get_outputs()}
    names = [*OUTPUT_NAMES, *(name for name in TRACK_OUTPUT_NAMES if name in present)]
    parts = [session.run(names, {INPUT_NAME: bevs[start : start + BATCH]}) for start in range(0, len(bevs), BATCH)]
    return {name: np.concatenate([p[k] for p in parts]).astype(np.float64) for k, name in enumerate(names)}


def p99(values: np.ndarray) -> float:
    """99th percentile of |differences|; a NaN from either model is a failure, never a small difference."""
    return float("inf") if not np.all(np.isfinite(values)) else float(np.percentile(values, 99))


def track_drift(difference: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Each track's p99s and their bounds, as for the whole-ROI outputs (empty for a whole-ROI model)."""
    tracks = {}
    for name in TRACK_NAMES:
        if f"friction_{name}" not in difference:
            continue
        friction = difference[f"friction_{name}"]
        bounds = np.maximum(difference[f"lower_{name}"], difference[f"upper_{name}"])
        tracks[name] = {
            "friction": p99(friction),
            "friction_bound": p99_upper_bound(friction),
            "bounds": p99(bounds),
            "bounds_bound": p99_upper_bound(bounds),
        }
    return tracks


def measure_drift(
    fp32_model,
    int8_model,
    bevs: np.ndarray,
    friction_target: np.ndarray | None = None,
    conditions: Conditions | None = None,
) -> DriftReport:
    """Both models (ONNX protos or paths) on the same uint8 BEVs [N, S, S, 3]; HeldOutFramesError
    before anything runs when the frames cannot support the gate (check_held_out)."""
    check_held_out(len(bevs), conditions)
    assert conditions is not None
    reference, quantised = predict(fp32_model, bevs), predict(int8_model, bevs)
    if set(reference) != set(quantised):
        only = sorted(set(reference) ^ set(quantised))
        raise ExportError(
            f"the int8 and fp32 models do not have the same outputs ({', '.join(only)} in one only): "
            "quantise the fp32 model the int8 one is compared with"
        )
    difference = {name: np.abs(quantised[name] - reference[name]) for name in reference}

    mae_fp32 = mae_int8 = None
    if friction_target is not None:
        target = np.asarray(friction_target, np.float64)
        mae_fp32 = float(np.mean(np.abs(reference["friction"] - target)))
        mae_int8 = float(np.mean(np.abs(quantised["friction"] - target)))
    states, lightings = conditions.counts()
    return DriftReport(
        len(bevs),
        p99(difference["friction"]),
        p99(difference["sigma"]),
        p99(difference["lower"]),
        p99(difference["upper"]),
        mae_fp32,
        mae_int8,
        p99_upper_bound(difference["friction"]),
        p99_upper_bound(np.maximum(difference["lower"], difference["upper"])),
        {"road_state": states, "lighting": lightings},
        track_drift(difference),
    )


def stamp_drift(model, report: DriftReport) -> None:
    """The gate's figures in the model's metadata (before the self-test, which is stamped last)."""
    kept = [(p.key, p.value) for p in model.metadata_props if p.key != DRIFT_KEY]
    del model.metadata_props[:]
    for key, value in kept + [(DRIFT_KEY, report.metadata())]:
        model.metadata_props.add(key=key, value=value)
