"""Proximal policy optimisation with a memory model, in one file (needs gymnasium, tqdm).

    from gcmlite.ppo import PPOConfig, train
    result = train(PPOConfig(memory="gcm", total_steps=100_000, seed=0))

The loop, top to bottom:

1. Rollout. ``num_envs`` gymnasium environments step together for ``num_steps`` steps. The
   memory is called one step at a time, ``y, state = memory(o_t, state, start_t)``, where
   ``start_t`` marks the first observation of an episode, so the memory resets exactly there.
   The memory state at the start of the segment is stored. Observations are normalised by a
   running mean and variance, and rewards by a running spread of the discounted return, before
   anything reads them (both statistics are part of the agent, so they travel with it).
2. Advantages. Generalised advantage estimation (GAE) over the segment. An episode cut by the
   time limit is bootstrapped with the value of its final observation; one that ended in
   failure is not.
3. Update. ``update_epochs`` passes over the segment, minibatching by environment: each
   environment's whole segment is replayed in the parallel form in one memory call, either from
   the stored state (``replay="segment"``: truncated backpropagation through time, as CleanRL
   does for its LSTM) or from the first step of the episode running at the segment's start
   (``replay="episode"``: gradients reach back to the episode's first observation, as in the
   paper's configurations for concentration and navigation). The
   loss is the clipped surrogate of Schulman et al. (2017), a value loss clipped around the
   old values, an adaptive KL penalty (as in RLlib, the paper's PPO), and an entropy bonus;
   gradients are clipped by norm.

Before the first gradient step the replay recomputes exactly the rollout's log-probabilities
(ratio 1): the test suite checks this for every memory model.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium
import numpy as np
import torch
from torch import nn

from . import envs  # noqa: F401  (registers the environments)
from .bench import cpu_name, git_revision
from .gcm import GCM
from .graph import GraphState
from .learned import LearnedPrior
from .priors import DensePrior, EmptyPrior, IdentityPrior, SpatialPrior, TemporalPrior

__all__ = ["PPOConfig", "Agent", "RunningNorm", "Carry", "orthogonal_init", "replay_rows", "config_of", "LEGACY",
           "collect", "segment_advantages", "make_agent", "make_memory",
           "make_prior", "make_envs", "train", "load_agent", "play_episode",
           "MEMORY_MODELS", "PRIORS"]

MEMORY_MODELS = ("mlp", "lstm", "gru", "gtrxl", "dnc", "gcm", "gcml")
REPLAYS = ("segment", "episode")

#: "return_100" is the mean return of the last 100 finished episodes, RLlib's smoothing of the
#: training reward that the paper plots; "mean_return" is that of the iteration's episodes only.
SMOOTHING_EPISODES = 100


@dataclass
class PPOConfig:
    """Every knob of a run. Defaults: stateless CartPole, settings measured to learn on a CPU."""

    env_id: str = envs.STATELESS_CARTPOLE
    """gymnasium id of the environment"""
    env_kwargs: dict = field(default_factory=dict)
    """keyword arguments of gymnasium.make (e.g. num_cards for the concentration game)"""
    memory: str = "gcm"
    """one of MEMORY_MODELS"""
    hidden_size: int = 32
    """|z| of the memory model"""
    gcm_prior: str = "temporal"
    """prior of "gcm": names from PRIORS joined by "+" (a union), e.g. "temporal+identity\""""
    gcm_offsets: tuple[int, ...] = (1, 2)
    """the temporal prior: N(o_t) = {t - c for c in gcm_offsets}"""
    identity_keys: tuple[str, str] = ("pointer_value", "flipped_value")
    """the identity prior links o_i to o_t when part a of o_i equals part b of o_t (a, b: names
    in the environment's observation layout); empty parts never link"""
    spatial_radius: float = 1.0
    """the spatial prior links observations taken within this distance (the "position" part)"""
    gcm_graph_layers: int | None = None
    """how many of GCM's two layers are graph layers (1: the paper's FlatLocal); None: both"""
    gcm_aggregation: str = "sum"
    """aggregation of GCM's graph layers"""
    learned_k: int = 5
    """K of the learned prior ("gcml", or "learned" in gcm_prior)"""
    seed: int = 0
    """seeds the environments, the networks and the action sampling"""
    total_steps: int = 300_000
    """environment steps to train for"""
    num_envs: int = 8
    """environments stepped together"""
    num_steps: int = 32
    """rollout segment length per environment"""
    update_epochs: int = 20
    """passes over each segment"""
    num_minibatches: int = 1
    """minibatches per pass, split by environment"""
    learning_rate: float = 1e-3
    """Adam step size"""
    anneal_lr: bool = True
    """decay the step size linearly to 0 over the run (else constant)"""
    gamma: float = 0.98
    """discount"""
    obs_norm: bool = True
    """normalise observations by a running mean and variance, clipped to +-10 (the parts the
    priors read, card values and positions, keep their units)"""
    reward_norm: bool = True
    """divide rewards by a running standard deviation of the discounted return"""
    reward_scale: float = 1.0
    """rewards are multiplied by this for learning, after reward_norm (returns are reported unscaled)"""
    gae_lambda: float = 0.8
    """GAE lambda"""
    replay: str = "segment"
    """what an update backpropagates through: "segment" (from the stored state at its start) or
    "episode" (from the first step of each episode running in the segment)"""
    ortho_init: bool = True
    """CleanRL's orthogonal initialisation (hidden layers gain sqrt 2, LSTM/GRU gain 1, policy
    head 0.01, value head 1, biases 0); else torch's defaults"""
    clip_coef: float = 0.3
    """PPO clipping of the probability ratio"""
    vf_clip: float = 10.0
    """the value prediction may move at most this far from the old one per update"""
    vf_coef: float = 0.5
    """weight of the value loss"""
    ent_coef: float = 0.0
    """weight of the entropy bonus"""
    kl_coef: float = 0.2
    """initial coefficient of the KL penalty (0: no penalty)"""
    kl_target: float = 0.01
    """the KL coefficient adapts towards this KL per update (x1.5 above 2x, x0.5 below 0.5x)"""
    kl_coef_bounds: tuple[float, float] = (1e-3, 1.0)
    """the adaptive KL coefficient stays within these bounds"""
    kl_stop: float | None = None
    """end an update's passes early once the KL from the rollout's policy, measured before a
    gradient step, exceeds this multiple of kl_target (as Spinning Up's and Stable-Baselines3's
    target_kl do); None: always run all update_epochs"""
    max_grad_norm: float = 0.5
    """gradient clipping by global norm"""
    threads: int = 1
    """torch threads (policy calls are overhead-bound; one thread is fastest per run)"""
    progress: bool = True
    """show a progress bar"""
    extra: dict = field(default_factory=dict)
    """free-form notes stored with the results"""


