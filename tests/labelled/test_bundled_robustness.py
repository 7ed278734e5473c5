"""The bundled fp32 model under the benign camera changes of `siwnet robustness`, held to what it measured.

Measured on 60 fresh synthetic frames (seeds 41-43, models/MODEL_CARD.md): p99 |friction change| JPEG q75
0.003-0.008, noise sigma 3 0.007, shake 2 px 0.007-0.013 (the goal, 0.02, met); JPEG q40 0.037-0.057,
exposure x0.9 0.039-0.050, x1.1 0.027-0.045, blur 1 px 0.019-0.045 (the goal not met: held to a bound a
regression would cross). On the example frames the same bounds hold with room.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from siwnet.labelled import robustness
from siwnet.labelled.labels import read_labels
from siwnet.models import DEFAULT_MODEL
from siwnet.runtime.estimator import FrictionEstimator

REPO = Path(__file__).resolve().parents[2]
MET = {("jpeg", 75.0): 0.02, ("noise", 3.0): 0.02, ("shake", 2.0): 0.02}
NOT_YET = {("jpeg", 40.0): 0.08, ("exposure", 0.9): 0.08, ("exposure", 1.1): 0.08, ("blur", 1.0): 0.08}


@pytest.mark.slow
def test_benign_changes_move_the_bundled_models_friction_little():
    estimator = FrictionEstimator(DEFAULT_MODEL, REPO / "examples/camera.yaml", decode="full")
    kinds: dict[str, tuple[float, ...]] = {}
    for kind, severity in [*MET, *NOT_YET]:
        kinds[kind] = (*kinds.get(kind, ()), severity)
    result = robustness.run(estimator, read_labels(REPO / "examples/labels.csv"), kinds, seed=1)
    assert result.frames == 8
    rows = {(row.kind, row.severity): row for row in result.rows}
    for key, bound in {**MET, **NOT_YET}.items():
        assert rows[key].refused == 0 and rows[key].change_p99 <= bound, (key, rows[key].change_p99)
