"""The corruption benchmark as a picture: |friction change| against severity, one panel per kind (OpenCV drawing).

In each panel the p99 change is the thick line, the p50 the thin one, the dashed grey line
the 0.02 that benign changes are held to; a red mark under a severity says that frames
were refused there, a coverage below the clean coverage by more than 0.03 is printed in red.
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np

from siwnet.labelled.robustness import Result, Row

PANEL_W, PANEL_H, COLUMNS = 300, 210, 4
LEFT, RIGHT, TOP, BOTTOM = 46, 12, 28, 40
BENIGN_LIMIT = 0.02
COVERAGE_MARGIN = 0.03


def draw(result: Result) -> np.ndarray:
    """The plot as a BGR image."""
    kinds = list(dict.fromkeys(row.kind for row in result.rows))
    rows_of = {kind: [row for row in result.rows if row.kind == kind] for kind in kinds}
    top = max([r.change_p99 or 0.0 for r in result.rows] + [BENIGN_LIMIT * 2])
    y_max = _nice(top)
    count_rows = max(1, math.ceil(len(kinds) / COLUMNS))
    image = np.full((count_rows * PANEL_H + 30, COLUMNS * PANEL_W, 3), 255, np.uint8)
    cv2.putText(
        image,
        f"|friction change| vs clean, {result.frames} frames: p99 thick, p50 thin; "
        f"clean coverage {result.clean.coverage or 0:.3f}",
        (8, 20),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    for number, kind in enumerate(kinds):
        x0, y0 = (number % COLUMNS) * PANEL_W, 30 + (number // COLUMNS) * PANEL_H
        _panel(image, x0, y0, kind, rows_of[kind], y_max, result.clean.coverage or 0.0)
    return image


def _nice(value: float) -> float:
    for step in (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0):
        if value <= step:
            return step
    return 1.0


def _panel(
    image: np.ndarray, x0: int, y0: int, kind: str, rows: list[Row], y_max: float, clean_coverage: float
) -> None:
    black, grey = (0, 0, 0), (170, 170, 170)
    left, right, top, bottom = x0 + LEFT, x0 + PANEL_W - RIGHT, y0 + TOP, y0 + PANEL_H - BOTTOM
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(image, kind, (left, y0 + 18), font, 0.5, black, 1, cv2.LINE_AA)
    cv2.rectangle(image, (left, top), (right, bottom), black, 1)

    def y_of(value: float) -> int:
        return round(bottom - (bottom - top) * min(value, y_max) / y_max)

    for tick in (0.0, y_max / 2, y_max):
        cv2.putText(image, f"{tick:.2f}", (x0 + 4, y_of(tick) + 4), font, 0.35, black, 1, cv2.LINE_AA)
    limit = y_of(BENIGN_LIMIT)
    for x in range(left, right, 8):
        cv2.line(image, (x, limit), (min(x + 4, right), limit), grey, 1)
    span = max(len(rows) - 1, 1)
    xs = [round(left + 14 + (right - left - 28) * i / span) for i in range(len(rows))]
    for quantile, thickness in (("change_p99", 2), ("change_p50", 1)):
        points = [(x, y_of(getattr(row, quantile))) for x, row in zip(xs, rows) if getattr(row, quantile) is not None]
        for a, b in itertools.pairwise(points):
            cv2.line(image, a, b, (160, 60, 0), thickness, cv2.LINE_AA)
        for point in points:
            cv2.circle(image, point, 2 + thickness, (160, 60, 0), -1, cv2.LINE_AA)
    for x, row in zip(xs, rows):
        cv2.putText(image, f"{row.severity:g}", (x - 10, bottom + 14), font, 0.35, black, 1, cv2.LINE_AA)
        covered = row.coverage
        colour = (0, 0, 200) if covered is not None and covered < clean_coverage - COVERAGE_MARGIN else black
        cv2.putText(
            image,
            "-" if covered is None else f"{covered:.2f}",
            (x - 12, bottom + 28),
            font,
            0.33,
            colour,
            1,
            cv2.LINE_AA,
        )
        if row.refused:
            cv2.putText(image, f"R{row.refused}", (x - 10, top + 12), font, 0.35, (0, 0, 200), 1, cv2.LINE_AA)


def write(result: Result, path: str) -> None:
    """The plot as a PNG file (OSError when it cannot be written)."""
    ok, data = cv2.imencode(".png", draw(result))
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    with open(path, "wb") as stream:
        stream.write(data.tobytes())
