"""Environments of the paper's experiments, registered with gymnasium (needs gymnasium).

    import gcmlite.envs, gymnasium
    env = gymnasium.make("gcmlite/StatelessCartPole-v0")
    env = gymnasium.make("gcmlite/Concentration-v0", num_cards=8)   # see gcmlite.concentration
    env = gymnasium.make("gcmlite/Navigation-v0")                   # see gcmlite.navigation

Stateless CartPole (the paper's "partially observable cartpole"): gymnasium's own CartPole
dynamics, rewards and termination (pole beyond 12 degrees, cart beyond 2.4 m), 200-step
episodes as in CartPole-v0, solved at a mean return of 195 — but the observation holds only
the cart position x and the pole angle theta. The velocities, which the classic controller
needs, must be inferred from the past: a memoryless policy cannot balance the pole for long.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

__all__ = ["StatelessCartPole", "STATELESS_CARTPOLE", "Concentration", "CONCENTRATION", "NavigationEnv", "NAVIGATION"]

STATELESS_CARTPOLE = "gcmlite/StatelessCartPole-v0"


class StatelessCartPole(CartPoleEnv):
    """CartPole observing (x, theta) only; everything else is gymnasium's CartPoleEnv."""

    OBSERVED = np.array([0, 2])  # x, theta of CartPole's (x, x_dot, theta, theta_dot)

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        full = self.observation_space
        self.observation_space = spaces.Box(full.low[self.OBSERVED], full.high[self.OBSERVED], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        return obs[self.OBSERVED], info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs[self.OBSERVED], reward, terminated, truncated, info


if STATELESS_CARTPOLE not in gymnasium.registry:
    gymnasium.register(id=STATELESS_CARTPOLE, entry_point=StatelessCartPole, max_episode_steps=200,
                       reward_threshold=195.0)

from .concentration import CONCENTRATION, Concentration  # noqa: E402,F401  (registers the card game)
from .navigation import NAVIGATION, NavigationEnv, NavigationVectorEnv  # noqa: E402,F401  (registers the 2D world)

# Vector envs faster than gymnasium's SyncVectorEnv for an env id, with the same results.
VECTOR_ENVS = {NAVIGATION: NavigationVectorEnv}
