"""PPO with memory: replay equals rollout, resets at episode starts, determinism, the env."""
import json

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from gcmlite import envs
from gcmlite.ppo import MEMORY_MODELS, PPOConfig, gae, train

SMALL = dict(total_steps=3 * 4 * 24, num_envs=4, num_steps=24, update_epochs=2, num_minibatches=2,
             hidden_size=8, progress=False)


def test_stateless_cartpole_is_gymnasiums_cartpole_without_velocities():
    env = gymnasium.make(envs.STATELESS_CARTPOLE)
    check_env(env.unwrapped, skip_render_check=True)  # rendering needs pygame, not installed
    assert env.spec.max_episode_steps == 200 and env.spec.reward_threshold == 195.0
    assert env.observation_space.shape == (2,)
    full = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=3)
    full_obs, _ = full.reset(seed=3)
    assert np.array_equal(obs, full_obs[[0, 2]])
    for a in [0, 1, 1, 0, 1]:
        obs, r, term, trunc, _ = env.step(a)
        full_obs, r_full, term_full, _, _ = full.step(a)
        assert np.array_equal(obs, full_obs[[0, 2]]) and r == r_full and term == term_full


@pytest.mark.parametrize("memory", MEMORY_MODELS)
def test_replay_recomputes_the_rollout_log_probabilities(memory):
    """With a zero learning rate the parameters never move, so every replay, from every stored
    mid-episode state and across episode starts inside segments, must give ratio 1."""
    result = train(PPOConfig(memory=memory, learning_rate=0.0, seed=1, **SMALL))
    errors = [row["first_ratio_error"] for row in result["metrics"]]
    assert max(errors) < 1e-5, errors
    assert sum(row["episodes"] for row in result["metrics"]) > 0  # episodes did end inside segments


@pytest.mark.parametrize("memory", ["gcm", "gcml", "lstm"])
def test_same_seed_same_run(memory):
    def run(seed):
        rows = train(PPOConfig(memory=memory, seed=seed, **SMALL))["metrics"]
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert run(0) == run(0)
    assert run(0) != run(1)


def test_memory_resets_exactly_at_episode_starts():
    """The rollout's start flags are True exactly on the first step of each episode."""
    from gcmlite.ppo import Agent, Carry, collect, make_envs, make_memory

    config = PPOConfig(memory="gcm", num_envs=3, hidden_size=8, progress=False)
    vec = make_envs(config)
    obs, _ = vec.reset(seed=0)
    agent = Agent(make_memory(config, 2), 2)
    carry = Carry(torch.as_tensor(obs), torch.ones(3, dtype=torch.bool), agent.memory.initial_state(3),
                  np.zeros(3), np.zeros(3, dtype=int))
    batch, carry, finished = collect(agent, vec, carry, 60, torch.Generator().manual_seed(0))
    start, done = batch["start"], batch["done"].bool()  # (T, N)
    assert start[0].all() and torch.equal(start[1:], done[:-1])
    assert done.any()
    # and the memory really starts afresh there: the state after the segment holds exactly the
    # steps since each environment's last start
    since_start = [int(60 - torch.nonzero(start[:, n]).max()) for n in range(3)]
    assert carry.state.length.tolist() == since_start
    lengths = [length for _, length in finished]
    assert all(1 <= n <= 200 for n in lengths)


def test_gae_stops_at_episode_ends():
    rewards = torch.ones(4, 1)
    values = torch.zeros(4, 1)
    next_values = torch.zeros(4, 1)
    dones = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
    adv = gae(rewards, values, next_values, dones, gamma=0.5, lam=1.0)
    torch.testing.assert_close(adv[:, 0], torch.tensor([1.5, 1.0, 1.5, 1.0]))


def test_bad_config():
    with pytest.raises(ValueError, match="unknown memory 'rnn'"):
        train(PPOConfig(memory="rnn", **SMALL))
    with pytest.raises(ValueError, match="must be a multiple of num_minibatches"):
        train(PPOConfig(memory="gcm", **{**SMALL, "num_minibatches": 3}))