#: Prior names of ``PPOConfig.gcm_prior``.
PRIORS = ("empty", "dense", "temporal", "identity", "spatial", "learned")


def make_prior(config: PPOConfig, layout: dict[str, slice] | None = None):
    """The union of the priors named in ``config.gcm_prior``; ``layout`` names the parts of the
    observation (the environment's ``layout``), which the identity and spatial priors read."""
    def part(name):
        if layout is None or name not in layout:
            raise ValueError(f"prior {config.gcm_prior!r} reads the observation part {name!r}, which the "
                             f"environment's layout does not have (layout: {sorted(layout or {})})")
        return layout[name]

    priors = []
    for name in config.gcm_prior.split("+"):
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
        elif name == "learned":
            priors.append(LearnedPrior(config.hidden_size, k=config.learned_k))
        else:
            raise ValueError(f"unknown prior {name!r} in gcm_prior={config.gcm_prior!r}; choose from {PRIORS}")
    prior = priors[0]
    for p in priors[1:]:
        prior = prior | p
    return prior


def make_memory(config: PPOConfig, obs_size: int, layout: dict[str, slice] | None = None) -> nn.Module:
    """The memory model named by ``config.memory``, with hidden size |z|."""
    h = config.hidden_size
    if config.memory in ("gcm", "gcml"):
        prior = LearnedPrior(h, k=config.learned_k) if config.memory == "gcml" else make_prior(config, layout)
        return GCM(obs_size, h, prior, num_graph_layers=config.gcm_graph_layers, aggregation=config.gcm_aggregation)
    from .baselines import DNC, GRU, LSTM, MLP, GTrXL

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
    of the discounted return; the value head predicts returns in those normalised units)."""

    def __init__(self, memory: nn.Module, num_actions: int, obs_norm: RunningNorm | None = None,
                 return_norm: RunningNorm | None = None):
        super().__init__()
        self.memory = memory
        self.policy = nn.Linear(memory.hidden_size, num_actions)
        self.value = nn.Linear(memory.hidden_size, 1)
        nn.init.orthogonal_(self.policy.weight, 0.01)  # a near-uniform first policy
        nn.init.zeros_(self.policy.bias)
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
        y, state = self.memory(inputs, state, start)
        return self.policy(y), self.value(y).squeeze(-1), state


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


def gae(rewards, values, next_values, dones, gamma, lam):
    """Advantages of a (T, N) segment. ``dones[t]``: the episode ended after step t;
    ``next_values[t]``: V of the observation after step t (0 where the episode ended)."""
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * next_values[t] - values[t]
        last = delta + gamma * lam * (1.0 - dones[t]) * last
        adv[t] = last
    return adv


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
        for name in RAW_PARTS:
            if layout and name in layout:
                keep[layout[name]] = True
        obs_norm = RunningNorm(size, keep)
    if config.reward_norm:
        return_norm = RunningNorm(1)
    agent = Agent(memory, int(env.action_space.n), obs_norm, return_norm)
    return orthogonal_init(agent) if config.ortho_init else agent


def segment_advantages(b: dict, gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE advantages and value targets (T, N) of a segment from :func:`collect`. V(o_{t+1}) is
    the next step's value, unless the episode ended after t (then its bootstrap, or 0)."""
    following = torch.cat([b["value"][1:], b["last_value"][None]], dim=0)  # (T, N)
    next_values = torch.where(b["done"].bool(), b["next_value"], following)
    advantages = gae(b["reward"], b["value"], next_values, b["done"], gamma, lam)
    return advantages, advantages + b["value"]


