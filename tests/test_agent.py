"""SARSA(lambda): the update by hand, the two paths' identical numbers, learning, files, errors."""

from __future__ import annotations

import io
import json
import re
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.envs.classic_control import MountainCarEnv
from hypothesis import given
from hypothesis import settings as examples
from hypothesis import strategies as st

import okbc  # noqa: F401
from okbc.agents import DivergenceError, OnlineLSPI, SarsaLambda, sarsa_lambda
from okbc.agents import _kernels as K
from okbc.agents.base import AgentFileError
from okbc.bases import Fourier, KernelClustering, StateClustering
from okbc.bases.base import row_list


def settings(**overrides):
    base = dict(
        alpha=0.1,
        gamma=0.9,
        lam=0.5,
        epsilon=0.0,
        replacing=False,
        normalize_alpha=False,
        alpha_bound=False,
        new_weight=0,
        new_weight_scale=0.0,
        cluster_first=True,
        room=1,
        prior_value=0.0,
        rmax_prior=False,
    )
    fields = K.COMMON_SETTINGS + SarsaLambda.settings_fields
    return K.make_settings(fields, **{**base, **overrides})


def sarsa_update(phi_s, a, w, e, scale, settings, phi_next=None, a_next=-1, reward=0.0,
                 current_alpha=None):  # fmt: skip
    """SARSA(lambda)'s update kernel on hand-made arrays (terminal when phi_next is None),
    every row active and the features with a trace on the trace list."""
    terminated = phi_next is None
    phi_next = np.zeros_like(phi_s) if terminated else phi_next
    n = phi_s.shape[0]
    every_row, traced = row_list(range(n), n), row_list(np.flatnonzero(e), n)
    current_alpha = settings["alpha"].copy() if current_alpha is None else current_alpha
    return sarsa_lambda.update(
        (e, traced, current_alpha), w, scale, phi_s, every_row, a, phi_next, every_row, a_next,
        np.zeros(phi_s.shape[1]), False, n, reward, terminated, settings,
    )  # fmt: skip


def test_one_sarsa_lambda_update_by_hand():
    phi_s = np.array([[1.0, 0.0], [0.5, 0.2], [0.0, 0.3]])
    phi_next = np.array([[0.0, 2.0], [0.0, 0.0], [0.0, 1.0]])
    w = np.array([0.2, -0.4, 1.0])
    e = np.array([0.1, 0.0, -0.2])
    scale = np.array([1.0, 0.5, 1.0])
    delta = sarsa_update(phi_s, 0, w, e, scale, settings(), phi_next, 1, reward=1.0)
    target = 1.0 + 0.9 * (2.0 * 0.2 + 1.0 * 1.0)  # r + gamma Q(s', a')
    q_sa = 1.0 * 0.2 + 0.5 * -0.4
    assert delta == pytest.approx(target - q_sa)  # Eq. 6
    e_expected = 0.9 * 0.5 * np.array([0.1, 0.0, -0.2]) + phi_s[:, 0]
    np.testing.assert_allclose(e, e_expected)
    w_expected = np.array([0.2, -0.4, 1.0]) + 0.1 * delta * scale * e_expected  # Eq. 7
    np.testing.assert_allclose(w, w_expected)


def test_replacing_traces_keep_the_larger_magnitude():
    phi_s = np.array([[1.0], [0.1]])
    e = np.array([0.5, 2.0])
    sarsa_update(phi_s, 0, np.zeros(2), e, np.ones(2), settings(replacing=True, gamma=1, lam=1))
    np.testing.assert_array_equal(e, [1.0, 2.0])


def fourier_transition(terminated):
    """One transition of a 1-d order-1 Fourier agent from hand-made features."""
    basis = Fourier(order=1)
    basis.bind(spaces.Box(np.zeros(1), np.ones(1), dtype=np.float64), 2)
    w = np.array([0.5, 1.0, -1.0, 2.0])
    e, traced, current_alpha = np.ones(4), row_list(range(4), 4), np.array([0.1])
    s, s_next = np.array([0.0]), np.array([1.0])
    phi_s, active_s = basis.feature_matrix(s)
    record = np.zeros(1, dtype=K.EPISODE_RECORD)
    episode = K.specialize(basis.kernels, SarsaLambda.kernels)
    out = episode.transition(
        basis.state,
        4,
        w,
        basis.step_scale(),
        (e, traced, current_alpha),
        phi_s,
        active_s,
        np.zeros((4, 2)),
        row_list([], 4),
        np.zeros(2),
        s,
        0,
        -1.0,
        s_next,
        terminated,
        0.0,
        K.new_journal(0),
        record,
        settings(gamma=1.0, lam=0.9, alpha=0.1),
        np.zeros(1, np.uint64),
    )
    return out, (e, traced, current_alpha), record, episode, basis


