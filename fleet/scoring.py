"""FrameScorer: the stateful callable class Ray Data runs on its actors.

Each actor holds one FrictionEstimator (one onnxruntime session on one intra-op thread:
an actor is one CPU's worth of work, and Ray places as many actors as there are CPUs).
A call gets a batch of (image, location) rows and returns one result row per input, scored
by siwnet-infer's own task function (`run_task`), so a fleet row is the row siwnet-infer
writes for the same frame: the same numbers, the same error reasons.

The model travels as bytes and the calibration as an object, so a cluster's workers need
only reach the frames, not the files given on the driver's command line. Under a trust
policy both travel as the files' bytes with their signatures, and each actor checks them
again before its session opens (what reached the actor is then what was signed).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from siwnet.batch.frame_timeout import FrameTimeout
from siwnet.batch.pipeline import FrameResult, run_task
from siwnet.batch.results import FIELDS, ResultRow
from siwnet.calibration.calibration import Calibration, CalibrationError
from siwnet.calibration.reading import calibration_from_text
from siwnet.fleet.inputs import read_input
from siwnet.runtime.estimate import NUMBER_FIELDS, Estimate
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings
from siwnet.trust import SignedFile, TrustPolicy, UntrustedFileError


class FrameScorer:
    """Ray Data callable class: rows {image, location} -> rows with siwnet-infer's result columns."""

    def __init__(
        self,
        model: bytes | SignedFile,
        calibration: Calibration | SignedFile,
        decode: str = "auto",
        max_pixels: int | None = None,
        batch: int = 1,
        provider: str = "cpu",
        self_test: bool = True,
        frame_timeout: float | None = None,
        trust: TrustPolicy | None = None,
    ):
        options = {} if max_pixels is None else {"max_pixels": max_pixels}
        model, calibration = checked_inputs(model, calibration, trust)
        with model_file(model) as path:
            self.estimator = FrictionEstimator(
                path,
                calibration,
                provider=provider,
                settings=SessionSettings(intra_op_threads=1),
                decode=decode,
                self_test=self_test,
                **options,
            )
        self.batch = batch
        # A model run over its limit is stopped and its frames get error rows, as in siwnet-infer.
        self.frame_timeout = FrameTimeout(frame_timeout) if frame_timeout else None

    def __call__(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        task = list(zip((str(name) for name in rows["image"]), (str(location) for location in rows["location"])))
        results: list[FrameResult] = []
        for start in range(0, len(task), self.batch):
            results += run_task(
                self.estimator, task[start : start + self.batch], read=read_input, frame_timeout=self.frame_timeout
            )
        return result_columns([result_row(result) for result in results])


def checked_inputs(
    model: bytes | SignedFile, calibration: Calibration | SignedFile, trust: TrustPolicy | None
) -> tuple[bytes, Calibration]:
    """The model's bytes and the calibration, checked against the policy on this actor (UntrustedFileError)."""
    if trust is None:
        if isinstance(model, SignedFile) or isinstance(calibration, SignedFile):
            raise TypeError("signed files come with the policy that checks them")
        return model, calibration
    if not isinstance(model, SignedFile):
        raise UntrustedFileError("model: sent to the actor without its signature, under a trust policy")
    data = trust.check(model, "model")
    if isinstance(calibration, SignedFile):
        text = trust.check(calibration, "camera file")
        try:
            calibration = calibration_from_text(text.decode("utf-8"), calibration.name)
        except UnicodeDecodeError:
            raise CalibrationError(f"{calibration.name}: is not UTF-8 text; expected a YAML file") from None
    return data, calibration


@contextlib.contextmanager
def model_file(model: bytes) -> Iterator[Path]:
    """A path that onnxruntime opens the model by, for as long as the session takes to open.

    Ray ends an actor's process without running its finalisers, so nothing may be left on
    disk for the process to clean up: on Linux the model lives in an anonymous memory file
    (memfd), which the kernel frees with the process; elsewhere a temporary file is
    removed as soon as the session holds the model.
    """
    if sys.platform == "linux" and hasattr(os, "memfd_create"):
        descriptor = os.memfd_create("siwnet-fleet-model", os.MFD_CLOEXEC)
        try:
            with open(descriptor, "wb", closefd=False) as file:
                file.write(model)
            yield Path(f"/proc/self/fd/{descriptor}")
        finally:
            os.close(descriptor)
        return
    handle, name = tempfile.mkstemp(prefix="siwnet-fleet-", suffix=".onnx")
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(model)
        yield Path(name)
    finally:
        os.unlink(name)


def result_row(result: FrameResult) -> ResultRow:
    return ResultRow.ok(result.name, result.estimate) if result.ok else ResultRow.failed(result.name, result.error)


def result_columns(rows: list[ResultRow]) -> dict[str, np.ndarray]:
    """Rows as columns: strings as objects, numbers as float64 with NaN where a row has none."""
    columns = {
        "image": np.array([row.name for row in rows], dtype=object),
        "status": np.array([row.status for row in rows], dtype=object),
        "error": np.array([row.error for row in rows], dtype=object),
    }
    numbers = [row.numbers() for row in rows]
    for name in NUMBER_FIELDS:
        columns[name] = np.array([np.nan if n[name] is None else n[name] for n in numbers], dtype=np.float64)
    return {name: columns[name] for name in FIELDS}


def rows_from_columns(columns: dict) -> list[ResultRow]:
    """The inverse of result_columns, on the driver."""
    rows = []
    for index in range(len(columns["image"])):
        name = str(columns["image"][index])
        if str(columns["status"][index]) != "ok":
            rows.append(ResultRow.failed(name, str(columns["error"][index] or "")))
            continue
        rows.append(ResultRow.ok(name, Estimate(*(float(columns[field][index]) for field in NUMBER_FIELDS))))
    return rows