def make_envs(config: PPOConfig) -> gymnasium.vector.SyncVectorEnv:
    # SAME_STEP autoreset: the step that ends an episode returns the next episode's first
    # observation, and the last one in info["final_obs"].
    # Navigation's vector env encodes all the envs' images in one batch (same results, faster).
    fns = [lambda: gymnasium.make(config.env_id, **config.env_kwargs) for _ in range(config.num_envs)]
    vector = envs.VECTOR_ENVS.get(config.env_id, gymnasium.vector.SyncVectorEnv)
    return vector(fns, autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP)


@dataclass
class Carry:
    """What the rollout carries from one segment to the next."""

    obs: torch.Tensor  # (N, F) the current observation of each environment (raw)
    start: torch.Tensor  # (N,) bool: it is the first observation of an episode
    state: object  # the memory state before obs
    episode_return: np.ndarray  # (N,) return so far of each running episode
    episode_length: np.ndarray  # (N,)
    history: list = field(default_factory=list)  # per env, the memory's inputs (F,) of its episode before obs
    discounted: torch.Tensor | None = None  # (N,) discounted return so far, for reward normalisation

    @classmethod
    def begin(cls, agent: "Agent", vec, seed: int) -> "Carry":
        """Reset the environments (seeded) and start every row with an empty memory."""
        obs, _ = vec.reset(seed=seed)
        N = obs.shape[0]
        return cls(torch.as_tensor(obs, dtype=torch.float32), torch.ones(N, dtype=torch.bool),
                   agent.memory.initial_state(N), np.zeros(N), np.zeros(N, dtype=int), [[] for _ in range(N)],
                   torch.zeros(N, dtype=torch.float64))


