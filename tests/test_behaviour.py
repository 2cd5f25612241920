"""Counting what navigation agents do with their steps (gcmlite.experiments.behaviour)."""
import torch

from gcmlite.experiments.behaviour import agent_behaviour, count_steps
from gcmlite.experiments.sweeps import PLACES_WORLD
from gcmlite.rl import PPOConfig, make_agent
from gcmlite.worlds import navigation as nav


def _world(steps=40):
    return nav.NavigationEnv(encoder=lambda images: torch.zeros(len(images), nav.LATENT_SIZE),
                             episode_steps=steps, **PLACES_WORLD)


def test_every_step_is_counted_once():
    env = _world()
    walk = count_steps(env, lambda obs: nav.FORWARD, lambda s: None, episodes=3)
    assert walk["turns"] == 0 and walk["new"] + walk["wasted"] == 40  # every step forward, paid or not
    assert walk["bumps"] > 0 and walk["wasted"] >= walk["bumps"]  # a bump is a forward step not paid
    assert abs(walk["return"] - (nav.AREA_REWARD * walk["new"] - PLACES_WORLD["revisit_cost"] * walk["wasted"])) < 1e-9
    spin = count_steps(env, lambda obs: nav.LEFT, lambda s: None, episodes=3)
    assert spin == {"return": 0.0, "new": 0.0, "wasted": 0.0, "bumps": 0.0, "turns": 40.0}


def test_forgetting_changes_nothing_for_an_agent_without_memory_and_something_with():
    env = _world()
    for memory, same in (("mlp", True), ("lstm", False)):
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=memory, env_id=nav.NAVIGATION, env_kwargs=PLACES_WORLD), env)
        with torch.no_grad():  # a strong recurrent weight, so the LSTM's memory matters
            for name, p in agent.memory.named_parameters():
                if "weight_hh" in name:
                    p.mul_(20)
        kept = agent_behaviour(agent, env, forget=False, episodes=3)
        lost = agent_behaviour(agent, env, forget=True, episodes=3)
        assert (kept == lost) == same, (memory, kept, lost)
        assert kept == agent_behaviour(agent, env, forget=False, episodes=3)  # seeded per episode


def test_the_learned_prior_agent_is_counted_the_same_twice():
    env = _world(steps=20)
    torch.manual_seed(0)
    agent = make_agent(PPOConfig(memory="gcm", gcm_prior="learned", env_id=nav.NAVIGATION,
                                 env_kwargs=PLACES_WORLD), env)
    with torch.no_grad():  # a policy that follows the belief, so different edges act differently
        agent.policy.weight.mul_(300)
    first = agent_behaviour(agent, env, episodes=2)
    torch.manual_seed(123)  # the global generator moved: the GCM's noise seeds must not depend on it
    assert agent_behaviour(agent, env, episodes=2) == first


def test_the_floors_episodes_give_every_plan_its_turn():
    env = _world(steps=5)
    names = [p.name for p in env.plans]
    seen = []
    count_steps(env, lambda obs: nav.FORWARD, lambda s: seen.append(env.plan.name), episodes=2 * len(names))
    assert seen == names * 2
    torch.manual_seed(0)
    agent = make_agent(PPOConfig(memory="mlp", env_id=nav.NAVIGATION, env_kwargs=PLACES_WORLD), env)
    plays = []
    real = env.reset
    env.reset = lambda **kw: plays.append(kw.get("options")) or real(**kw)
    agent_behaviour(agent, env, episodes=len(names))
    assert plays == [{"plan": n} for n in names]


def test_workers_count_the_same_as_one_process(tmp_path):
    from gcmlite.experiments.behaviour import places_behaviour
    from gcmlite.rl import train

    for seed in (0, 1):
        train(PPOConfig(memory="lstm", env_id=nav.NAVIGATION, env_kwargs=PLACES_WORLD, seed=seed, total_steps=32,
                        num_envs=2, num_steps=16, update_epochs=1, progress=False),
              out=tmp_path / "runs" / f"lstm_seed{seed}.json")
    one = places_behaviour(tmp_path, episodes=1, folders=("runs",))
    assert set(one["agents"]) == {"runs/lstm_seed0", "runs/lstm_seed1"}
    assert places_behaviour(tmp_path, episodes=1, folders=("runs",), workers=2) == one


