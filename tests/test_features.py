"""Detector windows: batch and live build the same arrays; padding is masked and stays zero."""

from __future__ import annotations

import numpy as np

from marlguard.detector.features import (
    EpisodeRows,
    Normalizer,
    dataset_windows,
    episode_windows,
    feature_size,
    step_features,
)
from marlguard.streams.envspec import DECEPTION, SPREAD


def test_feature_rows_hold_observations_then_actions():
    obs = [np.full((2, k), i, np.float32) for i, k in enumerate(DECEPTION.obs_sizes)]
    actions = np.arange(2 * 3 * 5, dtype=np.float32).reshape(2, 3, 5)
    f = step_features(obs, actions)
    assert f.shape == (2, feature_size(DECEPTION)) == (2, 28 + 15)
    assert (f[:, :8] == 0).all() and (f[:, 8:18] == 1).all() and (f[:, 18:28] == 2).all()
    np.testing.assert_array_equal(f[:, 28:], actions.reshape(2, -1))
    assert feature_size(SPREAD) == 54 + 15


def test_windows_pad_the_first_steps_with_a_mask():
    rows = np.arange(5 * 3, dtype=np.float32).reshape(5, 3) + 1
    x, mask = episode_windows(rows, window=4)
    assert x.shape == (5, 4, 3) and mask.tolist()[0] == [0, 0, 0, 1] and mask.tolist()[4] == [1, 1, 1, 1]
    np.testing.assert_array_equal(x[0, 3], rows[0])
    assert (x[0, :3] == 0).all()
    np.testing.assert_array_equal(x[4], rows[1:5])


def test_live_windows_equal_batch_windows():
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(25, 7)).astype(np.float32)
    x, mask = episode_windows(rows)
    live = EpisodeRows(7, capacity=3)  # grows while the episode runs
    for t in range(25):
        live.put(t, rows[t])
        for s in range(t + 1):  # earlier windows stay as they were
            xl, ml = live.window_of(s)
            np.testing.assert_array_equal(xl, x[s])
            np.testing.assert_array_equal(ml, mask[s])


def test_live_windows_mask_missing_steps():
    rows = np.arange(6 * 2, dtype=np.float32).reshape(6, 2) + 1
    live = EpisodeRows(2)
    for t in (0, 1, 4, 5):  # steps 2 and 3 never arrived
        live.put(t, rows[t])
    x, mask = live.window_of(5)
    assert mask.tolist() == [0, 0, 1, 1] and (x[:2] == 0).all()
    np.testing.assert_array_equal(x[2:], rows[4:6])


def test_dataset_windows_follow_row_order_and_refuse_gaps():
    rng = np.random.default_rng(1)
    ids = np.repeat([3, 1], 6)
    t = np.tile(np.arange(6), 2)
    feats = rng.normal(size=(12, 4)).astype(np.float32)
    perm = rng.permutation(12)
    x, mask = dataset_windows(feats[perm], ids[perm], t[perm])
    ref, ref_mask = episode_windows(feats[:6])
    k = int(np.flatnonzero((ids[perm] == 3) & (t[perm] == 5))[0])
    np.testing.assert_array_equal(x[k], ref[5])
    try:
        dataset_windows(feats[1:], ids[1:], t[1:])
    except ValueError as err:
        assert "does not hold steps" in str(err)
    else:
        raise AssertionError("a gap must be refused")


def test_normalizer_round_trips_and_keeps_padding_zero():
    rng = np.random.default_rng(2)
    rows = rng.normal(3.0, 2.0, size=(500, 5)).astype(np.float32)
    norm = Normalizer().fit(rows)
    z = norm.transform(rows)
    assert abs(z.mean()) < 1e-5 and abs(z.std() - 1) < 1e-3
    x, mask = episode_windows(rows[:6])
    zx = Normalizer.from_state(norm.state()).transform(x, mask)
    assert (zx[0, :3] == 0).all()
    np.testing.assert_array_equal(zx, norm.transform(x, mask))
