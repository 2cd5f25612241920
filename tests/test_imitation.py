"""Imitation: recording games, cloning a player, playing the clone."""
import numpy as np
import pytest
import torch

from gcmlite import GCM, TemporalPrior
from gcmlite.worlds.concentration import Concentration, RememberingPlayer
from gcmlite.rl.imitation import IGNORE, clone, play, record_games


class Always:
    def __init__(self, action):
        self.action = action

    def act(self, obs):
        return self.action


def test_record_games_pads_with_ignored_actions():
    env = Concentration(4, max_steps=30)
    obs, actions, returns = record_games(env, lambda: RememberingPlayer(4), 5, seed=0)
    lengths = (actions != IGNORE).sum(1)
    assert obs.shape == (5, int(lengths.max()), env.observation_space.shape[0]) and actions.shape == obs.shape[:2]
    assert lengths.min() < lengths.max()  # games end at different steps
    for g, n in enumerate(lengths.tolist()):
        assert (obs[g, n:] == 0).all() and (actions[g, n:] == IGNORE).all() and (actions[g, :n] >= 0).all()
    assert np.allclose(returns, 1.0)  # a perfect memory clears 4 cards in 30 steps


def test_padding_does_not_change_the_steps_before_it():
    env = Concentration(4, max_steps=30)
    obs, actions, _ = record_games(env, lambda: RememberingPlayer(4), 4, seed=1)
    agent = clone(GCM(obs.shape[-1], 8, TemporalPrior((1, 2))), obs, actions, 3, steps=1)
    n = int((actions[0] != IGNORE).sum())
    with torch.no_grad():
        padded, _ = agent(obs[:1])
        alone, _ = agent(obs[:1, :n])
    assert torch.allclose(padded[:, :n], alone, atol=1e-6)


def test_a_clone_copies_a_simple_player():
    env = Concentration(4, max_steps=10)
    obs, actions, _ = record_games(env, lambda: Always(1), 8, seed=0)
    agent = clone(GCM(obs.shape[-1], 8), obs, actions, 3, steps=60, lr=1e-2)
    assert agent.losses[-1] < 0.1 * agent.losses[0]
    with torch.no_grad():
        logits, _ = agent(obs)
    assert (logits.argmax(-1) == 1).all()
    assert play(agent, env, 2, seed=0).shape == (2,)


def test_bad_input():
    obs = torch.zeros(2, 5, 3)
    with pytest.raises(ValueError, match="actions"):
        clone(GCM(3, 4), obs, torch.zeros(2, 4, dtype=torch.int64), 3)
    with pytest.raises(TypeError, match="int64"):
        clone(GCM(3, 4), obs, torch.zeros(2, 5), 3)
    with pytest.raises(ValueError, match="num_games"):
        record_games(Concentration(4), lambda: Always(0), 0)


# -- warm starts: PPO from a clone of a scripted player -------------------------------------
import gymnasium  # noqa: E402

from gcmlite.rl import PPOConfig, make_agent, train  # noqa: E402
from gcmlite.rl.imitation import WARM_PLAYERS, warm_start  # noqa: E402
from gcmlite.worlds import CONCENTRATION  # noqa: E402

WARM = {"player": "remembering", "games": 200, "steps": 300}


def _warm_config(**fields):
    return PPOConfig(env_id=CONCENTRATION, env_kwargs={"num_cards": 4}, memory="gcm", gcm_prior="identity",
                     gcm_aggregation="mean", hidden_size=16, progress=False, **fields)


def _agreement(agent, env, seed):
    """The share of a RememberingPlayer's actions that the agent's greedy policy takes, on
    games the player plays."""
    obs, actions, _ = record_games(env, lambda: RememberingPlayer(4), 30, seed=seed)
    with torch.no_grad():
        logits, _, _ = agent(obs)
    valid = actions != IGNORE
    return float((logits.argmax(-1) == actions)[valid].float().mean())


