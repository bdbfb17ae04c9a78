"""Online LSPI: its weights are LSTD-Q's least-squares solution, it limits the basis, it learns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import okbc  # noqa: F401
from okbc.agents import OnlineLSPI, online_lspi
from okbc.agents import _kernels as K
from okbc.bases import Fourier, KernelClustering, StateClustering
from okbc.experiments.benchmark.protocol import LOCAL_GAUSSIANS


def settings(
    gamma, regularization, solve_every, epsilon=0.1, epsilon_decay=0.5, window=0, relearn_every=1
):
    fields = K.COMMON_SETTINGS + OnlineLSPI.settings_fields
    return K.make_settings(
        fields,
        gamma=gamma,
        epsilon=epsilon,
        epsilon_decay=epsilon_decay,
        solve_every=solve_every,
        regularization=regularization,
        window=window,
        relearn_every=relearn_every,
        new_weight=0,
        new_weight_scale=0.0,
        cluster_first=True,
        room=1,
        prior_value=0.0,
        rmax_prior=False,
    )


def fourier_features(coefficients, s, n_actions):
    """phi(s, .) of a Fourier basis written out directly: cos(pi c . s) in action a's block."""
    block = np.cos(np.pi * coefficients @ s)
    phi = np.zeros((block.size * n_actions, n_actions))
    for a in range(n_actions):
        phi[a * block.size : (a + 1) * block.size, a] = block
    return phi


def random_transitions(rng, count, n_actions, terminal_every):
    """(s, a, reward, s', terminated) in the unit square, every ``terminal_every``-th terminal."""
    return [
        (rng.random(2), int(rng.integers(n_actions)), float(rng.normal()), rng.random(2),
         t % terminal_every == terminal_every - 1)
        for t in range(count)
    ]  # fmt: skip


def learn_from(arrays, w, basis, transition, learner_settings):
    """online_lspi.update on one transition, with ``basis``'s features."""
    s, a, reward, s_next, terminated = transition
    n, m = basis.n_features, basis.n_actions
    phi_s, active_s = basis.feature_matrix(s)
    phi_next, active_next = basis.feature_matrix(s_next)
    online_lspi.update(
        arrays, w, np.ones(n), phi_s, active_s, a, phi_next, active_next, -1, np.zeros(m),
        False, n, reward, terminated, learner_settings,
    )  # fmt: skip
    return phi_s


