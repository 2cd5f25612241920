"""What a memory costs inside PPO: environment steps per second of the whole loop, and the
wall-clock of one update replaying truncated segments or whole episodes."""
from __future__ import annotations

import statistics

import gymnasium
import torch

from ..experiments.sweeps import HARNESS_VARIANTS
from ..rl import Carry, PPOConfig, collect, make_agent, make_envs, replay_rows, train
from .core import HIDDEN
from .measure import median_times


def ppo_throughput(repeats: int, steps: int = 10_240, models=("mlp", "lstm", "gru", "gtrxl", "dnc", "gcm", "gcml"),
                   harnesses=("defaults", "legacy")) -> dict:
    """Environment steps per second of the whole PPO loop on stateless CartPole, |z| = 32,
    for each memory model and each harness of ``gcmlite.experiments.HARNESS_VARIANTS`` (today's
    defaults, and the legacy harness the first book-scale runs used); rounds interleave all of
    them; medians over rounds."""
    samples = {(h, m): [] for h in harnesses for m in models}
    for r in range(repeats):
        for h, m in samples:
            config = PPOConfig(memory=m, total_steps=steps, seed=r, progress=False, threads=torch.get_num_threads(),
                               **HARNESS_VARIANTS[h])
            rows = train(config)["metrics"]
            # the first iteration pays for start-up; time the rest
            samples[h, m].append((rows[-1]["env_steps"] - rows[0]["env_steps"]) / (rows[-1]["seconds"] - rows[0]["seconds"]))
    out = {"steps": steps, "harnesses": {}}
    for h in harnesses:
        sps = {m: statistics.median(samples[h, m]) for m in models}
        out["harnesses"][h] = {"steps_per_second": sps, "ratio_to_mlp": {m: v / sps["mlp"] for m, v in sps.items()}}
    out.update(out["harnesses"][harnesses[0]])  # the defaults' numbers at the top level, as before
    return out


def _update(agent, x: torch.Tensor, state, epochs: int, segment: int):
    """One PPO-shaped update to time: ``epochs`` Adam steps on the memory's replay of ``x``
    (N, L, 2) from ``state``, a loss on the last ``segment`` steps' logits and values."""
    optimizer = torch.optim.Adam(agent.parameters(), lr=1e-4, eps=1e-5)

    def update():
        for _ in range(epochs):
            logits, value, _ = agent.heads(x, state)
            loss = logits[:, -segment:].logsumexp(-1).mean() + value[:, -segment:].square().mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    return update


def _mid_episode(agent, num_envs: int, stored: int):
    """The agent's memory state after ``stored`` steps of random CartPole-sized inputs."""
    with torch.no_grad():
        return agent.heads(torch.randn(num_envs, stored, 2))[2]


def update_cost(repeats: int, models=("gcm", "lstm"), segment: int = 32, episode: int = 200,
                num_envs: int = 8, epochs: int = 20) -> dict:
    """Wall-clock of one PPO update (``epochs`` gradient steps on ``num_envs`` replayed rows,
    as :func:`gcmlite.rl.train` does with one minibatch) for each model, replaying a truncated
    ``segment`` from a stored mid-episode state against a whole ``episode`` from its first step,
    on stateless CartPole's inputs (F = 2), |z| = 32. Rounds interleave the four contenders."""
    env = gymnasium.make("gcmlite/StatelessCartPole-v0")
    fns = {}
    for m in models:
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=m, hidden_size=HIDDEN), env)
        stored = _mid_episode(agent, num_envs, episode - segment)
        for name, length, state in (("segment", segment, stored), ("episode", episode, None)):
            fns[f"{m} {name}"] = _update(agent, torch.randn(num_envs, length, 2), state, epochs, segment)
    times = median_times(fns, repeats)
    return {"seconds": times, "segment": segment, "episode": episode, "num_envs": num_envs, "epochs": epochs,
            "episode_over_segment": {m: times[f"{m} episode"] / times[f"{m} segment"] for m in models},
            "lstm_over_gcm": {k: times[f"lstm {k}"] / times[f"gcm {k}"] for k in ("segment", "episode")}}