def test_termination_does_not_bootstrap():
    (a_next, _, delta), _, record, _, _ = fourier_transition(terminated=True)
    q_sa = 0.5 * 1.0 + 1.0 * 1.0  # phi(0) = (cos 0, cos 0)
    assert a_next == -1
    assert delta == pytest.approx(-1.0 - q_sa)
    assert record[0]["steps"] == 1 and record[0]["return"] == -1.0
    assert record[0]["mean_abs_td_error"] == abs(delta)


def test_other_steps_bootstrap_and_the_next_episode_clears_the_traces():
    (a_next, n, delta), learner, _, episode, basis = fourier_transition(terminated=False)
    e, traced, _ = learner
    q_next = {0: 0.5 - 1.0, 1: -1.0 - 2.0}  # phi(1) = (cos 0, cos pi) = (1, -1)
    assert a_next == 0  # greedy: Q(s', 0) = -0.5 > Q(s', 1) = -3
    assert delta == pytest.approx(-1.0 + q_next[0] - 1.5)
    assert e.any()
    w = np.zeros(4)
    episode.begin_episode(
        basis.state, n, w, learner, np.zeros((4, 2)), row_list([], 4), np.zeros(2),
        np.array([0.5]), settings(), np.zeros(1, np.uint64),
    )  # fmt: skip
    np.testing.assert_array_equal(e, 0.0)
    assert traced[0] == 0


def test_compiled_okbc_task_equals_generic_path_on_gymnasiums_own_env():
    ours = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=5)
    theirs = SarsaLambda(gym.make("MountainCar-v0"), KernelClustering(), seed=5)
    assert ours.uses_compiled_path and not theirs.uses_compiled_path
    np.testing.assert_array_equal(
        ours.learn(episodes=4)["steps"], theirs.learn(episodes=4)["steps"]
    )
    np.testing.assert_array_equal(ours.w, theirs.w)


def test_same_seed_same_numbers_other_seed_other_numbers():
    def run(seed):
        agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=seed)
        return agent.learn(episodes=3)["return"], agent.w[: agent.basis.n_features]

    for a, b in zip(run(1), run(1), strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(run(1)[1][:20], run(2)[1][:20])


def mean_steps(env, basis, episodes, seeds, **agent_kwargs):
    curves = [
        SarsaLambda(env(), basis(), seed=s, **agent_kwargs).learn(episodes=episodes)["steps"]
        for s in seeds
    ]
    return np.mean(curves, axis=0)


def test_both_bases_learn_mountain_car():
    env = lambda: gym.make("okbc/MountainCar-RLGlue-v0", max_steps=5000)  # noqa: E731
    for basis in (KernelClustering, Fourier):
        curve = mean_steps(env, basis, 30, range(3))
        assert curve[-5:].mean() < 250, basis
        assert curve[-5:].mean() < 0.5 * curve[:5].mean(), basis


def test_both_bases_learn_acrobot():
    env = lambda: gym.make("okbc/Acrobot-RLGlue-v0", max_steps=5000)  # noqa: E731
    clustering = mean_steps(env, KernelClustering, 20, range(3))
    assert clustering[-5:].mean() < 300
    assert clustering[-5:].mean() < 0.5 * clustering[:5].mean()
    fourier = mean_steps(env, Fourier, 20, range(3), alpha=0.002)
    assert fourier[-5:].mean() < 0.5 * fourier[:5].mean()


def test_generic_path_learns_gymnasiums_mountain_car_without_time_limit():
    curve = mean_steps(MountainCarEnv, KernelClustering, 25, range(2))
    assert curve[-5:].mean() < 300
    assert curve[-5:].mean() < 0.5 * curve[:5].mean()


# ---- predict, save, load ----


def test_predict_is_greedy_in_q():
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=0)
    agent.learn(episodes=2)
    obs = np.array([-0.5, 0.01])
    action, state = agent.predict(obs)
    assert state is None
    assert action == int(np.argmax(agent.q_values(obs)))


