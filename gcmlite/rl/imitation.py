"""Imitation: train a memory to copy a scripted player, to ask what a memory *can* represent.

A reinforcement learning result mixes two questions: can the memory represent a good policy
at all, and does the learning algorithm find it within the budget? Imitation answers the first
on its own. A scripted player (for example
:class:`gcmlite.worlds.concentration.RememberingPlayer`) plays whole games; the memory, with a linear
policy head, is trained by cross-entropy to predict the player's action at every step from
the observations so far (behaviour cloning); then the clone plays on its own, one step at a
time, choosing its most likely action. If a memory cannot imitate a good player, no amount of
PPO will make it play well; if it can, a weak PPO result is a matter of optimisation.

    obs, actions, returns = record_games(env, lambda: RememberingPlayer(8), 2000, seed=0)
    agent = clone(GCM(obs.shape[-1], 32, prior), obs, actions, num_actions=3, steps=1500)
    scores = play(agent, env, 100, seed=10_000)

A clone can also start PPO (a warm start, ``PPOConfig.warm_start``): :func:`warm_start` clones
one of the :data:`WARM_PLAYERS` into an agent's memory and policy head, so that training begins
from the player's competence rather than from a uniform policy.

Episodes of different lengths are padded at the end with zero observations and an ignored
action; the memories are causal, so the padding never changes the steps before it.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from torch import nn

__all__ = ["record_games", "clone", "play", "warm_start", "WARM_PLAYERS", "IGNORE", "linear_probe"]

IGNORE = -100  # the padded action: cross_entropy's ignore_index


def record_games(env, make_player: Callable[[], object], num_games: int, seed: int = 0):
    """Play ``num_games`` games with fresh players (``make_player().act(obs) -> action``) on
    seeds seed, seed + 1, ...; returns obs (G, T, F) float32, actions (G, T) int64 (IGNORE
    after a game's end) and the games' returns (G,)."""
    if num_games < 1:
        raise ValueError(f"num_games must be >= 1; got {num_games}")
    games, returns = [], []
    for g in range(num_games):
        player = make_player()
        obs, _ = env.reset(seed=seed + g)
        xs, acts, total, done = [], [], 0.0, False
        while not done:
            action = int(player.act(obs))
            xs.append(np.asarray(obs, dtype=np.float32))
            acts.append(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            total, done = total + float(reward), terminated or truncated
        games.append((np.stack(xs), np.array(acts)))
        returns.append(total)
    T = max(len(a) for _, a in games)
    F = games[0][0].shape[-1]
    obs = np.zeros((num_games, T, F), dtype=np.float32)
    actions = np.full((num_games, T), IGNORE, dtype=np.int64)
    for g, (x, a) in enumerate(games):
        obs[g, :len(a)], actions[g, :len(a)] = x, a
    return torch.from_numpy(obs), torch.from_numpy(actions), np.array(returns)


class Clone(nn.Module):
    """A memory followed by a linear policy head."""

    def __init__(self, memory: nn.Module, num_actions: int):
        super().__init__()
        self.memory, self.policy = memory, nn.Linear(memory.hidden_size, num_actions)

    def forward(self, obs, state=None, start=None):
        y, state = self.memory(obs, state, start)
        return self.policy(y), state


def clone(memory: nn.Module, obs: torch.Tensor, actions: torch.Tensor, num_actions: int, steps: int = 1500,
          batch_size: int = 64, lr: float = 3e-3, seed: int = 0) -> Clone:
    """Behaviour cloning: Adam on the cross-entropy of the recorded actions, ``steps`` minibatches
    of whole games drawn with replacement. Returns the clone (memory + head) in eval mode, with
    its training losses in ``clone.losses``."""
    if obs.dim() != 3 or actions.shape != obs.shape[:2]:
        raise ValueError(f"obs must be (G, T, F) and actions (G, T); got {tuple(obs.shape)} and {tuple(actions.shape)}")
    if actions.dtype != torch.int64:
        raise TypeError(f"actions must be int64 (class indices); got {actions.dtype}")
    torch.manual_seed(seed)
    agent = Clone(memory, num_actions)
    optimizer = torch.optim.Adam(agent.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(steps):
        idx = torch.randint(len(obs), (batch_size,), generator=generator)
        logits, _ = agent(obs[idx])  # (b, T, A): whole games in one parallel call
        loss = nn.functional.cross_entropy(logits.reshape(-1, num_actions), actions[idx].reshape(-1),
                                           ignore_index=IGNORE)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    agent.losses = losses
    return agent.eval()


def linear_probe(features: torch.Tensor, labels: torch.Tensor, fit_games: int, steps: int = 500,
                 lr: float = 0.01, seed: int = 0) -> float:
    """Does a belief hold a yes/no answer in a form a linear read-out can use? Fits logistic
    regression from ``features`` (G, T, H) to ``labels`` (G, T: 0, 1, or IGNORE where a step
    asks nothing) on the first ``fit_games`` games (features standardised by their statistics,
    full-batch Adam, ``steps`` steps) and returns its accuracy on the other games. A policy
    head is linear too: what this probe cannot read, the head reads no better."""
    if features.dim() != 3 or labels.shape != features.shape[:2]:
        raise ValueError(f"features (G, T, H) and labels (G, T) expected; got {tuple(features.shape)} "
                         f"and {tuple(labels.shape)}")
    if not 0 < fit_games < len(features):
        raise ValueError(f"fit_games must leave games on both sides of the split; got {fit_games} of {len(features)}")
    asked = labels != IGNORE
    if not bool(((labels[asked] == 0) | (labels[asked] == 1)).all()):
        raise ValueError("labels must be 0, 1 or IGNORE")
    fit, held = asked.clone(), asked.clone()
    fit[fit_games:], held[:fit_games] = False, False
    x, y = features.detach().float(), labels.float()
    mu, sd = x[fit].mean(0), x[fit].std(0) + 1e-6
    head = nn.Linear(x.shape[-1], 1)
    with torch.no_grad():  # initial weights of the seed's, whatever the global generator holds
        g = torch.Generator().manual_seed(seed)
        bound = 1 / x.shape[-1] ** 0.5
        head.weight.uniform_(-bound, bound, generator=g)
        head.bias.uniform_(-bound, bound, generator=g)
    optimizer = torch.optim.Adam(head.parameters(), lr=lr)
    inputs, targets = (x[fit] - mu) / sd, y[fit]  # standardised once: the same numbers at every step
    for _ in range(steps):
        loss = nn.functional.binary_cross_entropy_with_logits(head(inputs)[:, 0], targets)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        guess = (head((x[held] - mu) / sd)[:, 0] > 0).float()
    return float((guess == y[held]).float().mean())


@torch.inference_mode()
def play(agent: Clone, env, num_games: int, seed: int = 0) -> np.ndarray:
    """The returns of ``num_games`` games (seeds seed, seed + 1, ...) played by the clone, one
    step at a time with its memory state carried along, choosing the most likely action."""
    returns = []
    for g in range(num_games):
        obs, _ = env.reset(seed=seed + g)
        state, total, done = None, 0.0, False
        while not done:
            logits, state = agent(torch.as_tensor(np.asarray(obs, dtype=np.float32))[None, None], state)
            obs, reward, terminated, truncated, _ = env.step(int(logits[0, 0].argmax()))
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    return np.array(returns)


# -- warm starts ---------------------------------------------------------------------------
class _Reads:
    """Adapts a player that reads the world (``act(env)``, as the navigation players do) to
    :func:`record_games`, which hands a player the observation."""

    def __init__(self, env, player):
        self.env, self.player = env, player

    def act(self, obs):
        return self.player.act(self.env)


def _reactive(env, seed, **kwargs):
    from ..worlds.navigation import ReactivePlayer

    return _Reads(env, ReactivePlayer(**kwargs, seed=seed))


def _remembering(env, seed, **kwargs):
    from ..worlds.concentration import RememberingPlayer

    return RememberingPlayer(env.unwrapped.num_cards, **kwargs)


#: Scripted players a warm start can clone: name -> (env, seed, **kwargs) -> player. "reactive"
#: is navigation's memoryless walker (kwargs: clear, turn_prob); "remembering" is the
#: concentration game's player with perfect memory.
WARM_PLAYERS = {"reactive": _reactive, "remembering": _remembering}
WARM_DEFAULTS = {"games": 100, "steps": 1000, "games_seed": 7_000}


def warm_start(agent, env, spec: dict, seed: int = 0) -> dict:
    """Clone a scripted player into ``agent`` (a :class:`gcmlite.rl.Agent`), in place: record
    ``spec["games"]`` games of the player ``spec["player"]`` (one of :data:`WARM_PLAYERS`, built
    with the keyword arguments ``spec["kwargs"]``) on env seeds ``games_seed``, ...; fold their
    observations into the agent's observation normaliser, if it has one, so the clone reads
    what PPO's rollouts will; then train the agent's memory and policy head by :func:`clone`
    for ``spec["steps"]`` minibatches (clone seed ``seed``). The value head is left as it was.
    Returns a summary: the player, its mean return on the recorded games, the clone's final
    loss, and the settings used."""
    if not isinstance(spec, dict):
        raise TypeError(f"warm_start takes a dict such as {{'player': 'reactive'}}; got {type(spec).__name__}")
    spec = dict(spec)
    if "player" not in spec:
        raise ValueError(f"warm_start needs a 'player', one of {sorted(WARM_PLAYERS)}; got {spec}")
    name = spec.pop("player")
    if name not in WARM_PLAYERS:
        raise ValueError(f"unknown warm-start player {name!r}; choose one of {sorted(WARM_PLAYERS)}")
    settings = {k: spec.pop(k, v) for k, v in WARM_DEFAULTS.items()}
    player_kwargs = spec.pop("kwargs", {})
    if spec:
        raise ValueError(f"unknown warm_start keys {sorted(spec)}; it takes player, kwargs and {sorted(WARM_DEFAULTS)}")
    for key in ("games", "steps"):
        if not isinstance(settings[key], int) or settings[key] < 1:
            raise ValueError(f"warm_start: {key} must be an integer >= 1; got {settings[key]!r}")
    make = WARM_PLAYERS[name]
    seeds = iter(range(10**9))
    obs, actions, returns = record_games(env, lambda: make(env, next(seeds), **player_kwargs), settings["games"],
                                         seed=settings["games_seed"])
    if agent.obs_norm is not None:
        agent.obs_norm.update(obs[actions != IGNORE])  # the played steps, not the padding
    inputs = agent.normalize(obs)
    copy = clone(agent.memory, inputs, actions, num_actions=agent.policy.out_features, steps=settings["steps"],
                 seed=seed)
    agent.policy.load_state_dict(copy.policy.state_dict())
    agent.train()  # clone() left the shared memory in eval mode
    return {"player": name, "player_return": float(np.mean(returns)),
            "clone_loss": float(np.mean(copy.losses[-50:])), **settings}