@pytest.mark.parametrize("prior", ["temporal+identity", "identity", "dense", "empty", "learned+temporal"])
def test_replay_ratio_one_on_the_concentration_game(prior):
    """The identity prior links across segment boundaries to vertices in the stored state."""
    config = PPOConfig(env_id="gcmlite/Concentration-v0", env_kwargs={"num_cards": 4, "max_steps": 30},
                       memory="gcm", gcm_prior=prior, learning_rate=0.0, seed=2, **SMALL)
    result = train(config)
    assert max(row["first_ratio_error"] for row in result["metrics"]) < 1e-5
    assert sum(row["episodes"] for row in result["metrics"]) > 0


def test_make_prior_builds_the_named_union():
    from gcmlite.concentration import obs_layout
    from gcmlite.ppo import make_prior
    from gcmlite.priors import IdentityPrior, TemporalPrior, UnionPrior

    prior = make_prior(PPOConfig(gcm_prior="temporal+identity"), obs_layout(8))
    assert isinstance(prior, UnionPrior)
    kinds = {type(p) for p in prior.priors}
    assert kinds == {TemporalPrior, IdentityPrior}
    identity = next(p for p in prior.priors if isinstance(p, IdentityPrior))
    assert identity.a == obs_layout(8)["pointer_value"] and identity.b == obs_layout(8)["flipped_value"]


def test_make_prior_rejects_unknown_names_and_missing_parts():
    from gcmlite.ppo import make_prior

    with pytest.raises(ValueError, match="unknown prior 'tempral'"):
        make_prior(PPOConfig(gcm_prior="temporal+tempral"))
    with pytest.raises(ValueError, match="'position'"):
        make_prior(PPOConfig(gcm_prior="spatial"), {"latent": slice(0, 4)})


def test_trained_agents_are_saved_and_load_back(tmp_path):
    from gcmlite.ppo import load_agent

    result = train(PPOConfig(memory="gcml", seed=0, **SMALL), out=tmp_path / "run.json")
    agent, saved = load_agent(tmp_path / "run.json")
    assert saved["metrics"] == json.loads(json.dumps(result["metrics"]))
    assert saved["git"] and saved["torch"] == torch.__version__  # what made the run, and on what
    assert torch.backends.cpu.get_cpu_capability() in saved["cpu"]
    for (name, a), (_, b) in zip(agent.state_dict().items(), result["agent"].state_dict().items()):
        assert torch.equal(a, b), name
    (tmp_path / "run.pt").unlink()
    with pytest.raises(FileNotFoundError, match="did not save"):
        load_agent(tmp_path / "run.json")


@pytest.mark.parametrize("memory", ["gcml", "gcm"])
def test_play_episode_records_the_edges_the_agent_used(memory):
    from gcmlite.ppo import play_episode

    result = train(PPOConfig(memory=memory, seed=0, **SMALL))
    agent = result["agent"]
    env = gymnasium.make(envs.STATELESS_CARTPOLE)
    ep = play_episode(agent, env, seed=5)
    T = len(ep["actions"])
    assert ep["obs"].shape == (T, 2) and ep["adjacency"].shape == (T, T) and len(ep["infos"]) == T + 1
    assert np.triu(ep["adjacency"]).sum() == 0  # causal: only earlier neighbours
    if memory == "gcm":  # the temporal prior {t-1, t-2}
        expected = np.tril(np.ones((T, T)), -1) - np.tril(np.ones((T, T)), -3)
        assert np.array_equal(ep["adjacency"], expected)
    else:  # the learned prior: the draws of the parallel pass over the episode, from the same empty state
        assert ep["adjacency"].sum(1)[1:].min() >= 1  # every vertex after the first has a neighbour
        state = agent.memory.initial_state(1, generator=torch.Generator().manual_seed(5))
        e = agent.memory.edges(torch.as_tensor(ep["obs"])[None], state)
        parallel = np.zeros((T, T))
        parallel[e.query.numpy(), e.key.numpy()] = 1
        assert np.array_equal(parallel, ep["adjacency"])
    again = play_episode(agent, env, seed=5)
    assert np.array_equal(again["actions"], ep["actions"]) and np.array_equal(again["adjacency"], ep["adjacency"])
