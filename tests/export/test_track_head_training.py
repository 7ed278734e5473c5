"""The track point head's friction balance: rare low-friction tracks weigh as much as the many dry ones."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from siwnet.training.track_head import TrackHeads, friction_balance, predict, train_point  # noqa: E402


def two_tracks() -> np.ndarray:
    """Column weights [2, 11] of two tracks: columns 2-3 the left one, 7-8 the right."""
    weights = np.zeros((2, 11))
    weights[0, 2:4], weights[1, 7:9] = 0.5, 0.5
    return weights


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
    weights = two_tracks()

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


def split_frames(rng, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Columns [N, 512, 11] of two tracks with a cue of a wet track; three frames in ten a split."""
    weights = two_tracks()
    wet = np.zeros((count, 2), bool)
    split = rng.random(count) < 0.3
    wet[split, rng.integers(0, 2, count)[split]] = True
    columns = rng.normal(0.5, 0.3, (count, 512, 11)).astype(np.float32)
    columns[:, :4, 2:4] += wet[:, 0, None, None]
    columns[:, :4, 7:9] += wet[:, 1, None, None]
    return weights, columns, np.where(wet, 0.3, 0.9)


def test_the_gap_term_reads_the_split_frames_gap_better():
    """Split detection reads f_left - f_right: with the gap term its error on split frames shrinks."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(1)
    weights, train_columns, train_target = split_frames(rng, 400)
    _, test_columns, test_target = split_frames(rng, 400)
    split = test_target[:, 0] != test_target[:, 1]
    error = {}
    for gap in (0.0, 1.0):
        torch.manual_seed(0)
        heads = TrackHeads(weights)
        train_point(heads, train_columns, train_target, gap=gap)
        friction, _ = predict(heads, test_columns)
        estimated, true = friction[:, 0] - friction[:, 1], test_target[:, 0] - test_target[:, 1]
        error[gap] = float(np.mean(np.abs(estimated - true)[split]))
    assert error[1.0] < 0.7 * error[0.0]  # 0.12 against 0.21 when written


def test_the_anchor_holds_the_head_near_its_start():
    torch.set_num_threads(1)
    weights, columns, target = split_frames(np.random.default_rng(2), 200)
    moved = {}
    for anchor in (0.0, 100.0):
        torch.manual_seed(0)
        heads = TrackHeads(weights)
        start = heads.point[0].weight.detach().clone()
        train_point(heads, columns, target, anchor=anchor)
        moved[anchor] = float(torch.linalg.norm(heads.point[0].weight.detach() - start))
    assert moved[100.0] < 0.5 * moved[0.0]  # 0.2 against 1.1 when written


def symmetric_cue_frames(rng, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Columns whose wet tracks move along one direction of the 512 features, forwards or backwards
    at random: the features' mean is the same for wet and dry tracks, so a linear head cannot read
    it; one with a hidden layer can (the size of the move, not its sign)."""
    weights = two_tracks()
    direction = np.random.default_rng(9).normal(0, 1, 512).astype(np.float32)
    wet = rng.random((count, 2)) < 0.3
    move = np.where(rng.random((count, 2)) < 0.5, -0.3, 0.3) * wet
    columns = rng.normal(0.5, 0.2, (count, 512, 11)).astype(np.float32)
    columns[:, :, 2:4] += (move[:, 0, None] * direction)[:, :, None]
    columns[:, :, 7:9] += (move[:, 1, None] * direction)[:, :, None]
    return weights, columns, np.where(wet, 0.3, 0.9)


def test_a_hidden_layer_reads_a_cue_a_linear_head_cannot():
    torch.set_num_threads(1)
    rng = np.random.default_rng(3)
    weights, train_columns, train_target = symmetric_cue_frames(rng, 400)
    _, test_columns, test_target = symmetric_cue_frames(rng, 400)
    error = {}
    for hidden in (0, 16):
        heads = TrackHeads(weights, hidden=hidden)
        train_point(heads, train_columns, train_target, epochs=100, seed=0)
        friction, _ = predict(heads, test_columns)
        error[hidden] = float(np.mean(np.abs(friction - test_target)))
    assert error[16] < 0.6 * error[0]  # 0.053 against 0.107 when written


def test_a_hidden_head_is_the_same_for_a_seed_whatever_came_before():
    """Its weights are drawn from train_point's seed, not from whatever the global generator held
    when the heads were made; and its standardisation is the training features' own."""
    torch.set_num_threads(1)
    weights, columns, target = symmetric_cue_frames(np.random.default_rng(4), 120)
    friction = []
    for before in (1, 2):
        torch.manual_seed(before)
        heads = TrackHeads(weights, hidden=8)
        train_point(heads, columns, target, epochs=5, seed=0)
        friction.append(predict(heads, columns)[0])
    assert np.array_equal(friction[0], friction[1])
    pooled = np.einsum("ncw,tw->ntc", columns, weights).reshape(-1, 512)
    assert np.allclose(heads.point[0].mean.numpy(), pooled.mean(axis=0), atol=1e-5)
    assert np.allclose(heads.point[0].std.numpy(), pooled.std(axis=0, ddof=1), rtol=1e-3)


def test_a_feature_the_training_frames_never_vary_is_not_blown_up():
    """A channel that is 0 on every training frame and lights on a new one must not swamp the head."""
    torch.set_num_threads(1)
    weights, columns, target = symmetric_cue_frames(np.random.default_rng(6), 120)
    columns[:, 500] = 0.0
    heads = TrackHeads(weights, hidden=8)
    train_point(heads, columns, target, epochs=5, seed=0)
    assert heads.point[0].std[500] == 1.0
    lit = columns[:4].copy()
    lit[:, 500] = 1.0
    assert np.max(np.abs(predict(heads, lit)[0] - predict(heads, columns[:4])[0])) < 0.2


def test_the_anchor_is_refused_for_a_hidden_head():
    weights, columns, target = split_frames(np.random.default_rng(5), 40)
    with pytest.raises(ValueError, match="hidden layer"):
        train_point(TrackHeads(weights, hidden=8), columns, target, anchor=10.0)