def collect(agent: Agent, vec, carry: Carry, num_steps: int, sampler: torch.Generator, reward_scale: float = 1.0,
            gamma: float | None = None, learn: bool = True):
    """Step all environments ``num_steps`` times, calling the memory one step at a time.

    Returns the segment as a dict of (T, N, ...) tensors, the carry for the next segment, and
    the (return, length) of finished episodes. The dict holds "obs" (raw) and "input" (what the
    memory read: normalised by the agent's statistics as they were at that step), "state0"
    (the memory state at the segment's start) and "prefix" (per environment, the inputs (L, F)
    of its episode before the segment, for whole-episode replay). With ``learn`` the agent's
    running statistics are updated (observations before they are read; the discounted return,
    with ``gamma``, before a reward is scaled by it; an agent that normalises rewards needs it).
    """
    if agent.return_norm is not None and gamma is None:
        raise ValueError("this agent normalises rewards by the discounted return: pass collect(..., gamma=...)")
    keys = ("obs", "input", "start", "action", "logp", "logits", "value", "reward", "done", "next_value")
    buf = {k: [] for k in keys}
    state0, state, obs, start = carry.state.detach(), carry.state, carry.obs, carry.start
    ep_return, ep_length = carry.episode_return.copy(), carry.episode_length.copy()
    N = obs.shape[0]
    history = [list(h) for h in carry.history] if carry.history else [[] for _ in range(N)]
    prefix = [torch.stack(h) if h else torch.zeros(0, obs.shape[1]) for h in history]
    discounted = carry.discounted.clone() if carry.discounted is not None else torch.zeros(N, dtype=torch.float64)
    finished = []
    with torch.inference_mode():
        for _ in range(num_steps):
            if learn and agent.obs_norm is not None:
                agent.obs_norm.update(obs)
            x = agent.normalize(obs)  # (N, F)
            logits, value, state = agent.heads(x[:, None], state, start[:, None])  # (N, 1, A), (N, 1)
            logits, value = logits[:, 0], value[:, 0]
            action = torch.multinomial(torch.softmax(logits, -1), 1, generator=sampler)[:, 0]  # (N,)
            logp = torch.log_softmax(logits, -1).gather(1, action[:, None])[:, 0]
            obs_np, reward, terminated, truncated, info = vec.step(action.numpy())
            done = terminated | truncated
            # Bootstrap episodes cut by the time limit from their final observation, read by
            # the memory that saw the episode (the state before the reset).
            next_value = torch.zeros(N)
            cut = np.nonzero(truncated & ~terminated)[0]
            if len(cut):
                final = agent.normalize(torch.as_tensor(np.stack(info["final_obs"][cut]), dtype=torch.float32))
                rows = torch.as_tensor(cut)
                _, v_final, _ = agent.heads(final[:, None], state[rows], torch.zeros(len(cut), 1, dtype=torch.bool))
                next_value[rows] = v_final[:, 0]
            r = torch.as_tensor(reward, dtype=torch.float64)
            if agent.return_norm is not None:
                discounted = discounted * gamma + r
                if learn:
                    agent.return_norm.update(discounted[:, None])
                r = r / torch.sqrt(agent.return_norm.var[0] + 1e-8)
                discounted = torch.where(torch.as_tensor(done), 0.0, discounted)
            for key, val in (("obs", obs), ("input", x), ("start", start), ("action", action), ("logp", logp),
                             ("logits", logits), ("value", value), ("reward", (r * reward_scale).float()),
                             ("done", torch.as_tensor(done, dtype=torch.float32)), ("next_value", next_value)):
                buf[key].append(val)
            ep_return += reward
            ep_length += 1
            for i in range(N):  # the episode's inputs so far, for whole-episode replay
                if done[i]:
                    history[i] = []
                else:
                    history[i].append(x[i])
            for i in np.nonzero(done)[0]:
                finished.append((float(ep_return[i]), int(ep_length[i])))
                ep_return[i], ep_length[i] = 0.0, 0
            obs = torch.as_tensor(obs_np, dtype=torch.float32)
            start = torch.as_tensor(done)  # SAME_STEP autoreset: obs is already the new episode's
        # V of the next observation (its statistics are folded in when it is stepped on).
        _, last_value, _ = agent.heads(agent.normalize(obs)[:, None], state, start[:, None])
    batch = {k: torch.stack(v) for k, v in buf.items()}  # each (T, N, ...)
    batch["last_value"] = last_value[:, 0]  # (N,)
    batch["state0"] = state0
    batch["prefix"] = prefix
    return batch, Carry(obs, start, state, ep_return, ep_length, history, discounted), finished


