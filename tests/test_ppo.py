"""PPO with memory: replay equals rollout, resets at episode starts, determinism, the env."""
import json

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from gcmlite.worlds import cartpole as envs
from gcmlite.rl import MEMORY_MODELS, PPOConfig, gae, train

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
    from gcmlite.rl import Agent, Carry, collect, make_envs, make_memory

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
    from gcmlite.worlds.concentration import obs_layout
    from gcmlite.rl import make_prior
    from gcmlite.core.priors import IdentityPrior, TemporalPrior, UnionPrior

    prior = make_prior(PPOConfig(gcm_prior="temporal+identity"), obs_layout(8))
    assert isinstance(prior, UnionPrior)
    kinds = {type(p) for p in prior.priors}
    assert kinds == {TemporalPrior, IdentityPrior}
    identity = next(p for p in prior.priors if isinstance(p, IdentityPrior))
    assert identity.a == obs_layout(8)["pointer_value"] and identity.b == obs_layout(8)["flipped_value"]


def test_make_prior_rejects_unknown_names_and_missing_parts():
    from gcmlite.rl import make_prior

    with pytest.raises(ValueError, match="unknown prior 'tempral'"):
        make_prior(PPOConfig(gcm_prior="temporal+tempral"))
    with pytest.raises(ValueError, match="'position'"):
        make_prior(PPOConfig(gcm_prior="spatial"), {"latent": slice(0, 4)})


def test_trained_agents_are_saved_and_load_back(tmp_path):
    from gcmlite.rl import load_agent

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
    from gcmlite.rl import play_episode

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


# -- the harness: normalisation, whole-episode replay, initialisation, bounded KL ----------------

@pytest.mark.parametrize("memory", MEMORY_MODELS)
def test_whole_episode_replay_recomputes_the_rollout_log_probabilities(memory):
    """Replaying from each episode's first step (its earlier steps from past segments, then the
    segment) gives ratio 1 too, with observation and reward normalisation running."""
    config = PPOConfig(memory=memory, learning_rate=0.0, seed=1, replay="episode", obs_norm=True, reward_norm=True,
                       **{**SMALL, "total_steps": 5 * 4 * 24})
    result = train(config)
    errors = [row["first_ratio_error"] for row in result["metrics"]]
    assert max(errors) < 1e-5, errors


def _two_segments(memory, T=24, seed=0):
    from gcmlite.rl import Carry, collect, make_agent, make_envs

    config = PPOConfig(memory=memory, num_envs=3, hidden_size=8, seed=seed, progress=False)
    vec = make_envs(config)
    torch.manual_seed(seed)
    agent = make_agent(config, vec.envs[0])
    sampler = torch.Generator().manual_seed(seed)
    _, carry, _ = collect(agent, vec, Carry.begin(agent, vec, seed), T, sampler, gamma=config.gamma)
    b, _, _ = collect(agent, vec, carry, T, sampler, gamma=config.gamma)
    return agent, b


@pytest.mark.parametrize("memory", ["gcm", "gcml", "lstm", "gtrxl"])
def test_episode_replay_reads_the_whole_episode_and_matches_the_segment_replay(memory):
    from gcmlite.rl import replay_rows

    agent, b = _two_segments(memory)
    start = b["start"].T  # (N, T)
    x_s, st_s, state_s, col_s = replay_rows(agent.memory, b, "segment")
    x_e, st_e, state_e, col_e = replay_rows(agent.memory, b, "episode")
    for n, p in enumerate(b["prefix"]):
        # the prefix is the episode's steps before the segment: as long as its stored memory
        if memory.startswith("gcm"):
            assert p.shape[0] == int(b["state0"].length[n]) or bool(start[n, 0])
        assert torch.equal(x_e[n, col_e[n]], x_s[n]) and torch.equal(st_e[n, col_e[n]], st_s[n])
    assert sum(p.shape[0] for p in b["prefix"]) > 0  # some episodes did cross the segment boundary
    logits_s, _, _ = agent.heads(x_s, state_s, st_s)
    x_e = x_e.clone().requires_grad_(True)
    logits_e, _, _ = agent.heads(x_e, state_e, st_e)
    at = logits_e.gather(1, col_e[..., None].expand(-1, -1, logits_e.shape[-1]))
    torch.testing.assert_close(at, logits_s, atol=1e-5, rtol=1e-5)
    # gradients of the segment's outputs reach the episode's earlier steps
    at.sum().backward()
    n = max(range(len(b["prefix"])), key=lambda k: b["prefix"][k].shape[0])
    assert x_e.grad[n, :b["prefix"][n].shape[0]].abs().sum() > 0