def test_agents_whose_weights_are_unchanged_keep_their_counts(tmp_path, monkeypatch):
    from gcmlite.experiments import behaviour
    from gcmlite.rl import train

    def run(seed):
        train(PPOConfig(memory="mlp", env_id=nav.NAVIGATION, env_kwargs=PLACES_WORLD, seed=seed, total_steps=32,
                        num_envs=2, num_steps=16, update_epochs=1, progress=False),
              out=tmp_path / "runs" / "mlp_seed0.json")

    run(0)
    first = behaviour.places_behaviour(tmp_path, episodes=1, folders=("runs",))
    entry = first["agents"]["runs/mlp_seed0"]
    assert entry["weights"] == behaviour.weights_digest(tmp_path / "runs" / "mlp_seed0.json")
    counted = []
    real = behaviour._agent_counts
    monkeypatch.setattr(behaviour, "_agent_counts", lambda *a: counted.append(a) or real(*a))
    assert behaviour.places_behaviour(tmp_path, episodes=1, folders=("runs",), known=first["agents"]) == first
    assert counted == []  # nothing played again
    run(1)  # new weights under the same name: counted again
    again = behaviour.places_behaviour(tmp_path, episodes=1, folders=("runs",), known=first["agents"])
    assert len(counted) == 1 and again["agents"]["runs/mlp_seed0"]["weights"] != entry["weights"]


def test_concentration_games_forget_nothing_without_memory_and_something_with():
    from gcmlite.experiments.behaviour import game_returns
    from gcmlite.worlds.concentration import CONCENTRATION, Concentration

    table = Concentration(8)
    for memory, same in (("mlp", True), ("lstm", False)):
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=memory, env_id=CONCENTRATION, env_kwargs={"num_cards": 8}), table)
        with torch.no_grad():  # a strong recurrent weight, so the LSTM's memory matters
            for name, p in agent.memory.named_parameters():
                if "weight_hh" in name:
                    p.mul_(20)
            agent.policy.weight.mul_(30)  # and a policy that follows the belief
        kept = game_returns(agent, table, forget=False, games=20)
        lost = game_returns(agent, table, forget=True, games=20)
        assert (kept == lost) == same, (memory, kept, lost)
        assert kept == game_returns(agent, table, forget=False, games=20)  # seeded per game


def test_concentration_agents_are_counted_by_folder_and_kept_while_unchanged(tmp_path, monkeypatch):
    from gcmlite.experiments import behaviour
    from gcmlite.rl import train
    from gcmlite.worlds.concentration import CONCENTRATION

    for seed in (0, 1):
        train(PPOConfig(memory="gcm", gcm_prior="temporal+identity", env_id=CONCENTRATION,
                        env_kwargs={"num_cards": 8}, seed=seed, total_steps=32, num_envs=2, num_steps=16,
                        update_epochs=1, progress=False),
              out=tmp_path / "n8" / f"gcm_identity_seed{seed}.json")
    one = behaviour.concentration_behaviour(tmp_path, games=3, folders=("n8",))
    assert set(one["agents"]) == {"n8/gcm_identity_seed0", "n8/gcm_identity_seed1"}
    for entry in one["agents"].values():
        assert set(entry) == {"memory", "forget", "weights"}
        assert 0 <= entry["memory"]["return"] <= 1 and 0 <= entry["forget"]["return"] <= 1
    assert behaviour.concentration_behaviour(tmp_path, games=3, folders=("n8",), workers=2) == one
    counted = []
    real = behaviour._game_counts
    monkeypatch.setattr(behaviour, "_game_counts", lambda *a: counted.append(a) or real(*a))
    assert behaviour.concentration_behaviour(tmp_path, games=3, folders=("n8",), known=one["agents"]) == one
    assert counted == []  # nothing played again


def test_the_command_refuses_an_unknown_world(capsys):
    import pytest

    from gcmlite.experiments import behaviour

    with pytest.raises(SystemExit):
        behaviour.main(["chess"])
    assert "invalid choice: 'chess'" in capsys.readouterr().err
