"""Before --resume continues a file: are its rows the kind this run writes, fused or not?

A results file does not say whether its rows were fused along the drive or which model
wrote them, and a resumed run that writes the other kind after them gives a file of mixed
rows that all read `ok`. So a few of the kept rows are computed again: a run without fusion
must find the same numbers, a fused run must not (a fused row that follows an ok frame of
its drive differs from the frame's own estimate: its sigma is narrower).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from siwnet.regular_files import OutputError
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.text_escape import escape_text

CHECKED_ROWS = 4
TOLERANCE = 1e-4  # well above float32 noise across batch sizes and CPUs; fusion moves a row by more


class ResumeMismatchError(OutputError):
    """The file's rows are not the kind this run writes; `fused` is whether this run fuses."""

    def __init__(self, message: str, fused: bool):
        super().__init__(message)
        self.fused = fused


def check_resumable(
    estimator: FrictionEstimator,
    rows: list[dict[str, str]],
    paths: dict[str, Path],
    source: str,
    fused_after: Callable[[list[dict[str, str]]], list[dict[str, str]]] | None = None,
) -> None:
    """ResumeMismatchError when the kept ok rows of `rows` (the file's rows, as read_rows gives them)
    are not what this run writes.

    Without fusion (fused_after None) the last CHECKED_ROWS ok rows must be the frames' own
    estimates. With fusion, fused_after(rows) names the rows that a fused run changes (an ok
    row after an ok frame of its drive); if the last CHECKED_ROWS of them all equal the
    frames' own estimates, the file was not written fused.
    """
    ok = [row for row in rows if row["status"] == "ok" and row["image"] in paths]
    candidates = ok if fused_after is None else fused_after(rows)
    checked = candidates[-CHECKED_ROWS:]
    if not checked:
        return
    differing, compared = [], 0
    for row in checked:
        try:
            own = estimator.estimate_file(paths[row["image"]])
        except ValueError:
            continue  # the frame cannot be read now: its kept row stays as it is
        if not own.valid:
            continue
        compared += 1
        if any(
            not math.isclose(float(row[name]), getattr(own, name), abs_tol=TOLERANCE)
            for name in ("friction", "sigma", "lower", "upper")
        ):
            differing.append((row, own))
    if fused_after is None and differing:
        row, own = differing[0]
        raise ResumeMismatchError(
            f"{source}: its rows are not the frames' own estimates by this model (e.g. {escape_text(row['image'])}: "
            f"friction {float(row['friction']):.4f} in the file, {own.friction:.4f} now), so they were fused along "
            "the drive or written by another model or settings; it is left as it was",
            fused=False,
        )
    if fused_after is not None and compared and not differing:
        raise ResumeMismatchError(
            f"{source}: its rows are the frames' own estimates, not fused along the drive (e.g. "
            f"{escape_text(checked[-1]['image'])}), so it was written without fusion; it is left as it was",
            fused=True,
        )
