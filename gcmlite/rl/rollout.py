"""Collecting segments with a memory, replaying them for the update, and playing one episode."""
from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium
import numpy as np
import torch
from torch import nn

from ..core import GCM, GraphState
from ..worlds import VECTOR_ENVS
from .agent import Agent
from .config import REPLAYS, PPOConfig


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
    vector = VECTOR_ENVS.get(config.env_id, gymnasium.vector.SyncVectorEnv)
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


@torch.inference_mode()
def play_episode(agent: Agent, env, seed: int = 0, greedy: bool = False, forget: bool = False,
                 options: dict | None = None) -> dict:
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
    current observation alone (an ablation: what does it lose without its memory?).
    ``options`` go to ``env.reset`` (a navigation plan, for example)."""
    sampler = torch.Generator().manual_seed(seed)
    obs, info = env.reset(seed=seed, options=options)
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