def learned_update_parts(repeats: int, segment: int = 32, stored: int = 168, num_envs: int = 8,
                         epochs: int = 20, share_iterations: int = 20) -> dict:
    """Where GCML's update goes. One update as :func:`update_cost` times it (a ``segment``
    replayed from a state holding ``stored`` steps of the episode) for GCM with the learned
    prior and with the temporal prior, and, on the same vertices, the learned prior's own part
    alone: phi over every (new vertex, earlier vertex) pair and the straight-through top-K,
    forward and backward, ``epochs`` times. Rounds interleave the three. Then the share of
    candidate pairs in PPO's own replays (:func:`candidate_share`, ``share_iterations``
    rollouts), where the prior scores only those."""
    from ..core.graph import build_vertices
    env = gymnasium.make("gcmlite/StatelessCartPole-v0")
    fns, x = {}, torch.randn(num_envs, segment, 2)
    for m in ("gcml", "gcm"):
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=m, hidden_size=HIDDEN), env)
        state = _mid_episode(agent, num_envs, stored)
        fns[f"{m} update"] = _update(agent, x, state, epochs, segment)
        if m == "gcml":
            prior = agent.memory.prior
            start = torch.zeros(num_envs, segment, dtype=torch.bool)
            v, _ = build_vertices(state, x, start)
            dw = torch.randn(num_envs, segment, v.num_columns)

            def prior_alone(prior=prior, v=v, dw=dw):
                for _ in range(epochs):
                    prior.zero_grad()
                    (prior.dense(v) * dw).sum().backward()

            fns["learned prior alone"] = prior_alone
    times = median_times(fns, repeats)
    return {"seconds": times, "segment": segment, "stored": stored, "num_envs": num_envs, "epochs": epochs,
            "prior_share_of_gcml": times["learned prior alone"] / times["gcml update"],
            "gcml_over_gcm": times["gcml update"] / times["gcm update"],
            "gcml_without_prior_over_gcm": (times["gcml update"] - times["learned prior alone"]) / times["gcm update"],
            # in this update every pair is a candidate; in PPO's replays few are (candidate_share)
            "candidate_share_in_ppo": candidate_share(share_iterations)}


def _rollout_start(memory: str):
    """What a timed rollout starts from: the book's PPOConfig for ``memory`` at |z| = HIDDEN, its
    environments, a fresh agent (torch seed 0), the carry of a first step and an action sampler."""
    config = PPOConfig(memory=memory, hidden_size=HIDDEN, progress=False)
    vec = make_envs(config)
    torch.manual_seed(0)
    agent = make_agent(config, vec.envs[0])
    return config, vec, agent, Carry.begin(agent, vec, 0), torch.Generator().manual_seed(0)


def candidate_share(iterations: int = 20) -> float:
    """The share of the (new vertex, earlier vertex) pairs of PPO's replays that are candidates
    (earlier steps of the same episode), the pairs the learned prior scores: ``iterations``
    rollouts of 8 environments x 32 steps of stateless CartPole by an untrained GCML agent, as
    at the start of :func:`ppo_throughput`'s runs, each replayed in the minibatches an update
    forms (rows in a random order, as many per minibatch as :func:`gcmlite.rl.train` puts)."""
    from ..core.graph import build_vertices
    config, vec, agent, carry, sampler = _rollout_start("gcml")
    per_batch = config.num_envs // config.num_minibatches
    candidates = pairs = 0
    with torch.no_grad():
        for _ in range(iterations):
            b, carry, _ = collect(agent, vec, carry, config.num_steps, sampler, config.reward_scale, config.gamma)
            x, start, state, _ = replay_rows(agent.memory, b, config.replay)
            order = torch.randperm(config.num_envs, generator=sampler)
            for first in range(0, config.num_envs, per_batch):
                idx = order[first:first + per_batch]
                allowed = build_vertices(state[idx], x[idx], start[idx])[0].candidates()
                candidates, pairs = candidates + int(allowed.sum()), pairs + allowed.numel()
    return candidates / pairs


def ppo_parts(repeats: int, models=("mlp", "lstm", "gcm", "gcml"), segment: int = 32, stored: int = 168,
              epochs: int = 20) -> dict:
    """A PPO iteration of :func:`ppo_throughput` taken apart, for each model: one rollout
    (``collect``: 32 steps of the 8 environments, one memory step per environment step, with
    the environments' own cost) and one update as :func:`update_cost` times it (``epochs``
    gradient steps on the 8 rows, a ``segment`` replayed after ``stored`` steps of the episode).
    Rounds interleave every part of every model."""
    fns = {}
    for m in models:
        config, vec, agent, first, sampler = _rollout_start(m)
        carry = [first]

        def rollout(agent=agent, vec=vec, carry=carry, sampler=sampler, config=config):
            _, carry[0], _ = collect(agent, vec, carry[0], config.num_steps, sampler, config.reward_scale, config.gamma)

        state = _mid_episode(agent, config.num_envs, stored)
        fns[f"{m} rollout"] = rollout
        fns[f"{m} update"] = _update(agent, torch.randn(config.num_envs, segment, 2), state, epochs, segment)
    times = median_times(fns, repeats)
    iteration = {m: times[f"{m} rollout"] + times[f"{m} update"] for m in models}
    return {"seconds": times, "iteration": iteration, "segment": segment, "stored": stored, "epochs": epochs,
            "ratio_to_mlp": {m: iteration["mlp"] / iteration[m] for m in models} if "mlp" in models else {}}