def replay_rows(memory: nn.Module, b: dict, replay: str) -> tuple[torch.Tensor, torch.Tensor, object, torch.Tensor]:
    """What an update replays for each environment of the segment ``b`` (from :func:`collect`):
    inputs (N, L, F), start flags (N, L), the memory state to replay from, and the columns
    (N, T) of the segment's steps within the L replayed ones.

    ``"segment"``: the segment itself, from the state stored at its start (L = T).
    ``"episode"``: the steps of the episode running at the segment's start that came before it
    (the "prefix"), then the segment, from an empty memory; rows are padded at the end to the
    longest, and a causal memory's outputs at the real steps do not see the padding.
    """
    x, start = b["input"].transpose(0, 1), b["start"].transpose(0, 1)  # (N, T, F), (N, T)
    N, T, F = x.shape
    if replay == "segment":
        return x, start, b["state0"], torch.arange(T).expand(N, T)
    if replay != "episode":
        raise ValueError(f"unknown replay {replay!r}; choose one of {REPLAYS}")
    lengths = torch.tensor([p.shape[0] for p in b["prefix"]])  # (N,)
    L = int(lengths.max()) + T
    rows, flags = torch.zeros(N, L, F), torch.zeros(N, L, dtype=torch.bool)
    for n, p in enumerate(b["prefix"]):
        k = p.shape[0]
        rows[n, :k], rows[n, k:k + T] = p, x[n]
        flags[n, k:k + T] = start[n]
        flags[n, 0] = True
    columns = lengths[:, None] + torch.arange(T)  # (N, T)
    return rows, flags, episode_start_state(memory, b["state0"], start[:, 0]), columns


def episode_start_state(memory: nn.Module, state0, first_start: torch.Tensor):
    """An empty memory from which to replay each row's current episode from its first step.

    For GCM it keeps each row's noise seed and names the episode the replay begins, so the
    learned prior draws the edges the rollout drew: the episode the stored state holds, or the
    next one where the segment begins with a start on a row that held an episode."""
    if isinstance(state0, GraphState):
        begun = (first_start & (state0.length > 0)).long()
        z = tuple(t[:, :0] for t in state0.z)
        return GraphState(z, torch.zeros_like(state0.length), state0.seed.clone(), state0.episode + begun)
    return memory.initial_state(state0.batch_size)


