"""The PPO loop: rollout, advantages, update; and its loss."""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import gymnasium
import numpy as np
import torch
from torch import nn

from ..provenance import cpu_name, git_revision
from .agent import Agent, make_agent
from .config import REPLAYS, SMOOTHING_EPISODES, PPOConfig
from .imitation import IGNORE
from .rollout import Carry, collect, make_envs, replay_rows, segment_advantages


def train(config: PPOConfig, out: str | Path | None = None, revision: str | None = None,
          on_iteration: Callable[[dict], None] | None = None, agent: Agent | None = None) -> dict:
    """Train an agent; returns (and writes to ``out`` as JSON) the config, the git revision, the
    torch version, the processor (see :func:`gcmlite.provenance.cpu_name`) and one row of metrics per iteration.
    The trained agent is in ``result["agent"]``; with ``out``, its weights (and its running
    normalisation statistics) are also written beside the JSON (same name, ``.pt``; see
    :func:`load_agent`). ``revision``: that of the code running, if the caller read it when
    the code was loaded. ``on_iteration``: called with each iteration's row of metrics as it
    is recorded (a sweep's progress display uses it). ``agent``: train this agent on (a warm
    start, such as a behaviour clone's weights copied in) instead of a fresh one from
    ``config``; it must fit the environment, and the results record that it was given. With
    ``config.warm_start``, the fresh agent is first a behaviour clone of a scripted player
    (:func:`gcmlite.rl.imitation.warm_start`), and the results record the clone's summary."""
    revision = revision or git_revision()  # of the code that runs, taken before it does
    if config.replay not in REPLAYS:
        raise ValueError(f"unknown replay {config.replay!r}; choose one of {REPLAYS}")
    if config.kl_stop is not None and not config.kl_stop > 0:
        raise ValueError(f"kl_stop must be a positive multiple of kl_target, or None; got {config.kl_stop!r}")
    if not (math.isfinite(config.reward_aux) and config.reward_aux >= 0):
        raise ValueError(f"reward_aux must be a finite weight >= 0; got {config.reward_aux!r}")
    lo, hi = config.kl_coef_bounds
    if not 0 <= lo <= hi:
        raise ValueError(f"kl_coef_bounds must be (low, high) with 0 <= low <= high; got {config.kl_coef_bounds}")
    torch.set_num_threads(config.threads)
    vec = make_envs(config)
    torch.manual_seed(config.seed)  # after the environments, whatever they load, so the agent's init is the seed's
    given, warm = agent is not None, None
    if given and config.warm_start is not None:
        raise ValueError("give either an agent or config.warm_start, not both")
    if agent is None:
        agent = make_agent(config, vec.envs[0])
        if config.warm_start is not None:  # the clone's games on an environment of their own
            from .imitation import warm_start

            games = gymnasium.make(config.env_id, **config.env_kwargs)
            warm = warm_start(agent, games, config.warm_start, seed=config.seed)
            games.close()
    else:
        _check_given(agent, vec.envs[0])
    if (agent.reward is not None) != (config.reward_aux > 0):  # a loss without its head, or a head without its loss
        raise ValueError(f"reward_aux={config.reward_aux} needs an agent with a reward head exactly when it is > 0; "
                         f"the agent {'has a' if agent.reward is not None else 'has no'} reward head "
                         "(make_agent builds one from a config with reward_aux > 0)")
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
        if agent.reward is not None:  # what each step's belief is asked: what the step before earned
            seq["reward_class"] = reward_classes(b["reward"].T, b["start"].T)
        adv, ret = advantages.T, returns.T  # (N, T)
        envs_per_batch = N // config.num_minibatches
        stats, epochs = [], 0
        for epoch in range(config.update_epochs):
            order = torch.randperm(N, generator=sampler)
            for first in range(0, N, envs_per_batch):
                idx = order[first:first + envs_per_batch]
                width = int(columns[idx].max()) + 1  # the replayed columns this minibatch needs
                # (n, L, A), (n, L), (n, L, |z|)
                logits, value, _, y = agent.heads_and_belief(x[idx, :width], state[idx], start[idx, :width])
                col = columns[idx]  # (n, T)
                logits = logits.gather(1, col[..., None].expand(-1, -1, logits.shape[-1]))  # (n, T, A)
                value = value.gather(1, col)  # (n, T)
                guess = None
                if agent.reward is not None:  # (n, T, 3)
                    guess = agent.reward(y.gather(1, col[..., None].expand(-1, -1, y.shape[-1])))
                stats.append(_ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret,
                                       kl_limit, guess))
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
        if agent.reward is not None:
            row["reward_loss"] = float(np.mean([s["reward_loss"] for s in stats]))
        rows.append(row)
        if on_iteration is not None:
            on_iteration(row)
        if bar is not None:
            bar.update(1)
            if row["return_100"] is not None:
                bar.set_postfix(ret=f"{row['return_100']:.1f}")
    if bar is not None:
        bar.close()
    vec.close()
    result = {"config": asdict(config), "git": revision, "torch": torch.__version__, "cpu": cpu_name(), "metrics": rows}
    if given:
        result["warm_start"] = True  # the run began from a given agent, not from config's initialisation
    elif warm is not None:
        result["warm_start"] = warm  # the clone PPO began from: its player's return, its loss
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=1) + "\n")
        torch.save(agent.state_dict(), Path(out).with_suffix(".pt"))  # the trained agent, beside its metrics
    result["agent"] = agent
    return result