def test_corrupt_truncated_and_foreign_files_are_refused(tmp_path):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(), seed=0)
    good = agent.save(tmp_path / "good.npz").read_bytes()
    (tmp_path / "truncated.npz").write_bytes(good[: len(good) // 2])
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file at all")
    np.savez(tmp_path / "foreign.npz", weights=np.ones(3))
    for name in ("truncated", "garbage", "foreign"):
        with pytest.raises(
            ValueError, match=r"not a readable okbc agent file|not an okbc agent file"
        ):
            SarsaLambda.load(tmp_path / f"{name}.npz")
    with pytest.raises(ValueError, match="saved for 2-d observations and 3 actions"):
        SarsaLambda.load(tmp_path / "good.npz", env=gym.make("okbc/CartPole-v1"))


# ---- divergence and bad input ----


def test_divergence_stops_with_a_clear_error_and_restores_the_agent():
    agent = SarsaLambda(gym.make("okbc/Acrobot-RLGlue-v0"), Fourier(), alpha=50.0, seed=0)
    with pytest.raises(DivergenceError, match=r"non-finite at step \d+ of episode 0 .*alpha=50.0"):
        agent.learn(episodes=5)
    assert np.isfinite(agent.w).all() and not agent.w.any()
    assert agent.episodes_done == 0


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"alpha": 0.0}, ValueError, r"alpha must be in \(0, inf\), got 0.0"),
        ({"alpha": -1}, ValueError, "alpha must be in"),
        ({"lam": 1.5}, ValueError, r"lam must be in \[0, 1\], got 1.5"),
        ({"gamma": -0.1}, ValueError, r"gamma must be in \[0, 1\]"),
        ({"epsilon": 2}, ValueError, r"epsilon must be in \[0, 1\]"),
        ({"traces": "dutch"}, ValueError, r"traces must be one of \('accumulating', 'replacing'\)"),
        ({"path": "fast"}, ValueError, r"path must be one of \('auto', 'compiled', 'generic'\)"),
        ({"seed": -1}, ValueError, "seed must be an int >= 0"),
    ],
)
def test_bad_agent_settings_are_refused(kwargs, error, message):
    with pytest.raises(error, match=message):
        SarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(), **kwargs)


def test_unsupported_spaces_are_refused():
    with pytest.raises(TypeError, match="1-D Box observation spaces and Discrete action spaces"):
        SarsaLambda(gym.make("FrozenLake-v1"), Fourier())
    with pytest.raises(TypeError, match="action space is Box"):
        SarsaLambda(gym.make("MountainCarContinuous-v0"), Fourier())


def test_infinite_bounds_need_state_bounds():
    with pytest.raises(ValueError, match=r"unbounded in dimension.*pass state_bounds"):
        SarsaLambda(gym.make("okbc/CartPole-v1"), KernelClustering())


def test_compiled_path_refused_where_impossible():
    with pytest.raises(ValueError, match="MountainCarEnv is not one of okbc's tasks"):
        SarsaLambda(gym.make("MountainCar-v0"), Fourier(), path="compiled")
    wrapped = gym.wrappers.TransformReward(gym.make("okbc/MountainCar-v0"), lambda r: 2 * r)
    with pytest.raises(ValueError, match="wrapped in TransformReward"):
        SarsaLambda(wrapped, Fourier(), path="compiled")
    assert not SarsaLambda(wrapped, Fourier()).uses_compiled_path


def test_a_basis_serves_one_agent():
    basis = Fourier()
    SarsaLambda(gym.make("okbc/MountainCar-v0"), basis)
    with pytest.raises(RuntimeError, match="already bound"):
        SarsaLambda(gym.make("okbc/MountainCar-v0"), basis)


