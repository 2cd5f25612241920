"""The agent: a memory model between running normalisations and the policy and value heads."""
from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium
import numpy as np
import torch
from torch import nn

from ..core import GCM, DensePrior, EmptyPrior, IdentityPrior, LearnedPrior, SpatialPrior, TemporalPrior
from ..memories import DNC, GRU, LSTM, MLP, GTrXL
from .config import MEMORY_MODELS, PRIORS, PPOConfig, config_of


def prior_names(config: PPOConfig) -> tuple[str, ...]:
    """The priors ``config.gcm_prior`` names, joined by "+": "temporal+identity" -> both."""
    return tuple(config.gcm_prior.split("+"))


def make_prior(config: PPOConfig, layout: dict[str, slice] | None = None, obs_size: int | None = None):
    """The union of the priors named in ``config.gcm_prior``; ``layout`` names the parts of the
    observation (the environment's ``layout``), which the identity and spatial priors read;
    ``obs_size`` is the observation's size, which a learned prior with ``learned_obs`` reads."""
    def part(name):
        if layout is None or name not in layout:
            raise ValueError(f"prior {config.gcm_prior!r} reads the observation part {name!r}, which the "
                             f"environment's layout does not have (layout: {sorted(layout or {})})")
        return layout[name]

    priors = []
    for name in prior_names(config):
        if name == "empty":
            priors.append(EmptyPrior())
        elif name == "dense":
            priors.append(DensePrior())
        elif name == "temporal":
            priors.append(TemporalPrior(tuple(config.gcm_offsets)))
        elif name == "identity":
            a, b = config.identity_keys
            priors.append(IdentityPrior(part(a), part(b), ignore=0.0))
        elif name == "spatial":
            priors.append(SpatialPrior(config.spatial_radius, part("position")))
        elif name == "ahead":
            ahead = LookAhead(part("position"), part("heading"), config.ahead_step)
            priors.append(SpatialPrior(config.spatial_radius, part("position"), query=ahead))
        elif name == "learned":
            priors.append(learned_prior(config, obs_size))
        else:
            raise ValueError(f"unknown prior {name!r} in gcm_prior={config.gcm_prior!r}; choose from {PRIORS}")
    prior = priors[0]
    for p in priors[1:]:
        prior = prior | p
    return prior


class LookAhead:
    """The place a forward step of ``step`` would reach, from the navigation world's observation:
    its position is metres ahead of and left of the start, its heading the sine and cosine of
    the angle turned since the start, so one step on is position + step (cos, sin). The query
    of the ahead prior: (B, M, F) -> (B, M, 2)."""

    def __init__(self, position: slice, heading: slice, step: float):
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"ahead_step must be a finite distance > 0; got {step!r}")
        self.position, self.heading, self.step = position, heading, float(step)

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        sin, cos = obs[..., self.heading].unbind(-1)
        return obs[..., self.position] + self.step * torch.stack([cos, sin], dim=-1)


def learned_prior(config: PPOConfig, obs_size: int | None) -> LearnedPrior:
    """The learned prior of ``config``: phi over positional encodings, and over the
    observations too when ``config.learned_obs``."""
    if config.learned_obs and obs_size is None:
        raise ValueError("learned_obs=True needs the observation size (make_prior's obs_size)")
    return LearnedPrior(config.hidden_size, k=config.learned_k, obs_size=obs_size if config.learned_obs else None)


def make_memory(config: PPOConfig, obs_size: int, layout: dict[str, slice] | None = None) -> nn.Module:
    """The memory model named by ``config.memory``, with hidden size |z|."""
    h = config.hidden_size
    if config.memory in ("gcm", "gcml"):
        prior = learned_prior(config, obs_size) if config.memory == "gcml" else make_prior(config, layout, obs_size)
        return GCM(obs_size, h, prior, num_graph_layers=config.gcm_graph_layers, aggregation=config.gcm_aggregation)
    models = {"mlp": MLP, "lstm": LSTM, "gru": GRU, "gtrxl": GTrXL, "dnc": DNC}
    if config.memory not in models:
        raise ValueError(f"unknown memory {config.memory!r}; choose one of {MEMORY_MODELS}")
    return models[config.memory](obs_size, h)


class RunningNorm(nn.Module):
    """A running mean and variance of a stream of vectors, and the normalisation by them.

    ``update(x)`` folds a batch (..., F) into the statistics (Chan et al.'s parallel form of
    Welford's update, in float64); ``norm(x)`` is (x - mean) / sqrt(var + 1e-8), clipped to
    +-``clip``, except the features where ``keep`` is True, which pass through unchanged. The
    statistics are buffers: they are saved with the module's ``state_dict``.
    """

    def __init__(self, size: int, keep: torch.Tensor | None = None, clip: float = 10.0):
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))  # as gymnasium's RunningMeanStd
        self.register_buffer("keep", torch.zeros(size, dtype=torch.bool) if keep is None else keep.clone())

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, self.mean.shape[0]).double()  # (n, F)
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        delta, total = mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + var * n + delta ** 2 * self.count * n / total) / total)
        self.count.copy_(total)

    def norm(self, x: torch.Tensor) -> torch.Tensor:
        scaled = ((x.double() - self.mean) / torch.sqrt(self.var + 1e-8)).clamp(-self.clip, self.clip)
        return torch.where(self.keep, x.double(), scaled).to(x.dtype)