def test_solved_weights_are_the_direct_lstdq_solution_on_a_batch():
    rng = np.random.default_rng(0)
    basis = Fourier(order=2)
    basis.bind(spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64), 3)
    n, m = basis.n_features, 3
    gamma, regularization, batch = 0.95, 0.5, 200
    w_policy = rng.normal(size=n)  # the greedy policy that LSTD-Q evaluates on this batch
    arrays = (np.eye(n) / regularization, np.zeros(n), np.zeros(1, dtype=np.int64))
    arrays += tuple(_no_window(2).values())
    learner_settings = settings(gamma, regularization, solve_every=10**9)
    w = w_policy.copy()
    transitions = random_transitions(rng, batch, m, 17)
    for transition in transitions:
        phi_s = learn_from(arrays, w, basis, transition, learner_settings)
        s, a = transition[:2]  # the features, by hand
        u = fourier_features(basis.coefficients, s, m)[:, a]
        np.testing.assert_allclose(u, phi_s[:, a], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(w, w_policy)  # no solve yet: solve_every was not reached
    online_lspi.solve(arrays[0], arrays[1], n, w)
    A, b = lstdq(transitions, basis, w_policy, gamma, regularization, m)
    np.testing.assert_allclose(w, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(arrays[0] @ A, np.eye(n), atol=1e-8)  # the inverse it keeps
    assert arrays[2][0] == batch


def test_the_weights_are_solved_every_solve_every_transitions():
    env_id = "okbc/MountainCar-RLGlue-v0"
    never = OnlineLSPI(gym.make(env_id, max_steps=300), Fourier(), solve_every=10**9, seed=0)
    never.learn(episodes=1)
    assert not never.w.any() and never.arrays["b"].any()  # statistics, but never solved
    always = OnlineLSPI(gym.make(env_id, max_steps=300), Fourier(), solve_every=1, seed=0)
    steps = always.learn(episodes=1)["steps"][0]
    assert always.arrays["transitions"][0] == steps
    solved = np.zeros_like(always.w)
    online_lspi.solve(always.arrays["inverse"], always.arrays["b"], solved.size, solved)
    np.testing.assert_array_equal(always.w, solved)
    assert always.w.any()


def _no_window(n_dims, window=0):
    return {
        "window_states": np.zeros((window, n_dims)),
        "window_actions": np.zeros(window, dtype=np.int64),
        "window_rewards": np.zeros(window),
        "window_next_states": np.zeros((window, n_dims)),
        "window_terminated": np.zeros(window, dtype=np.bool_),
        "basis_changed": np.zeros(1, dtype=np.bool_),
    }


def lstdq(transitions, basis, w_policy, gamma, regularization, m):
    """LSTD-Q's regularised system (A + regularization I, b) over a batch, by hand, for the
    greedy policy of ``w_policy``."""
    n = basis.n_features
    A, b = regularization * np.eye(n), np.zeros(n)
    for s, a, reward, s_next, terminated in transitions:
        u = fourier_features(basis.coefficients, s, m)[:, a]
        v = u
        if not terminated:
            next_features = fourier_features(basis.coefficients, s_next, m)
            v = u - gamma * next_features[:, int(np.argmax(w_policy @ next_features))]
        A += np.outer(u, v)
        b += u * reward
    return A, b


def test_relearning_is_lstdq_afresh_over_the_window_once_the_basis_changed():
    rng = np.random.default_rng(1)
    basis = Fourier(order=2)
    basis.bind(spaces.Box(np.zeros(2), np.ones(2), dtype=np.float64), 3)
    n, m, gamma, regularization = basis.n_features, 3, 0.9, 0.5
    window, every = 7, 5
    learner_settings = settings(gamma, regularization, 10**9, window=window, relearn_every=every)
    arrays = (np.eye(n) / regularization, np.zeros(n), np.zeros(1, dtype=np.int64))
    arrays += tuple(_no_window(2, window).values())
    w = rng.normal(size=n)
    seen = random_transitions(rng, 15, m, 4)
    counts = []
    for t, transition in enumerate(seen):
        learn_from(arrays, w, basis, transition, learner_settings)
        changed = t == 11  # the basis changes once, after the relearning due at 10 was skipped
        counts.append(online_lspi.remember(arrays, *transition, changed, learner_settings))
    # due every 5 transitions, only once something changed; the window's 7, oldest first
    assert counts == [0] * 14 + [window]
    recalled = [online_lspi.recall(arrays, k, window) for k in range(window)]
    for (s, a, reward, s_next, terminated), kept in zip(seen[-window:], recalled, strict=True):
        np.testing.assert_array_equal(kept[0], s)
        np.testing.assert_array_equal(kept[3], s_next)
        assert kept[1:3] + kept[4:] == (a, reward, terminated)
    w_policy = w.copy()
    for k, (s, a, reward, s_next, terminated) in enumerate(recalled):
        phi_s, active_s = basis.feature_matrix(s)
        phi_next, active_next = basis.feature_matrix(s_next)
        online_lspi.relearn(
            arrays, w, k, window, phi_s, active_s, a, phi_next, active_next, n, reward,
            terminated, learner_settings,
        )  # fmt: skip
        if k < window - 1:
            np.testing.assert_array_equal(w, w_policy)  # solved once, at the end
    A, b = lstdq(seen[-window:], basis, w_policy, gamma, regularization, m)
    np.testing.assert_allclose(w, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)
    assert arrays[2][0] == 15 and not arrays[-1][0]  # the count is the transitions', unchanged


def relearned(basis_fn, path="auto", **kwargs):
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=400)
    kwargs = {"window": 200, "relearn_every": 50, **kwargs}
    agent = OnlineLSPI(env, basis_fn(), seed=0, path=path, **kwargs)
    steps = agent.learn(episodes=3)["steps"]
    return agent, steps


def moving_clusters():
    return KernelClustering(sigma0=0.06)


def test_it_relearns_when_features_move_not_when_features_are_only_added():
    added, _ = relearned(lambda: StateClustering(**LOCAL_GAUSSIANS))
    not_relearned, _ = relearned(lambda: StateClustering(**LOCAL_GAUSSIANS), window=0)
    assert added.basis.n_features > 10
    np.testing.assert_array_equal(added.w, not_relearned.w)
    moved, _ = relearned(moving_clusters)
    assert not np.array_equal(moved.w, relearned(moving_clusters, window=0)[0].w)


def test_relearning_gives_the_same_bits_on_both_paths():
    compiled, compiled_steps = relearned(moving_clusters, path="compiled")
    generic, generic_steps = relearned(moving_clusters, path="generic")
    np.testing.assert_array_equal(compiled_steps, generic_steps)
    np.testing.assert_array_equal(compiled.w, generic.w)
    for name in OnlineLSPI.array_names:
        np.testing.assert_array_equal(compiled.arrays[name], generic.arrays[name])


def test_exploration_decays_per_transition():
    arrays = (np.eye(1), np.zeros(1), np.array([3], dtype=np.int64))
    value = online_lspi.exploration(arrays, settings(1.0, 1.0, 1, epsilon=0.2, epsilon_decay=0.5))
    assert value == pytest.approx(0.2 * 0.5**3)


def test_a_growing_basis_is_limited_and_a_fixed_one_too_large_is_refused():
    basis = KernelClustering(sigma0=0.01)
    agent = OnlineLSPI(gym.make("okbc/Acrobot-RLGlue-v0", max_steps=600), basis, max_features=40)
    assert basis.max_clusters == 40 and basis.get_params()["max_clusters"] == 40
    agent.learn(episodes=2)
    assert basis.n_features == 40 and agent.arrays["inverse"].shape == (40, 40)
    with pytest.raises(ValueError, match=r"has 12288 features, more than this learner's max_fea"):
        OnlineLSPI(gym.make("okbc/Acrobot-v1"), Fourier())  # 6-d, O(3): 4096 per action


class PointToGoal(gym.Env):
    """A point in the unit square steps STEP along one of four directions (+x, -x, +y, -y),
    with Gaussian noise of NOISE per coordinate, kept inside the square; -1 per step until
    both coordinates reach GOAL (terminated). Starts uniform in [0, START]^2: about 12 steps
    from the goal."""

    STEP, NOISE, GOAL, START = 0.1, 0.02, 0.7, 0.2
    MOVES = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])

    def __init__(self):
        self.observation_space = spaces.Box(0.0, 1.0, (2,), np.float64)
        self.action_space = spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(0.0, self.START, 2)
        return self.position.copy(), {}

    def step(self, action):
        noise = self.np_random.normal(0.0, self.NOISE, 2)
        self.position = np.clip(self.position + self.STEP * self.MOVES[action] + noise, 0.0, 1.0)
        return self.position.copy(), -1.0, bool((self.position >= self.GOAL).all()), False, {}


