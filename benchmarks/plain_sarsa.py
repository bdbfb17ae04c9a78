"""The paper's algorithm as a user would write it without okbc: per-step Python and numpy.

Kept as the baseline of ``benchmarks/agents.py`` and checked against okbc by
``tests/test_plain_reference.py``: same settings, same seed, same random stream (SplitMix64 in
plain Python), so the same numbers up to the order of floating-point sums.
"""

from __future__ import annotations

import itertools

import numpy as np

MASK = (1 << 64) - 1


class SplitMix64:
    def __init__(self, state: int) -> None:
        self.state = int(state)

    def uniform(self) -> float:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return ((z ^ (z >> 31)) >> 11) * 2.0**-53

    def integer(self, n: int) -> int:
        return min(int(self.uniform() * n), n - 1)


def greedy(q: np.ndarray, rng: SplitMix64) -> int:
    ties = np.flatnonzero(q == q.max())
    return int(ties[0]) if len(ties) == 1 else int(ties[rng.integer(len(ties))])


class PlainKernelClustering:
    """Eqs. 9-15 with numpy arrays that grow by ``np.vstack``, one cluster at a time."""

    def __init__(
        self, n_dims, n_actions, k_min=0.5, eta=0.05, sigma0=0.03, p0=0.8, new_weight_scale=0.01
    ):
        self.k_min, self.eta, self.var0 = k_min, eta, sigma0**2
        self.n_actions, self.new_weight_scale = n_actions, new_weight_scale
        total = 1.0 / p0
        self.created, self.other = p0 * total, (1 - p0) * total / (n_actions - 1)
        self.mu = np.empty((0, n_dims))
        self.var = np.empty((0, n_dims))
        self.counts = np.empty((0, n_actions))

    def features(self, s):
        k_s = np.exp(-0.5 * np.sum((s - self.mu) ** 2 / self.var, axis=1))
        return k_s[:, None] * (self.counts / self.counts.sum(axis=1, keepdims=True))

    def visit(self, s, a, phi, w, rng):
        """Cluster (s, a); returns the weights, grown by one when a cluster is created."""
        if len(self.mu) == 0 or phi[:, a].max() < self.k_min:
            self.mu = np.vstack([self.mu, s])
            self.var = np.vstack([self.var, np.full(len(s), self.var0)])
            counts = np.full(self.n_actions, self.other)
            counts[a] = self.created
            self.counts = np.vstack([self.counts, counts])
            return np.append(w, self.new_weight_scale * (2.0 * rng.uniform() - 1.0))
        j = int(np.argmax(phi[:, a]))
        rate = self.eta * phi[j, a]
        self.mu[j] += rate * (s - self.mu[j])
        self.var[j] = np.maximum(self.var[j] + rate * (s - self.mu[j]) ** 2, 1e-12)  # Eq. 14
        self.counts[j, a] += 1.0
        return w


class PlainFourier:
    def __init__(self, n_dims, n_actions, order=3):
        self.c = np.array(list(itertools.product(range(order + 1), repeat=n_dims)), dtype=float)
        norms = np.linalg.norm(self.c, axis=1)
        self.scale = np.tile(1.0 / np.where(norms == 0, 1.0, norms), n_actions)
        self.n_actions = n_actions

    def features(self, s):
        block = np.cos(np.pi * self.c @ s)
        phi = np.zeros((len(block) * self.n_actions, self.n_actions))
        for a in range(self.n_actions):
            phi[a * len(block) : (a + 1) * len(block), a] = block
        return phi

    def visit(self, s, a, phi, w, rng):
        return w


def learn(
    env, basis, episodes, alpha, lo, high, seed_state, env_seed, gamma=1.0, lam=0.9,
    alpha_bound=False,
):  # fmt: skip
    """SARSA(lambda), Algorithm 1's order; returns per-episode steps and the final weights.
    With ``alpha_bound``, alpha shrinks to Dabney & Barto's bound before each update."""
    rng = SplitMix64(seed_state)
    width = high - lo
    w = np.zeros(len(basis.scale)) if isinstance(basis, PlainFourier) else np.zeros(0)
    scale = basis.scale if isinstance(basis, PlainFourier) else 1.0
    steps_per_episode = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=env_seed if episode == 0 else None)
        s = (np.asarray(obs, dtype=float) - lo) / width
        phi = basis.features(s)
        a = greedy(w @ phi, rng)
        w = basis.visit(s, a, phi, w, rng)
        phi = basis.features(s)
        e = np.zeros_like(w)
        steps = 0
        while True:
            obs, r, terminated, truncated, _ = env.step(a)
            steps += 1
            if terminated:
                delta = r - w @ phi[:, a]
            else:
                s_next = (np.asarray(obs, dtype=float) - lo) / width
                phi_next = basis.features(s_next)
                a_next = greedy(w @ phi_next, rng)
                w = basis.visit(s_next, a_next, phi_next, w, rng)
                e = np.append(e, np.zeros(len(w) - len(e)))
                phi, phi_next = basis.features(s), basis.features(s_next)
                delta = r + gamma * w @ phi_next[:, a_next] - w @ phi[:, a]
            e = gamma * lam * e + phi[:, a]
            if alpha_bound:
                following = 0.0 if terminated else gamma * phi_next[:, a_next]
                slope = np.sum(scale * e * (following - phi[:, a]))
                alpha = min(alpha, 1.0 / abs(slope)) if slope else alpha
            w = w + (alpha * delta) * scale * e
            if terminated or truncated:
                break
            s, a, phi = s_next, a_next, phi_next
        steps_per_episode.append(steps)
    return np.array(steps_per_episode), w
