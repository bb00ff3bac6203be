"""Symmetry augmentation of replayed transitions: both scenarios are invariant under the 8 rotations and
reflections of the plane that map the square [-1, 1]^2 onto itself (the dihedral group D4) and under
relabelling the landmarks.

For g in D4 with matrix M_g, and a landmark permutation sigma, a transition (o, a, r, o') maps to

    o    -> every 2-D vector of every observation (velocity, position, relative positions) times M_g,
            each agent's landmark slots k <- sigma(k) (the target's slot in deception is a vector, not a label)
    a    -> the 4 move components permuted so that u(a') = M_g u(a), u(a) = (a2 - a1, a4 - a3); no-op unchanged
    r    -> r (distances are invariant), o' -> the same map as o

The initial-state distribution (uniform on the square) and the physics are invariant too, so the augmented
rows are transitions of the same MDP. Applied per sampled row with a uniformly drawn (g, sigma).
"""

from __future__ import annotations

from itertools import permutations

import numpy as np

# D4 as 2x2 matrices; for each, the action permutation P with a'[k] = a[P[k]].
_MATS = []
for rot in range(4):
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][rot]
    r = np.array([[c, -s], [s, c]], dtype=np.float32)
    _MATS += [r, r @ np.array([[-1, 0], [0, 1]], dtype=np.float32)]
MATS = np.stack(_MATS)  # (8, 2, 2)
_DIRS = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.float32)  # primitive k's direction


def _action_perm(m: np.ndarray) -> np.ndarray:
    """P with a'[k] = a[P[k]]: primitive k of the transformed world is primitive P[k] mapped by m."""
    mapped = _DIRS @ m.T  # direction of primitive j after the transform
    return np.array([int(np.flatnonzero((mapped == _DIRS[k]).all(1))[0]) for k in range(5)])


ACT_PERMS = np.stack([_action_perm(m) for m in MATS])  # (8, 5)

# Per-agent observation layouts: (number of 2-D vectors at the front, first landmark vector slot).
_LAYOUT = {"spread": [(7, 2)] * 3, "deception": [(4, 0), (5, 1), (5, 1)]}
_N_LM = {"spread": 3, "deception": 2}


class Symmetry:
    """Random D4 x landmark-permutation augmentation of joint (obs, act, next_obs) batches of ``env``."""

    def __init__(self, env: str, obs_sizes: tuple[int, ...]):
        pairs, lm_slots = [], []
        off = 0
        for (n_vec, lm0), size in zip(_LAYOUT[env], obs_sizes, strict=True):
            base = len(pairs)
            pairs += [(off + 2 * k, off + 2 * k + 1) for k in range(n_vec)]
            lm_slots.append([base + lm0 + k for k in range(_N_LM[env])])
            off += size
        self.pairs = np.array(pairs)  # (P, 2) indices into the joint observation
        self.lm_slots = np.array(lm_slots)  # (N, L) pair indices of each agent's landmark vectors
        self.lm_perms = np.array(list(permutations(range(_N_LM[env]))))
        self.n_agents = len(obs_sizes)

    def _obs(self, o: np.ndarray, g: np.ndarray, sig: np.ndarray) -> np.ndarray:
        out = o.copy()
        v = o[:, self.pairs]  # (B, P, 2)
        v = np.einsum("bij,bpj->bpi", MATS[g], v)
        rows = np.arange(len(o))[:, None, None]
        src = self.lm_slots[None, :, :][np.zeros(len(o), int)]  # (B, N, L)
        src = np.take_along_axis(src, sig[:, None, :].repeat(self.n_agents, 1), axis=2)
        perm = np.tile(np.arange(self.pairs.shape[0]), (len(o), 1))
        perm[rows[:, :, 0], self.lm_slots[None].repeat(len(o), 0).reshape(len(o), -1)] = src.reshape(len(o), -1)
        v = np.take_along_axis(v, perm[:, :, None].repeat(2, 2), axis=1)
        out[:, self.pairs] = v
        return out

    def transform(self, obs, act, g: np.ndarray, sig: np.ndarray):
        """Rows of (obs, act) mapped by (M_g, sigma) row by row (the reference implementation)."""
        b = len(obs)
        a = act.reshape(b, self.n_agents, 5)
        a = np.take_along_axis(a, ACT_PERMS[g][:, None, :].repeat(self.n_agents, 1), axis=2).reshape(b, -1)
        return self._obs(obs, g, sig), np.ascontiguousarray(a)

    def _matrices(self, d_obs: int) -> tuple[np.ndarray, np.ndarray]:
        """Every (g, sigma) as linear maps: o' = o @ W_obs[c], a' = a @ W_act[c]."""
        if getattr(self, "_w", None) is None:
            combos = [(g, k) for g in range(len(MATS)) for k in range(len(self.lm_perms))]
            eye_o = np.eye(d_obs, dtype=np.float32)
            eye_a = np.eye(self.n_agents * 5, dtype=np.float32)
            w_o, w_a = [], []
            for g, k in combos:
                o, a = self.transform(eye_o, np.zeros((d_obs, self.n_agents * 5), np.float32),
                                      np.full(d_obs, g), np.tile(self.lm_perms[k], (d_obs, 1)))
                w_o.append(o)
                _, a = self.transform(np.zeros((len(eye_a), d_obs), np.float32), eye_a,
                                      np.full(len(eye_a), g), np.tile(self.lm_perms[k], (len(eye_a), 1)))
                w_a.append(a)
            self._w = (np.stack(w_o), np.stack(w_a))
        return self._w

    def __call__(self, obs, act, rew, next_obs, disc, rng: np.random.Generator, chunks: int = 16):
        """Augment a sampled batch; rows are split into ``chunks`` groups, each mapped by a random (g, sigma)."""
        b, d = obs.shape
        w_o, w_a = self._matrices(d)
        if b % chunks:
            chunks = b
        c = rng.integers(0, len(w_o), chunks)
        shape = (chunks, b // chunks)

        def mapped(x, w):
            return np.matmul(x.reshape(*shape, -1), w[c]).reshape(b, -1)

        return mapped(obs, w_o), mapped(act, w_a), rew, mapped(next_obs, w_o), disc