def test_a_warm_start_clones_the_player_into_the_agent():
    config = _warm_config(warm_start=WARM)
    env = gymnasium.make(config.env_id, **config.env_kwargs)
    torch.manual_seed(0)
    fresh = make_agent(config, env)
    before = _agreement(fresh, env, seed=50_000)
    summary = warm_start(fresh, env, config.warm_start, seed=0)
    after = _agreement(fresh, env, seed=50_000)
    assert after > 0.85 and after > before + 0.3, (before, after)
    assert summary["player_return"] == pytest.approx(1.0) and summary["clone_loss"] < 0.5
    # the agent's normaliser holds the recorded observations' statistics (the played steps only)
    obs, actions, _ = record_games(env, lambda: RememberingPlayer(4), WARM["games"], seed=summary["games_seed"])
    played = obs[actions != IGNORE].double()
    assert torch.allclose(fresh.obs_norm.mean, played.mean(0), atol=1e-4)


def test_train_starts_from_the_warm_start_and_records_it():
    # One iteration with a zero step size: PPO changes nothing, so the trained agent is the clone.
    config = _warm_config(warm_start=WARM, total_steps=8 * 32, learning_rate=0.0)
    result = train(config)
    env = gymnasium.make(config.env_id, **config.env_kwargs)
    assert _agreement(result["agent"], env, seed=50_000) > 0.85
    assert result["warm_start"]["player"] == "remembering" and result["config"]["warm_start"] == WARM
    again = train(config)
    assert [r["return_100"] for r in again["metrics"]] == [r["return_100"] for r in result["metrics"]]


def test_warm_start_bad_input():
    env = gymnasium.make(CONCENTRATION, num_cards=4)
    agent = make_agent(_warm_config(), env)
    with pytest.raises(ValueError, match="unknown warm-start player 'perfect'.*remembering"):
        warm_start(agent, env, {"player": "perfect"})
    with pytest.raises(ValueError, match="warm_start needs a 'player'"):
        warm_start(agent, env, {"games": 10})
    with pytest.raises(ValueError, match="unknown warm_start keys \\['gamse'\\]"):
        warm_start(agent, env, {"player": "remembering", "gamse": 10})
    with pytest.raises(ValueError, match="games must be an integer >= 1"):
        warm_start(agent, env, {"player": "remembering", "games": 0})
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        warm_start(agent, env, {"player": "remembering", "steps": 0})
    with pytest.raises(TypeError, match="warm_start takes a dict"):
        warm_start(agent, env, "remembering")
    with pytest.raises(ValueError, match="unknown warm-start player"):
        train(_warm_config(warm_start={"player": "nobody"}, total_steps=256))
    assert set(WARM_PLAYERS) >= {"remembering", "reactive"}


def test_train_takes_an_agent_or_a_warm_start_not_both():
    config = _warm_config(warm_start=WARM, total_steps=256)
    agent = make_agent(_warm_config(), gymnasium.make(CONCENTRATION, num_cards=4))
    with pytest.raises(ValueError, match="either an agent or config.warm_start"):
        train(config, agent=agent)


# -- the linear probe --------------------------------------------------------------------------
from gcmlite.rl.imitation import linear_probe  # noqa: E402


def test_a_linear_probe_reads_what_a_line_separates_and_nothing_from_noise():
    g = torch.Generator().manual_seed(0)
    features = torch.randn(40, 30, 6, generator=g)
    labels = (features[..., 0] - features[..., 3] > 0).long()
    labels[:, ::4] = IGNORE  # left out, wherever they are
    assert linear_probe(features, labels, fit_games=30) > 0.95
    noise = torch.randint(2, (40, 30), generator=g)
    assert abs(linear_probe(features, noise, fit_games=30) - 0.5) < 0.1
    # the same fit twice, whatever the global generator holds
    torch.manual_seed(5)
    assert linear_probe(features, noise, fit_games=30) == linear_probe(features, noise, fit_games=30)


def test_linear_probe_bad_input():
    features, labels = torch.zeros(4, 5, 3), torch.zeros(4, 5, dtype=torch.long)
    with pytest.raises(ValueError, match=r"features \(G, T, H\) and labels \(G, T\)"):
        linear_probe(features[0], labels, fit_games=2)
    with pytest.raises(ValueError, match="fit_games must leave games on both sides"):
        linear_probe(features, labels, fit_games=4)
    with pytest.raises(ValueError, match="labels must be 0, 1 or IGNORE"):
        linear_probe(features, labels + 2, fit_games=2)