class Agent(nn.Module):
    """A memory model followed by a policy head and a value head, both linear, and the running
    statistics that normalise its observations (``obs_norm``) and its rewards (``return_norm``,
    of the discounted return; the value head predicts returns in those normalised units). With
    ``predict_reward``, a third linear head, ``reward``, reads the belief for the loss of
    ``PPOConfig.reward_aux`` (else ``reward`` is None)."""

    def __init__(self, memory: nn.Module, num_actions: int, obs_norm: RunningNorm | None = None,
                 return_norm: RunningNorm | None = None, predict_reward: bool = False):
        super().__init__()
        self.memory = memory
        self.policy = nn.Linear(memory.hidden_size, num_actions)
        self.value = nn.Linear(memory.hidden_size, 1)
        nn.init.orthogonal_(self.policy.weight, 0.01)  # a near-uniform first policy
        nn.init.zeros_(self.policy.bias)
        self.reward = None
        if predict_reward:  # zero weights, drawn from nothing: the other weights are as without it
            with torch.random.fork_rng(devices=[]):
                self.reward = nn.Linear(memory.hidden_size, 3)
            nn.init.zeros_(self.reward.weight)
            nn.init.zeros_(self.reward.bias)
        self.obs_norm, self.return_norm = obs_norm, return_norm

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """The memory's input for raw observations ``obs`` (..., F): normalised if the agent
        normalises, else ``obs`` itself."""
        return obs if self.obs_norm is None else self.obs_norm.norm(obs)

    def forward(self, obs, state=None, start=None):
        """Raw observations (B, T, F) -> logits (B, T, A), values (B, T), state."""
        return self.heads(self.normalize(obs), state, start)

    def heads(self, inputs, state=None, start=None):
        """The same on inputs already normalised (what rollouts store and replays read)."""
        logits, value, state, _ = self.heads_and_belief(inputs, state, start)
        return logits, value, state

    def heads_and_belief(self, inputs, state=None, start=None):
        """:meth:`heads`, and the belief (B, T, |z|) the heads read."""
        y, state = self.memory(inputs, state, start)
        return self.policy(y), self.value(y).squeeze(-1), state, y


def orthogonal_init(agent: Agent) -> Agent:
    """CleanRL's initialisation: every linear layer of the memory orthogonal with gain sqrt 2,
    LSTM and GRU weights orthogonal with gain 1, the policy head 0.01, the value head 1; biases
    0. Other parameters (GTrXL's gate bias, LayerNorms) keep their own initialisation."""
    for module in agent.memory.modules():
        if isinstance(module, nn.Linear):
            nn.init.orthogonal_(module.weight, math.sqrt(2))
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, (nn.LSTM, nn.GRU)):
            for name, param in module.named_parameters():
                (nn.init.orthogonal_(param, 1.0) if "weight" in name else nn.init.zeros_(param))
    nn.init.orthogonal_(agent.policy.weight, 0.01)
    nn.init.orthogonal_(agent.value.weight, 1.0)
    nn.init.zeros_(agent.policy.bias)
    nn.init.zeros_(agent.value.bias)
    return agent


#: The observation parts that the priors read in their own units (card values, positions):
#: observation normalisation leaves them as they are, for every model alike.
RAW_PARTS = ("pointer_value", "flipped_value", "position")


def make_agent(config: PPOConfig, env) -> "Agent":
    """The agent of ``config`` for one environment: its observation size, its actions, and the
    named parts of its observation (``env.unwrapped.layout``, read by the identity and spatial
    priors, and left unnormalised)."""
    layout = getattr(env.unwrapped, "layout", None)
    size = int(np.prod(env.observation_space.shape))
    memory = make_memory(config, size, layout)
    obs_norm = return_norm = None
    if config.obs_norm:
        keep = torch.zeros(size, dtype=torch.bool)
        # the priors read these parts as the world gives them; the ahead prior reads the heading too
        ahead = config.memory == "gcm" and "ahead" in prior_names(config)
        raw = RAW_PARTS + (("heading",) if ahead else ())
        for name in raw:
            if layout and name in layout:
                keep[layout[name]] = True
        obs_norm = RunningNorm(size, keep)
    if config.reward_norm:
        return_norm = RunningNorm(1)
    agent = Agent(memory, int(env.action_space.n), obs_norm, return_norm, predict_reward=config.reward_aux > 0)
    return orthogonal_init(agent) if config.ortho_init else agent


def load_agent(path: str | Path) -> tuple[Agent, dict]:
    """The trained agent of a results file (its JSON, with the weights beside it), and the result.
    The agent carries the normalisation statistics it was trained with: call it on raw
    observations (``agent(obs)``), or feed ``agent.normalize(obs)`` to ``agent.memory``."""
    path = Path(path)
    result = json.loads(path.with_suffix(".json").read_text())
    weights = path.with_suffix(".pt")
    if not weights.exists():
        raise FileNotFoundError(f"no weights at {weights}: the run that wrote {path.name} did not save them")
    config = config_of(result)
    env = gymnasium.make(config.env_id, **config.env_kwargs)
    agent = make_agent(config, env)
    agent.load_state_dict(torch.load(weights, weights_only=True))
    env.close()
    return agent.eval(), result