def test_the_2009_rlglue_fourier_agent_by_hand_over_three_steps():
    """RL-Library's 2009 agent: O(3) Fourier, alpha 0.01 unscaled, lambda 0.9, gamma 1."""
    basis = Fourier(order=3, step_scaling="none")
    basis.bind(spaces.Box(np.array([-1.2, -0.07]), np.array([0.6, 0.07]), dtype=np.float64), 3)
    scale = basis.step_scale()
    np.testing.assert_array_equal(scale, 1.0)
    n = basis.n_features
    coefficients = np.array([(i, j) for i in range(4) for j in range(4)], dtype=float)
    path = [  # (scaled state, action, reward, terminated), as a car might drive it
        (np.array([0.4, 0.5]), 2, -1.0, False),
        (np.array([0.42, 0.55]), 2, -1.0, False),
        (np.array([0.45, 0.6]), 0, -1.0, False),
        (np.array([0.47, 0.58]), 1, 0.0, True),
    ]
    w = np.random.default_rng(1).normal(scale=0.1, size=n)
    e = np.zeros(n)
    w_hand, e_hand = w.copy(), np.zeros(n)
    p = settings(alpha=0.01, gamma=1.0, lam=0.9, epsilon=0.01)
    for t in range(3):
        (s, a, r, _), (s_next, a_next, _, terminated) = path[t], path[t + 1]
        phi_s, phi_next = basis.feature_matrix(s)[0], basis.feature_matrix(s_next)[0]
        if terminated:
            sarsa_update(phi_s, a, w, e, scale, p, reward=r)
        else:
            sarsa_update(phi_s, a, w, e, scale, p, phi_next, a_next, reward=r)

        def phi(state, action):  # cos(pi c . s) in the action's block of 16, zero elsewhere
            out = np.zeros(n)
            out[16 * action : 16 * (action + 1)] = np.cos(np.pi * coefficients @ state)
            return out

        q_next = 0.0 if terminated else w_hand @ phi(s_next, a_next)
        delta = r + 1.0 * q_next - w_hand @ phi(s, a)
        e_hand = 0.9 * e_hand + phi(s, a)
        w_hand = w_hand + 0.01 * delta * e_hand  # no 1/||c||: every weight moves by alpha
        np.testing.assert_allclose(w, w_hand, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(e, e_hand, rtol=1e-12, atol=1e-15)
    scaled = Fourier(order=3)
    scaled.bind(spaces.Box(-np.ones(2), np.ones(2), dtype=np.float64), 3)
    assert scaled.step_scale().min() < 1.0  # while "norm" scales by 1/||c||


def crafted(path, tmp_path, change):
    """A copy of a saved agent file with ``change(meta, arrays)`` applied."""
    with np.load(path) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays.pop("meta")))
    change(meta, arrays)
    out = tmp_path / "crafted.npz"
    np.savez(out, meta=np.array(json.dumps(meta)), **arrays)
    return out


def _set(key, value):
    def change(meta, arrays):
        if key in arrays or key.startswith(("basis.", "learner.")):
            arrays[key] = value(arrays[key]) if callable(value) else value
        else:
            meta[key] = value

    return change


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (_set("n_features", 10**10), "n_features"),
        (_set("n_features", -1), "n_features"),
        (_set("n_actions", 2), "counts"),
        (_set("n_actions", "3"), "n_actions"),
        (_set("lo", [0.0]), "lo/high"),
        (_set("high", [-5.0, -5.0]), "lo/high"),
        (_set("basis.mu", lambda a: a[:10]), "mu"),
        (_set("w", lambda a: a[:10]), "'w'"),
        (_set("w", lambda a: a.astype(str)), "'w'"),
        (_set("rng", lambda a: a.astype(float)), "'rng'"),
        (_set("basis.variance", lambda a: np.zeros_like(a)), "variances"),
        (_set("basis.totals", lambda a: -a), "totals"),
        (_set("w", lambda a: np.full_like(a, np.nan)), "non-finite"),
        (_set("params", {"alpha": -1}), "alpha"),
        (_set("learner", "os.system"), "'os.system'"),
    ],
)
def test_a_crafted_agent_file_is_refused_naming_the_field(tmp_path, change, field):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), KernelClustering(), seed=0)
    agent.learn(episodes=2)
    path = crafted(agent.save(tmp_path / "agent.npz"), tmp_path, change)
    with pytest.raises(AgentFileError, match=re.escape(field)):
        SarsaLambda.load(path)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (_set("learner.window_actions", lambda a: np.full_like(a, 3)), "window_actions holds 3"),
        (_set("learner.window_actions", lambda a: np.full_like(a, -1)), "window_actions holds -1"),
        (_set("learner.transitions", lambda a: a * 0 - 7), "transitions holds -7; a count must be"),
        (_set("learner.window_states", lambda a: a[:, :1]), "window_states"),
    ],
)
def test_a_crafted_window_of_online_lspi_is_refused(tmp_path, change, field):
    agent = OnlineLSPI(gym.make("okbc/MountainCar-v0"), KernelClustering(), window=50, seed=0)
    agent.learn(episodes=1)
    path = crafted(agent.save(tmp_path / "agent.npz"), tmp_path, change)
    with pytest.raises(AgentFileError, match=re.escape(field)):
        OnlineLSPI.load(path)


