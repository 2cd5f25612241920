"""PPOConfig.reward_aux: an auxiliary loss that asks the belief what the last step earned."""
import math

import gymnasium
import pytest
import torch

from gcmlite.rl import PPOConfig, make_agent, train
from gcmlite.worlds.cartpole import STATELESS_CARTPOLE
from gcmlite.rl.imitation import IGNORE
from gcmlite.rl.training import reward_classes

SMALL = dict(total_steps=3 * 4 * 24, num_envs=4, num_steps=24, update_epochs=2, num_minibatches=2,
             hidden_size=8, progress=False)


def test_reward_classes_label_each_step_by_the_reward_before_it():
    reward = torch.tensor([[0.5, 0.0, -0.2, 0.01, 0.0]])  # (N, T)
    start = torch.tensor([[False, False, False, True, False]])
    # step 0: its reward came in the last segment; step 3: a new episode, no step before it
    expected = torch.tensor([[IGNORE, 2, 1, IGNORE, 2]])
    assert torch.equal(reward_classes(reward, start), expected)
    with pytest.raises(ValueError, match="reward .* start"):
        reward_classes(reward, start[:, :3])


def test_the_reward_head_leaves_the_other_weights_as_they_were():
    env = gymnasium.make(STATELESS_CARTPOLE)
    agents, after = {}, {}
    for aux in (0.0, 0.5):
        torch.manual_seed(0)
        agents[aux] = make_agent(PPOConfig(memory="gcm", hidden_size=8, reward_aux=aux), env)
        after[aux] = torch.rand(3)  # where the global generator was left
    without, with_head = agents[0.0], agents[0.5]
    assert without.reward is None and with_head.reward.out_features == 3
    assert torch.equal(after[0.0], after[0.5])
    weights = without.state_dict()
    for name, value in with_head.state_dict().items():
        if name.startswith("reward."):
            assert not value.any(), name  # zero: the loss starts at ln 3 and pulls nothing at first
        else:
            assert torch.equal(value, weights[name]), name


def test_reward_aux_trains_the_head_and_reports_its_loss(tmp_path):
    from gcmlite.rl import load_agent

    # CartPole pays +1 at every step: the head learns the one class it sees
    config = PPOConfig(memory="gcm", seed=0, reward_aux=1.0, learning_rate=0.02, anneal_lr=False,
                       **{**SMALL, "total_steps": 6 * 4 * 24})
    result = train(config, out=tmp_path / "run.json")
    losses = [row["reward_loss"] for row in result["metrics"]]
    assert losses[0] < math.log(3) + 1e-6 and losses[-1] < 0.5 * losses[0]
    agent, _ = load_agent(tmp_path / "run.json")
    assert torch.equal(agent.reward.weight, result["agent"].reward.weight)
    # without it, no head and no column
    plain = train(PPOConfig(memory="gcm", seed=0, **SMALL))
    assert plain["agent"].reward is None and "reward_loss" not in plain["metrics"][0]


def test_reward_aux_moves_the_memory_and_nothing_when_zero():
    a = train(PPOConfig(memory="lstm", seed=0, **SMALL))
    b = train(PPOConfig(memory="lstm", seed=0, reward_aux=0.0, **SMALL))
    c = train(PPOConfig(memory="lstm", seed=0, reward_aux=1.0, **SMALL))
    assert a["metrics"][-1]["policy_loss"] == b["metrics"][-1]["policy_loss"]
    memory = lambda r: torch.cat([p.flatten() for p in r["agent"].memory.parameters()])  # noqa: E731
    assert torch.equal(memory(a), memory(b)) and not torch.equal(memory(a), memory(c))


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_bad_reward_aux(bad):
    with pytest.raises(ValueError, match="reward_aux"):
        train(PPOConfig(memory="mlp", reward_aux=bad, **SMALL))


def test_a_given_agent_must_have_the_head_exactly_when_the_loss_is_on():
    env = gymnasium.make(STATELESS_CARTPOLE)
    plain = make_agent(PPOConfig(memory="mlp", hidden_size=8), env)
    headed = make_agent(PPOConfig(memory="mlp", hidden_size=8, reward_aux=0.5), env)
    with pytest.raises(ValueError, match="has no reward head"):
        train(PPOConfig(memory="mlp", reward_aux=0.5, **SMALL), agent=plain)
    with pytest.raises(ValueError, match="has a reward head"):
        train(PPOConfig(memory="mlp", **SMALL), agent=headed)
    assert train(PPOConfig(memory="mlp", reward_aux=0.5, **SMALL), agent=headed)["metrics"][0]["reward_loss"] > 0
