"""okbc: reinforcement learning with online basis construction.

The kernel-clustering basis of Tziortziotis & Blekas (SETN 2012), the Fourier basis, SARSA(lambda)
and the paper's three tasks, compiled with numba. ``import okbc`` registers the tasks with
Gymnasium (see :mod:`okbc.envs`).
"""

from okbc.envs import register_envs

__version__ = "0.1.0"

register_envs()
