"""Synthetic trajectories whose actions are told apart by their pattern: a test's stand-in for the twin.

Action k raises feature k (of ``n_actions`` level features) and oscillates the
last feature at a frequency of its own, with noise on every feature, so a
window of a few tens of samples shows which action it belongs to.
"""

from __future__ import annotations

import numpy as np

N_ACTIONS = 3
N_FEATURES = N_ACTIONS + 1
FEATURES = [f"f{i}" for i in range(N_FEATURES)]
LABELS = [f"action{i}" for i in range(N_ACTIONS)]


def action_signal(action: int, length: int, rng: np.random.Generator) -> np.ndarray:
    """(length, N_FEATURES) samples of one action."""
    x = 0.2 * rng.standard_normal((length, N_FEATURES))
    x[:, action] += 1.0
    x[:, -1] += np.sin(2 * np.pi * (action + 1) * np.arange(length) / 40.0 + rng.uniform(0, 2 * np.pi))
    return x.astype(np.float32)


def sequence(
    actions: list[int], lengths: list[int], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A trajectory of ``actions`` in turn and its per-sample labels: ((T, F), (T,))."""
    parts = [action_signal(a, n, rng) for a, n in zip(actions, lengths, strict=True)]
    labels = np.concatenate([np.full(n, a) for a, n in zip(actions, lengths, strict=True)])
    return np.concatenate(parts), labels


def labelled_windows(n: int, window: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` windows cut at random from random action sequences, each labelled by its middle sample."""
    xs, ys = [], []
    while len(xs) < n:
        actions = list(rng.permutation(N_ACTIONS))
        trajectory, labels = sequence(actions, [int(v) for v in rng.integers(window, 3 * window, 3)], rng)
        for start in rng.integers(0, len(trajectory) - window, 8):
            xs.append(trajectory[start : start + window])
            ys.append(labels[start + window // 2])
    return np.stack(xs[:n]), np.array(ys[:n], dtype=np.int64)