def _check_given(agent, env) -> None:
    """A given agent must be an Agent whose memory reads the environment's observations and
    whose policy head has its actions."""
    if not isinstance(agent, Agent):
        raise TypeError(f"agent must be a gcmlite.rl.Agent (make_agent builds one); got {type(agent).__name__}")
    size, actions = int(np.prod(env.observation_space.shape)), int(env.action_space.n)
    if agent.policy.out_features != actions:
        raise ValueError(f"the given agent has {agent.policy.out_features} actions; the environment has {actions}")
    if getattr(agent.memory, "input_size", size) != size:
        raise ValueError(f"the given agent's memory reads {agent.memory.input_size} features; "
                         f"the environment's observations have {size}")


def reward_classes(reward: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """The labels of ``PPOConfig.reward_aux``'s loss for a segment's rewards and episode-start
    flags (N, T): at step t, the class of the reward the step before earned (0 negative, 1
    zero, 2 positive), which the belief at t has seen the outcome of; ``IGNORE`` at the
    segment's first step (its reward lies in the segment before) and at an episode's first
    step (no step of its episode came before it)."""
    if reward.shape != start.shape or reward.dim() != 2:
        raise ValueError(f"reward and start must both be (N, T); got {tuple(reward.shape)} and {tuple(start.shape)}")
    labels = torch.full(reward.shape, IGNORE, dtype=torch.long)
    before = reward[:, :-1]
    labels[:, 1:] = torch.where(before < 0, 0, torch.where(before > 0, 2, 1))
    return labels.masked_fill(start.bool(), IGNORE)


def _ppo_loss(agent, optimizer, config, kl_coef, logits, value, idx, seq, adv, ret, kl_limit=math.inf,
              guess=None) -> dict:
    """One gradient step on a minibatch of environments; returns its statistics. If the KL
    from the rollout's policy already exceeds ``kl_limit``, no step is taken ("stopped").
    ``guess``: the reward head's logits (n, T, 3), for ``config.reward_aux``'s loss."""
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
    reward_loss = None
    if guess is not None:
        reward_loss = nn.functional.cross_entropy(guess.reshape(-1, 3), seq["reward_class"][idx].reshape(-1),
                                                  ignore_index=IGNORE)
    stopped = kl.item() > kl_limit
    if not stopped:
        loss = policy_loss + config.vf_coef * value_loss + kl_coef * kl - config.ent_coef * entropy
        if reward_loss is not None:
            loss = loss + config.reward_aux * reward_loss
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm)
        optimizer.step()
    return {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(), "entropy": entropy.item(),
            "kl": kl.item(), "ratio_error": (ratio.detach() - 1).abs().max().item(), "stopped": stopped,
            **({} if reward_loss is None else {"reward_loss": reward_loss.item()})}


def _progress(total: int, config: PPOConfig):
    if not config.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"{config.memory} seed {config.seed}", unit="it", leave=False)