def train(config: PPOConfig, out: str | Path | None = None, revision: str | None = None) -> dict:
    """Train an agent; returns (and writes to ``out`` as JSON) the config, the git revision, the
    torch version, the processor (see ``bench.cpu_name``) and one row of metrics per iteration.
    The trained agent is in ``result["agent"]``; with ``out``, its weights (and its running
    normalisation statistics) are also written beside the JSON (same name, ``.pt``; see
    :func:`load_agent`). ``revision``: that of the code running, if the caller read it when
    the code was loaded."""
    revision = revision or git_revision()  # of the code that runs, taken before it does
    if config.replay not in REPLAYS:
        raise ValueError(f"unknown replay {config.replay!r}; choose one of {REPLAYS}")
    if config.kl_stop is not None and not config.kl_stop > 0:
        raise ValueError(f"kl_stop must be a positive multiple of kl_target, or None; got {config.kl_stop!r}")
    lo, hi = config.kl_coef_bounds
    if not 0 <= lo <= hi:
        raise ValueError(f"kl_coef_bounds must be (low, high) with 0 <= low <= high; got {config.kl_coef_bounds}")
    torch.set_num_threads(config.threads)
    vec = make_envs(config)
    torch.manual_seed(config.seed)  # after the environments, whatever they load, so the agent's init is the seed's
    agent = make_agent(config, vec.envs[0])
    optimizer = torch.optim.Adam(agent.parameters(), lr=config.learning_rate, eps=1e-5)
    sampler = torch.Generator().manual_seed(config.seed)
    N, T = config.num_envs, config.num_steps
    if N % config.num_minibatches:
        raise ValueError(f"num_envs={N} must be a multiple of num_minibatches={config.num_minibatches}")
    iterations = math.ceil(config.total_steps / (N * T))
    kl_coef = config.kl_coef
    kl_limit = math.inf if config.kl_stop is None else config.kl_stop * config.kl_target

    carry = Carry.begin(agent, vec, config.seed)
    rows, t0, steps, recent = [], time.perf_counter(), 0, []
    bar = _progress(iterations, config)
    for iteration in range(iterations):
        if config.anneal_lr:
            optimizer.param_groups[0]["lr"] = config.learning_rate * (1 - iteration / iterations)
        # 1. Rollout: one memory step per environment step.
        b, carry, finished = collect(agent, vec, carry, T, sampler, config.reward_scale, config.gamma)
        steps += N * T

        # 2. Advantages.
        advantages, returns = segment_advantages(b, config.gamma, config.gae_lambda)

        # 3. Update: replay each environment's segment (from its stored state, or from its
        # episode's first step) in parallel; the loss reads the segment's steps.
        x, start, state, columns = replay_rows(agent.memory, b, config.replay)
        seq = {k: b[k].transpose(0, 1) for k in ("action", "logp", "logits", "value")}  # (N, T, ...)
        adv, ret = advantages.T, returns.T  # (N, T)
        envs_per_batch = N // config.num_minibatches
        stats, epochs = [], 0
        for epoch in range(config.update_epochs):
            order = torch.randperm(N, generator=sampler)
            for first in range(0, N, envs_per_batch):
                idx = order[first:first + envs_per_batch]
                width = int(columns[idx].max()) + 1  # the replayed columns this minibatch needs
                logits, value, _ = agent.heads(x[idx, :width], state[idx], start[idx, :width])  # (n, L, A), (n, L)
                col = columns[idx]  # (n, T)
                logits = logits.gather(1, col[..., None].expand(-1, -1, logits.shape[-1]))  # (n, T, A)
                value = value.gather(1, col)  # (n, T)
                stats.append(_ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret,
                                       kl_limit))
                if stats[-1]["stopped"]:
                    break
            if stats[-1]["stopped"]:  # the policy moved far enough for this update
                break
            epochs += 1  # passes completed
        kl = float(np.mean([s["kl"] for s in stats[-config.num_minibatches:]]))
        if kl > 2.0 * config.kl_target:  # RLlib's adaptive KL coefficient, kept within bounds
            kl_coef = min(max(kl_coef * 1.5, lo), hi)
        elif kl < 0.5 * config.kl_target:
            kl_coef = min(max(kl_coef * 0.5, lo), hi)

        recent = (recent + [r for r, _ in finished])[-SMOOTHING_EPISODES:]
        row = {"iteration": iteration, "env_steps": steps, "episodes": len(finished),
               "mean_return": float(np.mean([r for r, _ in finished])) if finished else None,
               "return_100": float(np.mean(recent)) if recent else None,
               "mean_length": float(np.mean([n for _, n in finished])) if finished else None,
               "kl": kl, "kl_coef": kl_coef, "epochs": epochs, "first_ratio_error": stats[0]["ratio_error"],
               **{k: float(np.mean([s[k] for s in stats])) for k in ("policy_loss", "value_loss", "entropy")},
               "seconds": time.perf_counter() - t0}
        rows.append(row)
        if bar is not None:
            bar.update(1)
            if row["return_100"] is not None:
                bar.set_postfix(ret=f"{row['return_100']:.1f}")
    if bar is not None:
        bar.close()
    vec.close()
    result = {"config": asdict(config), "git": revision, "torch": torch.__version__, "cpu": cpu_name(), "metrics": rows}
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1) + "\n")
        torch.save(agent.state_dict(), Path(out).with_suffix(".pt"))  # the trained agent, beside its metrics
    result["agent"] = agent
    return result


#: What the harness did before these options existed: a results file without a field ran so.
LEGACY = {"obs_norm": False, "reward_norm": False, "ortho_init": False, "replay": "segment",
          "anneal_lr": False, "kl_coef_bounds": (0.0, math.inf), "kl_stop": None}


def config_of(result: dict) -> PPOConfig:
    """The PPOConfig of a results file (fields it predates take their LEGACY values)."""
    c = {**LEGACY, **result["config"]}
    tuples = ("gcm_offsets", "identity_keys", "kl_coef_bounds")
    return PPOConfig(**{k: tuple(v) if k in tuples else v for k, v in c.items()})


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