def test_an_array_header_claiming_terabytes_is_refused_before_reading(tmp_path):
    agent = SarsaLambda(gym.make("okbc/MountainCar-v0"), Fourier(), seed=0)
    path = agent.save(tmp_path / "agent.npz")
    with zipfile.ZipFile(path) as archive:
        members = {i.filename: archive.read(i) for i in archive.infolist()}
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**13,)}
    )
    members["w.npy"] = header.getvalue()  # a header (with its magic) and no data
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    with pytest.raises(AgentFileError, match=r"array 'w' has shape \(10000000000000,\)"):
        SarsaLambda.load(path)


def test_a_normalized_step_moves_q_by_alpha_times_the_td_error():
    """With lambda = 0, alpha / phi^T phi makes Q(s, a) move by exactly alpha * delta, whatever
    the features' norm (the plain step moves it by alpha * delta * phi^T phi)."""
    phi_s = np.array([[3.0, 0.0], [4.0, 0.0]])  # phi^T phi = 25
    for normalize_alpha, moved in ((True, 0.1), (False, 0.1 * 25)):
        w = np.zeros(2)
        s = settings(lam=0.0, normalize_alpha=normalize_alpha)
        delta = sarsa_update(phi_s, 0, w, np.zeros(2), np.ones(2), s, reward=1.0)
        assert delta == 1.0
        assert phi_s[:, 0] @ w == pytest.approx(moved)


@pytest.mark.parametrize("n_actions", [1, 2, 3, 4, 5, 7])
def test_q_values_sum_each_action_as_q_value_does(n_actions):
    # several actions per pass over the features, with the last pass's spare slots repeating
    # the last action: every action's sum must be q_value's, to the bit
    rng = np.random.default_rng(n_actions)
    phi, w = rng.normal(size=(50, n_actions)), rng.normal(size=50)
    q = np.full(n_actions, np.nan)
    rows = row_list(range(37), 50)
    K.q_values(phi, rows, w, q)
    assert [q[a] for a in range(n_actions)] == [
        K.q_value(phi, rows, w, a) for a in range(n_actions)
    ]
    # a sum over the listed rows is the sum over every row, to the bit, when the rows left out
    # are zero: the sparse bases' promise
    phi[rng.random(50) < 0.5] = 0.0
    phi[37:] = 0.0
    nonzero = row_list(np.flatnonzero(phi.any(axis=1)), 50)
    sequential = [sum(phi[f, a] * w[f] for f in range(50)) for a in range(n_actions)]
    K.q_values(phi, nonzero, w, q)
    assert list(q) == sequential and nonzero[0] < 37


@pytest.mark.parametrize("learner", ["sarsa_lambda", "true_online_sarsa_lambda", "online_lspi"])
def test_an_update_reading_q_next_equals_one_that_sums_it_again(learner):
    """The templates pass Q(s', .) as computed for the action choice when the basis changed
    nothing since; the update must then give the bits it gives summing Q(s', a') itself."""
    from okbc.agents import LEARNERS

    rng = np.random.default_rng(3)
    cls = LEARNERS[learner]
    agent = cls(gym.make("okbc/MountainCar-v0"), Fourier(order=2), seed=1)
    n = agent.basis.n_features
    phi_s, active_s = agent.basis.feature_matrix(rng.random(2))
    phi_next, active_next = agent.basis.feature_matrix(rng.random(2))
    agent.w[:] = rng.normal(size=n)
    q = np.zeros(3)
    K.q_values(phi_next, active_next, agent.w, q)
    results = []
    for q_next, current in ((q, True), (np.full(3, np.nan), False)):
        w, arrays = agent.w.copy(), tuple(a.copy() for a in agent._learner)
        delta = cls.kernels.update(
            arrays, w, agent.scale, phi_s, active_s, 0, phi_next, active_next, 2, q_next,
            current, n, -1.0, False, agent.settings,
        )  # fmt: skip
        results.append((delta, w, arrays))
    (d1, w1, a1), (d2, w2, a2) = results
    assert d1 == d2 and np.array_equal(w1, w2)
    assert all(np.array_equal(x, y) for x, y in zip(a1, a2, strict=True))