def test_running_norm_tracks_the_stream_and_keeps_raw_parts():
    from gcmlite.rl import RunningNorm

    rng = np.random.default_rng(0)
    chunks = [torch.as_tensor(rng.normal([3.0, -1.0, 0.5], [0.1, 2.0, 1.0], size=(n, 3)), dtype=torch.float32)
              for n in (1, 7, 30, 2)]
    norm = RunningNorm(3, keep=torch.tensor([False, False, True]))
    for c in chunks:
        norm.update(c)
    allx = torch.cat(chunks).double()
    # the statistics start from a prior of weight 1e-4 at mean 0, variance 1 (as gymnasium's)
    torch.testing.assert_close(norm.mean, allx.sum(0) / (len(allx) + 1e-4), atol=1e-9, rtol=0)
    torch.testing.assert_close(norm.var, allx.var(0, unbiased=False), atol=1e-4, rtol=1e-4)
    y = norm.norm(allx.float())
    assert torch.equal(y[:, 2], allx[:, 2].float())  # kept raw
    torch.testing.assert_close(y[:, :2].double().mean(0), torch.zeros(2, dtype=torch.float64), atol=1e-3, rtol=0)
    assert norm.norm(torch.full((1, 3), 1e6)).abs()[0, :2].max() == norm.clip  # clipped


def test_observation_statistics_travel_with_the_agent(tmp_path):
    from gcmlite.rl import load_agent, play_episode

    result = train(PPOConfig(memory="gcm", seed=0, **SMALL), out=tmp_path / "run.json")
    trained = result["agent"]
    assert trained.obs_norm is not None and float(trained.obs_norm.count) > SMALL["total_steps"] / 2
    agent, _ = load_agent(tmp_path / "run.json")
    for name in ("mean", "var", "count"):
        assert torch.equal(getattr(agent.obs_norm, name), getattr(trained.obs_norm, name))
    ep = play_episode(agent, gymnasium.make(envs.STATELESS_CARTPOLE), seed=3)
    expected = agent.normalize(torch.as_tensor(ep["obs"]))
    assert torch.equal(torch.as_tensor(ep["inputs"]), expected) and not torch.equal(expected, torch.as_tensor(ep["obs"]))
    assert float(agent.obs_norm.count) == float(trained.obs_norm.count)  # playing does not update them


def test_priors_read_raw_parts_of_the_observation():
    """Observation normalisation leaves the parts the priors compare (card values) unchanged,
    so the identity prior links the same vertices with and without it."""
    from gcmlite.worlds.concentration import obs_layout
    from gcmlite.rl import make_agent

    config = PPOConfig(env_id="gcmlite/Concentration-v0", env_kwargs={"num_cards": 4}, memory="gcm",
                       gcm_prior="temporal+identity")
    env = gymnasium.make(config.env_id, **config.env_kwargs)
    agent = make_agent(config, env)
    layout = obs_layout(4)
    keep = agent.obs_norm.keep
    for name in ("pointer_value", "flipped_value"):
        assert keep[layout[name]].all()
    assert not keep[layout["action"]].any()


def test_legacy_results_load_with_the_harness_they_ran_with():
    from gcmlite.experiments import DATA
    from gcmlite.rl import LEGACY, config_of, load_agent

    path = DATA / "concentration_legacy" / "n8" / "gcml_seed0.json"
    result = json.loads(path.read_text())
    assert "obs_norm" not in result["config"]
    config = config_of(result)
    assert {k: getattr(config, k) for k in LEGACY} == LEGACY
    agent, _ = load_agent(path)
    assert agent.obs_norm is None and agent.return_norm is None


def test_orthogonal_init():
    from gcmlite.rl import make_agent

    env = gymnasium.make(envs.STATELESS_CARTPOLE)
    for memory in ("gcm", "lstm"):
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=memory, hidden_size=8), env)
        w = agent.value.weight  # (1, 8): orthogonal rows of gain 1
        torch.testing.assert_close(w @ w.T, torch.eye(1))
        assert agent.value.bias.item() == 0
        hidden = [m for m in agent.memory.modules() if isinstance(m, torch.nn.Linear)]
        for m in hidden:
            a, b = m.weight.shape
            gram = m.weight @ m.weight.T if a <= b else m.weight.T @ m.weight
            torch.testing.assert_close(gram, 2 * torch.eye(min(a, b)), atol=1e-5, rtol=1e-5)
        if memory == "lstm":
            lstm = next(m for m in agent.memory.modules() if isinstance(m, torch.nn.LSTM))
            assert all(p.abs().sum() == 0 for n, p in lstm.named_parameters() if "bias" in n)


