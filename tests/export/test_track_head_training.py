"""The track point head's friction balance: rare low-friction tracks weigh as much as the many dry ones."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from siwnet.training.track_head import TrackHeads, friction_balance, predict, train_point  # noqa: E402


def test_friction_balance_weighs_each_tenth_alike():
    friction = np.array([0.95] * 8 + [0.15] * 2)
    weights = friction_balance(friction).numpy()
    assert weights.mean() == pytest.approx(1.0)
    assert weights[:8].sum() == pytest.approx(weights[8:].sum())  # each occupied tenth weighs the same in all
    assert weights[9] == pytest.approx(4 * weights[0])


def test_balanced_training_reads_the_rare_wet_tracks_better():
    """One track in ten wet: unbalanced L1 fitting reads the wet ones as dry; balanced, their error
    shrinks to well under half, at some cost on the dry ones, and the two groups' mean error falls."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    weights = np.zeros((2, 11))
    weights[0, 2:4], weights[1, 7:9] = 0.5, 0.5

    def frames(count: int) -> tuple[np.ndarray, np.ndarray]:
        wet = rng.random((count, 2)) < 0.1
        columns = rng.normal(0.5, 0.3, (count, 512, 11)).astype(np.float32)
        columns[:, :4, 2:4] += 0.6 * wet[:, 0, None, None]  # a faint cue of the wet left track
        columns[:, :4, 7:9] += 0.6 * wet[:, 1, None, None]
        return columns, np.where(wet, 0.25, 0.9)

    (train_columns, train_target), (test_columns, test_target) = frames(400), frames(400)
    error = {}
    for balance in (False, True):
        torch.manual_seed(0)
        heads = TrackHeads(weights)
        train_point(heads, train_columns, train_target, balance=balance)
        friction, _ = predict(heads, test_columns)
        wet = test_target < 0.5
        error[balance] = (
            float(np.mean(np.abs(friction - test_target)[wet])),
            float(np.mean(np.abs(friction - test_target)[~wet])),
        )
    assert error[True][0] < 0.5 * error[False][0]
    assert sum(error[True]) < sum(error[False])  # the mean error over wet and dry tracks, each group alike
