"""The model and calibration a deployment command runs: the bundled defaults, or the files given.

siwnet-infer, siwnet-stream and siwnet fleet resolve `--model/--int8/--calib/--provider` the same
way here, so all refuse a missing or mismatched file with the same one line.
"""

from __future__ import annotations

from pathlib import Path

from siwnet.calibration.calibration import CalibrationError
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.options import UsageError
from siwnet.model_contract import ModelContractError
from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import ProviderError, SessionSettings
from siwnet.trust import TrustError, TrustPolicy, UntrustedFileError


def open_estimator(
    model: Path | None,
    int8: bool,
    calibration: Path | None,
    provider: str,
    threads: int,
    decode: str,
    max_pixels: int,
    self_test: bool = True,
    trust: TrustPolicy | None = None,
) -> FrictionEstimator:
    """A FrictionEstimator of the given or bundled model and camera; UsageError with the reason otherwise
    (under a trust policy: also for a file without a valid signature by a trusted key)."""
    if model is None:
        model = Path(DEFAULT_INT8_MODEL if int8 else DEFAULT_MODEL)
        if not model.is_file():
            which = "int8 model" if int8 else "default model"
            raise UsageError(f"the bundled {which} {model} is not installed; give a model with --model FILE")
    # A baked model has its own camera; the bundled one serves plain models given no --calib.
    fallback = Path(DEFAULT_CAMERA) if calibration is None else None
    try:
        estimator = FrictionEstimator(
            model,
            calibration,
            provider=provider,
            settings=SessionSettings(intra_op_threads=threads),
            decode=decode,
            max_pixels=max_pixels,
            fallback_calibration=fallback,
            self_test=self_test,
            trust=trust,
        )
    except (ModelContractError, CalibrationError, ProviderError, UntrustedFileError, TrustError) as error:
        raise UsageError(str(error)) from None
    return estimator