def test_collect_needs_gamma_to_normalise_rewards():
    from gcmlite.rl import Carry, collect, make_agent, make_envs

    config = PPOConfig(memory="mlp", num_envs=2)
    vec = make_envs(config)
    agent = make_agent(config, vec.envs[0])
    with pytest.raises(ValueError, match="pass collect"):
        collect(agent, vec, Carry.begin(agent, vec, 0), 4, torch.Generator().manual_seed(0))


def test_kl_coefficient_stays_within_its_bounds():
    rows = train(PPOConfig(memory="mlp", seed=0, kl_coef=0.2, kl_coef_bounds=(0.05, 0.3), **SMALL))["metrics"]
    assert all(0.05 <= r["kl_coef"] <= 0.3 for r in rows)
    with pytest.raises(ValueError, match="kl_coef_bounds"):
        train(PPOConfig(memory="mlp", kl_coef_bounds=(1.0, 0.1), **SMALL))
    with pytest.raises(ValueError, match="unknown replay 'bptt'"):
        train(PPOConfig(memory="mlp", replay="bptt", **SMALL))


def test_episode_start_state_reproduces_the_learned_priors_draws():
    """Whole-episode replay starts from an empty memory that names the same episode as the
    rollout's: the learned prior then draws the same edges, whether the segment begins inside
    an episode or with a new one on a row that held the previous one."""
    from gcmlite import GCM
    from gcmlite.core.learned import LearnedPrior
    from gcmlite.rl import episode_start_state

    torch.manual_seed(0)
    gcm = GCM(3, 8, LearnedPrior(8, k=2))
    first, second = torch.randn(2, 6, 3), torch.randn(2, 5, 3)
    state0 = gcm.initial_state(2, generator=torch.Generator().manual_seed(1))
    _, held = gcm(first, state0)  # both rows hold a 6-step episode
    start = torch.zeros(2, 5, dtype=torch.bool)
    start[1, 0] = True  # row 1's segment begins a new episode; row 0's continues the held one
    y_rollout, _ = gcm(second, held, start)
    fresh = episode_start_state(gcm, held, start[:, 0])
    y0, _ = gcm(torch.cat([first[:1], second[:1]], 1), fresh[0], torch.eye(1, 11, dtype=torch.bool))
    y1, _ = gcm(second[1:], fresh[1], start[1:])
    torch.testing.assert_close(y0[:, 6:], y_rollout[:1])
    torch.testing.assert_close(y1, y_rollout[1:])


def test_cartpole_floor_and_ceiling():
    """Without memory a scripted player keeps the pole up for about 40 steps; with the last two
    observations (finite-difference velocities) it keeps it up for every one of the 200."""
    from gcmlite.worlds.cartpole import DifferencePolicy, lean_policy, play_scripted

    floor = play_scripted(lean_policy, episodes=30)
    ceiling = play_scripted(DifferencePolicy(), episodes=30)
    assert 25 < floor.mean() < 60 and (ceiling == 200).all()
    rng = np.random.default_rng(0)
    random = play_scripted(lambda obs: int(rng.integers(2)), episodes=30)
    assert random.mean() < floor.mean()


def test_play_episode_can_forget():
    """With forget=True every step starts from an empty memory: the agent's beliefs are those
    of the current observation alone, so actions equal those of one-step calls."""
    from gcmlite.rl import play_episode

    result = train(PPOConfig(memory="lstm", seed=0, **SMALL))
    agent, env = result["agent"], gymnasium.make(envs.STATELESS_CARTPOLE)
    torch.manual_seed(0)
    torch.nn.init.orthogonal_(agent.policy.weight, 3.0)  # a policy that depends strongly on the belief
    ep = play_episode(agent, env, seed=4, greedy=True, forget=True)
    with torch.no_grad():
        logits, _, _ = agent(torch.as_tensor(ep["obs"])[:, None])  # (T, 1, A): each step alone
    assert np.array_equal(logits[:, 0].argmax(-1).numpy(), ep["actions"])
    remembered = play_episode(agent, env, seed=4, greedy=True)
    with torch.no_grad():
        logits, _, _ = agent(torch.as_tensor(remembered["obs"])[:, None])
    assert not np.array_equal(logits[:, 0].argmax(-1).numpy(), remembered["actions"])  # memory changed something