@torch.inference_mode()
def play_episode(agent: Agent, env, seed: int = 0, greedy: bool = False, forget: bool = False) -> dict:
    """Play one episode with a trained agent, one step at a time, and record what it saw.

    Returns "obs" (T, F) as the environment gave them, "inputs" (T, F) as the memory read them
    (normalised by the agent's statistics, which playing does not change), "actions" (T,),
    "rewards" (T,), "infos" (the env's info after each step, the first from reset), and, for a
    GCM memory, "adjacency" (T, T): entry [t, i] = 1 when o_i was a neighbour of o_t, read
    from ``GCM.edges`` at each step before the memory took it, so exactly the edges the agent
    used (the learned prior's draws included).
    ``greedy`` picks the most likely action; otherwise actions are sampled (as in training).
    ``seed`` seeds the environment, the sampling and GCM's noise seed: the same seed, the same
    episode. ``forget`` empties the memory before every step: the agent then acts on the
    current observation alone (an ablation: what does it lose without its memory?)."""
    sampler = torch.Generator().manual_seed(seed)
    obs, info = env.reset(seed=seed)
    is_gcm = isinstance(agent.memory, GCM)
    state = agent.memory.initial_state(1, generator=sampler) if is_gcm else agent.memory.initial_state(1)
    empty = state
    rec = {"obs": [], "inputs": [], "actions": [], "rewards": [], "infos": [info], "edges": []}
    done = False
    while not done:
        raw = torch.as_tensor(np.asarray(obs, dtype=np.float32))[None, None]  # (1, 1, F)
        x = agent.normalize(raw)
        state = empty if forget else state
        if is_gcm:
            e = agent.memory.edges(x, state)
            rec["edges"] += list(zip(e.query.tolist(), e.key.tolist()))
        logits, _, state = agent.heads(x, state)
        probs = torch.softmax(logits[0, 0], -1)
        action = int(probs.argmax()) if greedy else int(torch.multinomial(probs, 1, generator=sampler))
        rec["obs"].append(raw[0, 0].numpy())
        rec["inputs"].append(x[0, 0].numpy())
        obs, reward, terminated, truncated, info = env.step(action)
        rec["actions"].append(action)
        rec["rewards"].append(float(reward))
        rec["infos"].append(info)
        done = terminated or truncated
    T = len(rec["actions"])
    out = {"obs": np.stack(rec["obs"]), "inputs": np.stack(rec["inputs"]), "actions": np.array(rec["actions"]),
           "rewards": np.array(rec["rewards"]), "infos": rec["infos"]}
    if is_gcm:
        adjacency = np.zeros((T, T))
        for t, i in rec.pop("edges"):
            adjacency[t, i] = 1.0
        out["adjacency"] = adjacency
    return out


def _ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret, kl_limit=math.inf) -> dict:
    """One gradient step on a minibatch of environments; returns its statistics. If the KL
    from the rollout's policy already exceeds ``kl_limit``, no step is taken ("stopped")."""
    logp_all = torch.log_softmax(logits, -1)  # (n, T, A)
    logp = logp_all.gather(-1, seq["action"][idx][..., None])[..., 0]  # (n, T)
    ratio = torch.exp(logp - seq["logp"][idx])
    a = adv[idx]
    a = (a - a.mean()) / (a.std() + 1e-8)
    policy_loss = -torch.min(ratio * a, ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef) * a).mean()
    old_value = seq["value"][idx]
    clipped = old_value + (value - old_value).clamp(-config.vf_clip, config.vf_clip)
    value_loss = 0.5 * torch.max((value - ret[idx]) ** 2, (clipped - ret[idx]) ** 2).mean()
    old_logp_all = torch.log_softmax(seq["logits"][idx], -1)
    kl = (old_logp_all.exp() * (old_logp_all - logp_all)).sum(-1).mean()  # KL(old || new)
    entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
    stopped = kl.item() > kl_limit
    if not stopped:
        loss = policy_loss + config.vf_coef * value_loss + kl_coef * kl - config.ent_coef * entropy
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm)
        optimizer.step()
    return {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(), "entropy": entropy.item(),
            "kl": kl.item(), "ratio_error": (ratio.detach() - 1).abs().max().item(), "stopped": stopped}


def _progress(total: int, config: PPOConfig):
    if not config.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"{config.memory} seed {config.seed}", unit="it", leave=False)