def test_the_alpha_bound_by_hand_lands_on_the_target():
    """Two features of 1, a terminal reward of 1, alpha 1: the slope is e . (0 - phi) = -2, so
    alpha becomes 1/2 and Q(s, a) moves from 0 to the target, 1, exactly (alpha 1 would give 2)."""
    phi_s, w, e, current_alpha = np.ones((2, 1)), np.zeros(2), np.zeros(2), np.array([1.0])
    s = settings(alpha=1.0, lam=0.0, alpha_bound=True)
    assert sarsa_update(phi_s, 0, w, e, np.ones(2), s, reward=1.0, current_alpha=current_alpha) == 1
    assert current_alpha[0] == 0.5
    assert phi_s[:, 0] @ w == 1.0


finite = st.floats(-2.0, 2.0, allow_nan=False)


@examples(max_examples=60, deadline=None)
@given(
    st.integers(1, 6).flatmap(
        lambda n: st.tuples(*(st.lists(finite, min_size=n, max_size=n) for _ in range(5)))
    ),
    st.floats(0.01, 10.0),
    st.floats(0.0, 1.0),
    st.booleans(),
)
def test_the_alpha_bound_never_overshoots_and_only_shrinks(arrays, alpha, gamma, terminal):
    """After a bounded update the same transition's TD error keeps its sign, alpha is
    min(alpha, 1 / |e' . scale (gamma phi' - phi)|) with the new traces e', and the weights moved
    by that alpha."""
    phi, phi_next, w, e, scale = (np.array(x) for x in arrays)
    scale = np.abs(scale) + 0.1
    phi_s, phi_next = phi[:, None], None if terminal else phi_next[:, None]
    s = settings(alpha=alpha, gamma=gamma, lam=0.5, alpha_bound=True)
    w0, current_alpha = w.copy(), np.array([alpha])
    delta = sarsa_update(phi_s, 0, w, e.copy(), scale, s, phi_next, 0, 1.0, current_alpha)
    traces = gamma * 0.5 * e + phi
    following = np.zeros_like(phi) if terminal else gamma * phi_next[:, 0]
    slope = np.sum(scale * traces * (following - phi))
    expected = min(alpha, 1 / abs(slope)) if slope else alpha
    assert current_alpha[0] == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(w - w0, current_alpha[0] * delta * scale * traces, atol=1e-12)
    after = 1.0 + following @ w - phi @ w
    assert after * delta >= -1e-9 * max(1.0, delta * delta)


@pytest.mark.parametrize("basis", ["fourier", "state_clustering"])  # dense traces, a list
def test_the_alpha_bound_is_the_same_on_both_paths_and_survives_a_file(tmp_path, basis):
    make = {"fourier": lambda: Fourier(order=2), "state_clustering": StateClustering}[basis]

    def env():
        return gym.make("okbc/MountainCar-RLGlue-v0", max_steps=400)

    def agent(path):
        return SarsaLambda(env(), make(), alpha_bound=True, seed=5, path=path)

    compiled, generic, straight = agent("compiled"), agent("generic"), agent("compiled")
    steps = compiled.learn(episodes=3)["steps"]
    np.testing.assert_array_equal(steps, generic.learn(episodes=3)["steps"])
    np.testing.assert_array_equal(compiled.w, generic.w)
    assert compiled.current_alpha == generic.current_alpha < compiled.alpha == 1.0
    loaded = SarsaLambda.load(compiled.save(tmp_path / "agent"), env=env())
    assert loaded.current_alpha == compiled.current_alpha
    loaded.learn(episodes=1)
    straight.learn(episodes=4)
    assert loaded.current_alpha == straight.current_alpha
    np.testing.assert_array_equal(loaded.w, straight.w)


def test_the_alpha_bound_refuses_a_normalized_step_and_a_crafted_alpha(tmp_path):
    env = gym.make("okbc/MountainCar-RLGlue-v0", max_steps=100)
    with pytest.raises(ValueError, match="alpha_bound adapts alpha itself"):
        SarsaLambda(env, Fourier(), alpha_bound=True, normalize_alpha=True)
    assert not SarsaLambda(env, StateClustering(), alpha_bound=True).normalize_alpha
    agent = SarsaLambda(env, Fourier(), alpha_bound=True, alpha=0.5, seed=0)
    path = agent.save(tmp_path / "agent.npz")
    with np.load(path) as data:
        arrays = dict(data)
    for crafted in (0.0, -1.0, 0.75):  # alpha only shrinks from 0.5
        arrays["learner.current_alpha"] = np.array([crafted])
        np.savez(path, **arrays)
        with pytest.raises(AgentFileError, match=r"current_alpha=.* must be in \(0, alpha=0.5\]"):
            SarsaLambda.load(path)