def test_kl_stop_ends_an_update_once_the_policy_has_moved_enough():
    """With a limit below any step's KL, each update takes its first step (the KL before it is
    0: the rollout's own policy) and stops at the second; without one it runs every pass."""
    small = {**SMALL, "update_epochs": 5, "num_minibatches": 1}
    stopped = train(PPOConfig(memory="gcm", seed=0, kl_stop=1e-9, **small))["metrics"]
    assert all(r["epochs"] == 1 for r in stopped)
    full = train(PPOConfig(memory="gcm", seed=0, **small))["metrics"]
    assert all(r["epochs"] == 5 for r in full)
    assert stopped[0]["kl"] > 0 and full[0]["kl"] > stopped[0]["kl"]
    with pytest.raises(ValueError, match="kl_stop"):
        train(PPOConfig(memory="mlp", kl_stop=0.0, **SMALL))


def test_on_iteration_sees_every_row_as_it_is_recorded():
    seen = []
    result = train(PPOConfig(memory="mlp", seed=0, **SMALL), on_iteration=seen.append)
    assert [r["iteration"] for r in seen] == [0, 1, 2]
    assert seen == result["metrics"]


def test_learned_obs_lets_the_learned_prior_read_the_observation():
    import gcmlite as g
    from gcmlite.core.graph import build_vertices
    from gcmlite.rl import make_memory

    size = 6
    for memory, config in (("gcml", {}), ("gcm", {"gcm_prior": "temporal+learned"})):
        blind = make_memory(PPOConfig(memory=memory, **config), size)
        seeing = make_memory(PPOConfig(memory=memory, learned_obs=True, **config), size)
        learned = [m for m in (blind.prior, seeing.prior) for m in m.modules() if isinstance(m, g.LearnedPrior)]
        assert [p.obs_size for p in learned] == [None, size]
    # Shuffled observations leave a blind prior's edges alone and move a seeing prior's.
    torch.manual_seed(0)
    x = torch.randn(1, 30, size)
    shuffled = x[:, torch.randperm(30)]
    start = torch.zeros(1, 30, dtype=torch.bool)
    start[:, 0] = True
    for obs, same in ((False, True), (True, False)):
        prior = make_memory(PPOConfig(memory="gcml", learned_obs=obs), size).prior
        state = g.GCM(size, 4).initial_state(1)
        a = prior.dense(build_vertices(state, x, start)[0])
        b = prior.dense(build_vertices(state, shuffled, start)[0])
        assert torch.equal(a != 0, b != 0) == same


def test_training_can_start_from_a_given_agent():
    from gcmlite.rl import make_agent

    config = PPOConfig(memory="gcm", seed=0, **SMALL)
    env = gymnasium.make(config.env_id)
    agent = make_agent(config, env)
    with torch.no_grad():
        agent.policy.bias.copy_(torch.tensor([3.0, -3.0]))  # a warm start that prefers one push
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    result = train(config, agent=agent)
    assert result["agent"] is agent and result["warm_start"] is True
    assert any(not torch.equal(before[k], v) for k, v in agent.state_dict().items())  # trained on
    fresh = train(config)
    assert "warm_start" not in fresh and fresh["metrics"][0]["mean_return"] != result["metrics"][0]["mean_return"]


def test_a_given_agent_must_fit_the_environment():
    from gcmlite.memories import MLP
    from gcmlite.rl import Agent

    config = PPOConfig(memory="mlp", seed=0, **SMALL)
    with pytest.raises(ValueError, match="3 actions"):
        train(config, agent=Agent(MLP(2, 8), 3))
    with pytest.raises(ValueError, match="reads 5 features"):
        train(config, agent=Agent(MLP(5, 8), 2))
    with pytest.raises(TypeError, match="gcmlite.rl.Agent"):
        train(config, agent=MLP(2, 8))


def test_play_episode_passes_reset_options_to_the_env():
    from gcmlite.rl import make_agent, play_episode
    from gcmlite.worlds import navigation as nav

    env = nav.NavigationEnv(encoder=lambda images: torch.zeros(len(images), nav.LATENT_SIZE), episode_steps=5)
    agent = make_agent(PPOConfig(memory="mlp", env_id=nav.NAVIGATION), env)
    for plan in [p.name for p in env.plans]:
        play_episode(agent, env, seed=0, options={"plan": plan})
        assert env.plan.name == plan
