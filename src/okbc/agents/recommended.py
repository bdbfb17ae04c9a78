"""okbc's recommended agent: :func:`make_agent`, one agent for any task, with no setting.

    agent = okbc.make_agent(gymnasium.make("CartPole-v1"), seed=0)
    agent.learn(episodes=100)

It is optimistic state clustering (:class:`~okbc.bases.OptimisticClustering`) with SARSA(lambda)
and nothing chosen per task. Each ingredient is a principle meant to hold on any task with a Box
observation and Discrete actions (the evidence will be ``docs/results/ANY_TASK.md``, ``okbc
benchmark --suite any-task --full``, not generated yet; the development runs below meanwhile):

* **A discount from the horizon**: gamma = 1 - 1/H where H is the most steps an episode lasts
  (the env's time limit, else its own step cap; gamma = 1 where neither is known). With gamma = 1
  and no terminal state the values of positive rewards grow without bound, so a shift of the
  rewards changed what it learned (the pendulum with every reward 17 higher: mean return, less
  the shift, -1,297 on tuning seeds 7000-7001, against -623 unshifted); 1/H is the least
  discount that keeps every value within H rewards.
* **Optimism at R-max's bound**, not at Q = 0 (``prior_value="max_reward"``): Q is the value of
  the highest reward seen so far received at every step, r_max / (1 - gamma) = H r_max, or 0
  while that is below 0 (a terminal state's value), wherever nothing has been learned; it rises
  at every step. Q = 0 is optimistic only where rewards are below 0: on Gymnasium's CartPole-v1
  (+1 a step) it made the first action tried look worse than the untried one forever (9 steps
  per episode). A shift by c with r_max + c > 0 shifts the prior by c / (1 - gamma) and leaves
  every learned reward, r - r_max, as it was (tested on the pendulum: rewards +17 and +34 learn
  the same up to rounding). Without a horizon (gamma = 1) the prior is the highest
  return-to-go seen instead (``"max_return"``), as in the earlier design.
* **Nothing in the rewards' units but the prior, which is a return**: linear TD from zero
  weights scales with the rewards at any step size, and the prior scales with the returns, so
  rewards times c > 0 give the same actions and Q times c (tested: a prior fixed in reward
  units breaks it). The step moves Q(s, a) by a fixed fraction of the TD error however many
  centres overlap (alpha / phi^T phi with the basis's alpha of 0.25; Dabney & Barto's bound is
  the alternative the any-task suite's ablation compares: in development runs it learned worse
  on all six tasks tried).
* **No epsilon**: greedy, with ties at random; optimism explores.
* **A unit of length per dimension from the task, not the user**: the observation space's
  bounds where they are finite and not absurdly wide, else the range of the states a uniform
  random policy reaches in ``PROBE_STEPS`` steps of a copy of the env (the user's env is not
  stepped when it has a registered id), widened by half. The clustering needs no more than a
  unit: a state beyond it becomes a centre like any other (the basis grows where the states
  go), so a range that widens as the agent learns costs centres, not correctness.
* **Resolution per dimension from a budget**: kernel width ``WIDTH`` (of a dimension's unit)
  up to ``BUDGET_DIMS`` dimensions; beyond, the width that keeps (1 / width)^d at
  (1 / WIDTH)^BUDGET_DIMS, so the centres needed to cover the unit cube stop growing
  exponentially with the dimension.

Developed with about 150 runs of it on seeds 7000-7001 of the any-task suite's tasks (disjoint
from every seed a report draws). The discount and R-max's prior replaced gamma = 1 with the
highest return-to-go after the shifted pendulum: on 2 runs of each of the suite's 13 tasks the
new design's mean return was higher on 8 (the shifted pendulum 2,924 against 2,103, the pendulum
-461 against -623, CartPole-v1 438 against 383, MountainCar-v0 with 5,000 steps -139 against
-160) and lower on 5 (Acrobot-v1 -183 against -161, Cart-Pole +1 664 against 724, three by less
than 4), the lower ones each within their two runs' spread. Two earlier findings shaped it: the
same width budget from 2 dimensions on (0.22 in 4-d) lost Acrobot (RL-Glue: 10,000 steps an
episode) and Cart-Pole (9 steps), so 4-d tasks keep 0.05; and in a 6-d cube whose whole volume
is reachable no method learned (make_agent, Fourier and tile coding all at the 1,000-step
limit), so okbc's 6-d task has 2 coordinates to move among 4 that drift. What is left open: the
optimism explores every cell it can reach, which in a task of many relevant dimensions is more
than any episode budget. Tried as a user would on a task in no file of okbc, Gymnasium's
LunarLander-v3 (8-d, rewards from -100 to +100, 1,000 steps; two runs of 200 episodes, seeds
7000-7001): mean return -284 and -278 against a uniform random policy's -210 (50 episodes),
worse than random for the first 100 episodes or so (-605 and -296 over the first 20) and
-131 to -137 over the last 60: below 0 on the any-task suite's normalised score. The prior
was the cause (it grew 86 centres, 344 features, in 100 episodes): R-max's bound assumes the
best reward can come at every step, and a one-off bonus (a landing's +100) made it about
100,000 against returns of a few hundred; with gamma = 1 and the highest return-to-go
instead (the ``horizon`` ablation) the first seed's mean was -215.

Tried after that on the suite's own tuning experiments (the 10 tuning runs of each of its 13
tasks) and on LunarLander-v3 (seeds 7000-7001), and not taken:

* **Optimism relative to the returns seen** in place of R-max's bound: the highest discounted
  return-to-go of any state so far, a truncated episode's tail valued at the prior itself (so
  that a shift still moves it by c / (1 - gamma)). LunarLander-v3 -176 and -200 (-166 and
  -169 with the prior kept at 0 or above), better than a random policy; but lower on the
  suite where R-max's bound is the right one: Cart-Pole with RL-Library's reward -1.0 against
  -0.5 (every return seen is a failure's, so the prior offers no optimism; R-max's is the
  reward 0 at every step), CartPole-v1 366 against 412, the shifted pendulum 2,736 against
  2,939 (less the shift: -664 against -461); p = 0.002, 0.037 and 0.002, Wilcoxon
  signed-rank over the 10 runs.
* **The best episode's reward per step, times H**, as the prior: LunarLander-v3 -287 and -269.
* **True online SARSA(lambda)** in place of SARSA(lambda): a higher mean on 10 of the 13 tasks
  (Acrobot-v1 -152 against -174, Mountain Car -144.5 against -148.8), none of them significant
  at 0.05 (Wilcoxon signed-rank over the 10 runs), and lower on all three Cart-Pole tasks
  (598 against 652, CartPole-v1 384 against 412) and on LunarLander-v3 (-291 and -429).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from okbc.agents.base import (
    RMAX_PRIOR,
    RUNNING_PRIOR,
    SAMPLED_STEPS,
    check_spaces,
    random_states,
    resolve_env,
)
from okbc.agents.sarsa_lambda import SarsaLambda
from okbc.bases.optimistic_clustering import OptimisticClustering

PROBE_STEPS = SAMPLED_STEPS  # random-policy steps measuring the range a space does not state
WIDENING = 0.5  # of the range, on each side: a learned policy goes further than a random one
# A declared span this many times the probe's range is no unit of length (float32's largest
# number as a bound, a 10^6 m wall around a 1 m task).
ABSURD_SPAN = 1000.0
WIDTH = 0.05  # optimistic clustering's width, developed on 2-d and 4-d tasks
BUDGET_DIMS = 4


# What the any-task report's ablation removes, one ingredient each (not settings of the agent:
# make_agent has none).
ABLATIONS = {
    "optimism": "Q = 0 where nothing was learned (prior_value 0), not R-max's bound",
    "horizon": "γ = 1 and the highest return-to-go seen as the prior, not a discount from the "
    "horizon",
    "normalised_step": "Dabney & Barto's bound on α (from 1) instead of α÷φᵀφ",
    "greedy": "epsilon-greedy with epsilon = 0.1 instead of greedy",
    "units": "the task's own table of state bounds (okbc.envs' state_bounds), not the probe's",
    "budget": "width 0.05 in every dimension, however many",
}


def make_agent(env: gym.Env | str, seed: int | None = None) -> SarsaLambda:
    """okbc's recommended agent for ``env`` (a ``gymnasium.Env`` or a registered id, with a
    1-D Box observation and Discrete actions), ready to ``learn``; the module docstring says
    what it is and why.

    Parameters
    ----------
    env : gymnasium.Env or str
        The task. Where its observation space leaves a dimension unbounded (or absurdly wide),
        ``PROBE_STEPS`` random-policy steps of a copy made from its registered id (or, where
        no copy can be made, of ``env`` itself: the agent reseeds it) measure that dimension's
        range.
    seed : int or None
        Seeds the agent, its env and the probe.
    """
    return ablated(env, seed)


def ablated(env: gym.Env | str, seed: int | None = None, without: str | None = None) -> SarsaLambda:
    """make_agent's agent, or with ``without`` (a key of :data:`ABLATIONS`) that ingredient
    removed: the ablation the any-task report measures."""
    env = resolve_env(env)
    if env is None:
        raise TypeError("make_agent needs an environment, got None")
    if without is not None and without not in ABLATIONS:
        raise ValueError(f"ablation must be one of {sorted(ABLATIONS)}, got {without!r}")
    space, _ = check_spaces(env)
    table = getattr(env.unwrapped, "state_bounds", None) if without == "units" else None
    bounds = table if table is not None else state_bounds(env, seed)  # no probe it would drop
    width = WIDTH if without == "budget" else width_for(space.shape[0])
    basis = OptimisticClustering(width=width, state_bounds=bounds)
    steps = None if without == "horizon" else horizon(env)
    gamma = 1.0 if steps is None else 1.0 - 1.0 / steps
    prior = 0.0 if without == "optimism" else RUNNING_PRIOR if gamma == 1.0 else RMAX_PRIOR
    step = {"alpha_bound": True} if without == "normalised_step" else {}
    epsilon = 0.1 if without == "greedy" else 0.0
    return SarsaLambda(
        env, basis, gamma=gamma, prior_value=prior, epsilon=epsilon, seed=seed, **step
    )


def horizon(env: gym.Env) -> int | None:
    """The most steps an episode of ``env`` lasts: its time limit (the spec's), else its own
    step cap (okbc's RL-Glue tasks' ``max_steps``), else None (no bound known)."""
    limit = env.spec.max_episode_steps if env.spec is not None else None
    if limit is None:
        limit = getattr(env.unwrapped, "max_steps", None)
    if isinstance(limit, int) and not isinstance(limit, bool) and limit >= 1:
        return limit
    return None


def width_for(n_dims: int) -> float:
    """The kernel width of every dimension (module docstring)."""
    if n_dims <= BUDGET_DIMS:
        return WIDTH
    return float(WIDTH ** (BUDGET_DIMS / n_dims))


def state_bounds(env: gym.Env, seed: int | None) -> list[list[float]] | None:
    """The (low, high) pairs that scale states: the space's own (``None``) unless a dimension
    is unbounded or wider than ``ABSURD_SPAN`` times the range a random policy reaches."""
    space = env.observation_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    finite = np.isfinite(low) & np.isfinite(high)
    seen = probe_states(env, seed)
    seen_low, seen_high = seen.min(axis=0), seen.max(axis=0)
    seen_span = seen_high - seen_low
    with np.errstate(over="ignore", invalid="ignore"):
        declared = np.where(finite, high - low, np.inf)
    keep = finite & np.isfinite(declared) & (declared <= ABSURD_SPAN * seen_span)
    if keep.all():
        return None
    # A dimension the probe never saw move gets a unit of its magnitude (1 at 0).
    span = np.where(seen_span > 0, seen_span, np.maximum(np.abs(seen_low), 1.0))
    margin = WIDENING * span
    lo = np.where(keep, low, seen_low - margin)
    hi = np.where(keep, high, seen_high + margin)
    return [[float(a), float(b)] for a, b in zip(lo, hi, strict=True)]


def probe_states(env: gym.Env, seed: int | None, steps: int = PROBE_STEPS) -> np.ndarray:
    """The observations of ``steps`` uniform random actions (resetting at every episode's
    end), from a copy of ``env`` made from its spec (its registered id and wrappers), else
    (no id, or a wrapper that cannot be made again) from ``env`` itself."""
    probe_seed, action_seed = (
        int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(4)[3].spawn(2)
    )
    probe = env
    if env.spec is not None:
        try:  # with the env's wrappers, which may change what it observes
            probe = gym.make(env.spec)
        except (ValueError, TypeError, gym.error.Error):  # a wrapper that cannot be remade
            probe = env
    try:
        states = random_states(probe, steps, probe_seed, action_seed)
    finally:
        if probe is not env:
            probe.close()
    if not np.isfinite(states).all():
        raise ValueError("the environment returned non-finite observations to random actions")
    return states