def test_the_point_to_goal_task_is_a_gymnasium_env():
    check_env(PointToGoal(), skip_render_check=True)


def clustering_curves(env_fn, episodes, seeds, basis_kwargs, **kwargs):
    return np.array(
        [
            OnlineLSPI(env_fn(), KernelClustering(**basis_kwargs), seed=s, **kwargs).learn(
                episodes=episodes
            )["steps"]
            for s in seeds
        ]
    )


def test_with_the_papers_clustering_it_learns_a_2d_point_to_goal_task():
    # sigma0 0.03 (the default) with max_clusters=400 is not learned by SARSA(lambda) either:
    # its clusters, one per action in effect, run out before they cover the square
    curves = clustering_curves(
        lambda: TimeLimit(PointToGoal(), 200), 40, range(3),
        {"sigma0": 0.1, "max_clusters": 400},
    )  # fmt: skip
    assert curves[:, -10:].mean() < 25  # a random walk takes about 200 (the cap)
    assert curves[:, -10:].mean() < 0.5 * curves[:, :5].mean()


def test_with_the_papers_clustering_it_learns_mountain_car():
    curves = clustering_curves(
        lambda: gym.make("okbc/MountainCar-RLGlue-v0"), 40, range(3), {"sigma0": 0.06}
    )
    assert curves[:, -10:].mean() < 400  # Fourier's about 150; the first episodes over 1,000
    assert curves[:, -10:].mean() < 0.5 * curves[:, :3].mean()


def mean_curve(env_id, episodes, **kwargs):
    curves = [
        OnlineLSPI(gym.make(env_id, max_steps=5000), Fourier(), seed=s, **kwargs).learn(
            episodes=episodes
        )["steps"]
        for s in range(3)
    ]
    return np.mean(curves, axis=0)


def test_it_learns_mountain_car():
    curve = mean_curve("okbc/MountainCar-RLGlue-v0", 25)
    assert curve[-5:].mean() < 200
    assert curve[-5:].mean() < 0.8 * curve[:5].mean()


def test_it_learns_acrobot():
    curve = mean_curve("okbc/Acrobot-RLGlue-v0", 20)
    assert curve[-5:].mean() < 250
    assert curve[-5:].mean() < 0.8 * curve[:5].mean()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"epsilon": -0.1}, r"epsilon must be in \[0, 1\]"),
        ({"epsilon_decay": 0.0}, r"epsilon_decay must be in \(0, 1\]"),
        ({"solve_every": 0}, "solve_every must be an int >= 1"),
        ({"regularization": 0.0}, r"regularization must be in \[2.98334e-154, 6.7039e\+153\]"),
        ({"max_features": 0}, "max_features must be an int >= 1"),
    ],
)
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        OnlineLSPI(gym.make("okbc/MountainCar-v0"), Fourier(), **kwargs)


@pytest.mark.parametrize("n", [1, 3, 4, 7, 9])
@pytest.mark.parametrize("k", ["one row", "every row"])
def test_the_inverse_times_u_has_the_bits_of_one_sum_per_row(n, k):
    """Four rows at a time (and the rows left over) sum each row in the order of the active
    rows, as one loop per row does: equal to the bit, not merely close."""
    rng = np.random.default_rng(n)
    inverse, phi = rng.normal(size=(n, n)), rng.normal(size=(n, 2))
    rows = np.array([n - 1] if k == "one row" else range(n), dtype=np.int64)
    expected = np.zeros(n)
    for i in range(n):
        total = 0.0
        for j in rows:
            total += inverse[i, j] * phi[j, 1]
        expected[i] = total
    got = online_lspi.times_sparse(inverse, rows, len(rows), phi, 1, n)
    assert got.tobytes() == expected.tobytes()
