"""Proximal policy optimisation with a memory model, in one file (needs gymnasium, tqdm).

    from gcmlite.ppo import PPOConfig, train
    result = train(PPOConfig(memory="gcm", total_steps=100_000, seed=0))

The loop, top to bottom:

1. Rollout. ``num_envs`` gymnasium environments step together for ``num_steps`` steps. The
   memory is called one step at a time, ``y, state = memory(o_t, state, start_t)``, where
   ``start_t`` marks the first observation of an episode, so the memory resets exactly there.
   The memory state at the start of the segment is stored.
2. Advantages. Generalised advantage estimation (GAE) over the segment. An episode cut by the
   time limit is bootstrapped with the value of its final observation; one that ended in
   failure is not.
3. Update. ``update_epochs`` passes over the segment, minibatching by environment: each
   environment's whole segment is replayed in the parallel form, from the stored state, in one
   memory call (truncated backpropagation through time, as CleanRL does for its LSTM). The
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
from .learned import LearnedPrior
from .priors import DensePrior, EmptyPrior, IdentityPrior, SpatialPrior, TemporalPrior

__all__ = ["PPOConfig", "Agent", "Carry", "collect", "segment_advantages", "make_agent", "make_memory",
           "make_prior", "make_envs", "train", "load_agent", "play_episode",
           "MEMORY_MODELS", "PRIORS"]

MEMORY_MODELS = ("mlp", "lstm", "gru", "gtrxl", "dnc", "gcm", "gcml")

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
    anneal_lr: bool = False
    """decay the step size linearly to 0 over the run (else constant)"""
    gamma: float = 0.98
    """discount"""
    reward_scale: float = 1.0
    """rewards are multiplied by this for learning (returns are reported unscaled)"""
    gae_lambda: float = 0.8
    """GAE lambda"""
    clip_coef: float = 0.3
    """PPO clipping of the probability ratio"""
    vf_clip: float = 10.0
    """the value prediction may move at most this far from the old one per update"""
    vf_coef: float = 0.5
    """weight of the value loss"""
    ent_coef: float = 0.0
    """weight of the entropy bonus"""
    kl_coef: float = 0.2
    """initial coefficient of the KL penalty"""
    kl_target: float = 0.01
    """the KL coefficient adapts towards this KL per update (x1.5 above 2x, x0.5 below 0.5x)"""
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


class Agent(nn.Module):
    """A memory model followed by a policy head and a value head, both linear."""

    def __init__(self, memory: nn.Module, num_actions: int):
        super().__init__()
        self.memory = memory
        self.policy = nn.Linear(memory.hidden_size, num_actions)
        self.value = nn.Linear(memory.hidden_size, 1)
        nn.init.orthogonal_(self.policy.weight, 0.01)  # a near-uniform first policy
        nn.init.zeros_(self.policy.bias)

    def forward(self, obs, state=None, start=None):
        """obs (B, T, F) -> logits (B, T, A), values (B, T), state."""
        y, state = self.memory(obs, state, start)
        return self.policy(y), self.value(y).squeeze(-1), state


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


def make_agent(config: PPOConfig, env) -> "Agent":
    """The agent of ``config`` for one environment: its observation size, its actions, and the
    named parts of its observation (``env.unwrapped.layout``, read by the identity and spatial priors)."""
    layout = getattr(env.unwrapped, "layout", None)
    memory = make_memory(config, int(np.prod(env.observation_space.shape)), layout)
    return Agent(memory, int(env.action_space.n))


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

    obs: torch.Tensor  # (N, F) the current observation of each environment
    start: torch.Tensor  # (N,) bool: it is the first observation of an episode
    state: object  # the memory state before obs
    episode_return: np.ndarray  # (N,) return so far of each running episode
    episode_length: np.ndarray  # (N,)

    @classmethod
    def begin(cls, agent: "Agent", vec, seed: int) -> "Carry":
        """Reset the environments (seeded) and start every row with an empty memory."""
        obs, _ = vec.reset(seed=seed)
        N = obs.shape[0]
        return cls(torch.as_tensor(obs, dtype=torch.float32), torch.ones(N, dtype=torch.bool),
                   agent.memory.initial_state(N), np.zeros(N), np.zeros(N, dtype=int))


def collect(agent: Agent, vec, carry: Carry, num_steps: int, sampler: torch.Generator, reward_scale: float = 1.0):
    """Step all environments ``num_steps`` times, calling the memory one step at a time.

    Returns the segment as a dict of (T, N, ...) tensors (and "state0", the memory state at
    its start), the carry for the next segment, and the (return, length) of finished episodes.
    """
    buf = {k: [] for k in ("obs", "start", "action", "logp", "logits", "value", "reward", "done", "next_value")}
    state0, state, obs, start = carry.state.detach(), carry.state, carry.obs, carry.start
    ep_return, ep_length = carry.episode_return.copy(), carry.episode_length.copy()
    N = obs.shape[0]
    finished = []
    with torch.inference_mode():
        for _ in range(num_steps):
            logits, value, state = agent(obs[:, None], state, start[:, None])  # (N, 1, A), (N, 1)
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
                final = torch.as_tensor(np.stack(info["final_obs"][cut]), dtype=torch.float32)
                rows = torch.as_tensor(cut)
                _, v_final, _ = agent(final[:, None], state[rows], torch.zeros(len(cut), 1, dtype=torch.bool))
                next_value[rows] = v_final[:, 0]
            for key, val in (("obs", obs), ("start", start), ("action", action), ("logp", logp),
                             ("logits", logits), ("value", value),
                             ("reward", torch.as_tensor(reward * reward_scale, dtype=torch.float32)),
                             ("done", torch.as_tensor(done, dtype=torch.float32)), ("next_value", next_value)):
                buf[key].append(val)
            ep_return += reward
            ep_length += 1
            for i in np.nonzero(done)[0]:
                finished.append((float(ep_return[i]), int(ep_length[i])))
                ep_return[i], ep_length[i] = 0.0, 0
            obs = torch.as_tensor(obs_np, dtype=torch.float32)
            start = torch.as_tensor(done)  # SAME_STEP autoreset: obs is already the new episode's
        _, last_value, _ = agent(obs[:, None], state, start[:, None])  # V of the next observation
    batch = {k: torch.stack(v) for k, v in buf.items()}  # each (T, N, ...)
    batch["last_value"] = last_value[:, 0]  # (N,)
    batch["state0"] = state0
    return batch, Carry(obs, start, state, ep_return, ep_length), finished


def train(config: PPOConfig, out: str | Path | None = None, revision: str | None = None) -> dict:
    """Train an agent; returns (and writes to ``out`` as JSON) the config, the git revision, the
    torch version, the processor (see ``bench.cpu_name``) and one row of metrics per iteration.
    The trained agent is in ``result["agent"]``; with ``out``, its weights are also written
    beside the JSON (same name, ``.pt``; see :func:`load_agent`).
    ``revision``: that of the code running, if the caller read it when the code was loaded."""
    revision = revision or git_revision()  # of the code that runs, taken before it does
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

    carry = Carry.begin(agent, vec, config.seed)
    rows, t0, steps, recent = [], time.perf_counter(), 0, []
    bar = _progress(iterations, config)
    for iteration in range(iterations):
        if config.anneal_lr:
            optimizer.param_groups[0]["lr"] = config.learning_rate * (1 - iteration / iterations)
        # 1. Rollout: one memory step per environment step.
        b, carry, finished = collect(agent, vec, carry, T, sampler, config.reward_scale)
        steps += N * T

        # 2. Advantages.
        advantages, returns = segment_advantages(b, config.gamma, config.gae_lambda)

        # 3. Update: replay each environment's segment from the stored state, in parallel.
        seq = {k: b[k].transpose(0, 1) for k in ("obs", "start", "action", "logp", "logits", "value")}  # (N, T, ...)
        adv, ret = advantages.T, returns.T  # (N, T)
        envs_per_batch = N // config.num_minibatches
        stats = []
        for epoch in range(config.update_epochs):
            order = torch.randperm(N, generator=sampler)
            for first in range(0, N, envs_per_batch):
                idx = order[first:first + envs_per_batch]
                logits, value, _ = agent(seq["obs"][idx], b["state0"][idx], seq["start"][idx])  # (n, T, A), (n, T)
                stats.append(_ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret))
        kl = float(np.mean([s["kl"] for s in stats[-config.num_minibatches:]]))
        if kl > 2.0 * config.kl_target:  # RLlib's adaptive KL coefficient
            kl_coef *= 1.5
        elif kl < 0.5 * config.kl_target:
            kl_coef *= 0.5

        recent = (recent + [r for r, _ in finished])[-SMOOTHING_EPISODES:]
        row = {"iteration": iteration, "env_steps": steps, "episodes": len(finished),
               "mean_return": float(np.mean([r for r, _ in finished])) if finished else None,
               "return_100": float(np.mean(recent)) if recent else None,
               "mean_length": float(np.mean([n for _, n in finished])) if finished else None,
               "kl": kl, "kl_coef": kl_coef, "first_ratio_error": stats[0]["ratio_error"],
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


def load_agent(path: str | Path) -> tuple[Agent, dict]:
    """The trained agent of a results file (its JSON, with the weights beside it), and the result."""
    path = Path(path)
    result = json.loads(path.with_suffix(".json").read_text())
    weights = path.with_suffix(".pt")
    if not weights.exists():
        raise FileNotFoundError(f"no weights at {weights}: the run that wrote {path.name} did not save them")
    config = PPOConfig(**{**result["config"], "gcm_offsets": tuple(result["config"]["gcm_offsets"]),
                          "identity_keys": tuple(result["config"]["identity_keys"])})
    env = gymnasium.make(config.env_id, **config.env_kwargs)
    agent = make_agent(config, env)
    agent.load_state_dict(torch.load(weights, weights_only=True))
    env.close()
    return agent.eval(), result


@torch.inference_mode()
def play_episode(agent: Agent, env, seed: int = 0, greedy: bool = False) -> dict:
    """Play one episode with a trained agent, one step at a time, and record what it saw.

    Returns "obs" (T, F), "actions" (T,), "rewards" (T,), "infos" (the env's info after each
    step, the first from reset), and, for a GCM memory, "adjacency" (T, T): entry [t, i] = 1
    when o_i was a neighbour of o_t, read from ``GCM.edges`` at each step before the memory
    took it, so exactly the edges the agent used (the learned prior's draws included).
    ``greedy`` picks the most likely action; otherwise actions are sampled (as in training).
    ``seed`` seeds the environment, the sampling and GCM's noise seed: the same seed, the same
    episode."""
    sampler = torch.Generator().manual_seed(seed)
    obs, info = env.reset(seed=seed)
    is_gcm = isinstance(agent.memory, GCM)
    state = agent.memory.initial_state(1, generator=sampler) if is_gcm else None
    rec = {"obs": [], "actions": [], "rewards": [], "infos": [info], "edges": []}
    done = False
    while not done:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))[None, None]  # (1, 1, F)
        if is_gcm:
            e = agent.memory.edges(x, state)
            rec["edges"] += list(zip(e.query.tolist(), e.key.tolist()))
        logits, _, state = agent(x, state)
        probs = torch.softmax(logits[0, 0], -1)
        action = int(probs.argmax()) if greedy else int(torch.multinomial(probs, 1, generator=sampler))
        rec["obs"].append(np.asarray(obs, dtype=np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        rec["actions"].append(action)
        rec["rewards"].append(float(reward))
        rec["infos"].append(info)
        done = terminated or truncated
    T = len(rec["actions"])
    out = {"obs": np.stack(rec["obs"]), "actions": np.array(rec["actions"]), "rewards": np.array(rec["rewards"]),
           "infos": rec["infos"]}
    if is_gcm:
        adjacency = np.zeros((T, T))
        for t, i in rec.pop("edges"):
            adjacency[t, i] = 1.0
        out["adjacency"] = adjacency
    return out


def _ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret) -> dict:
    """One gradient step on a minibatch of environments; returns its statistics."""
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
    loss = policy_loss + config.vf_coef * value_loss + kl_coef * kl - config.ent_coef * entropy
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm)
    optimizer.step()
    return {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(), "entropy": entropy.item(),
            "kl": kl.item(), "ratio_error": (ratio.detach() - 1).abs().max().item()}


def _progress(total: int, config: PPOConfig):
    if not config.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"{config.memory} seed {config.seed}", unit="it", leave=False)
