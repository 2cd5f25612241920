"""The concentration game's rules, observation and registration."""
import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gcmlite.worlds.concentration import CONCENTRATION, EPISODE_LENGTH, FLIP, LEFT, RIGHT, Concentration


def make(n=8, seed=0):
    env = Concentration(n)
    env.reset(seed=seed)
    return env


def go_to(env, card):
    """Move the pointer to ``card``; returns the last step's outputs (None if already there)."""
    out = None
    while env.pointer != card:
        out = env.step(LEFT if card < env.pointer else RIGHT)
    return out


def flip(env, card):
    go_to(env, card)
    return env.step(FLIP)


def pair_of(env, card):
    return int(np.nonzero((env.values == env.values[card]) & (np.arange(env.num_cards) != card))[0][0])


def other_value(env, card):
    return int(np.nonzero(env.values != env.values[card])[0][0])


def part(env, obs, name):
    return obs[env.layout[name]]


def test_a_match_stays_face_up_and_pays_two_over_n():
    env = make()
    _, r1, *_ = flip(env, 0)
    obs, r2, term, trunc, info = flip(env, pair_of(env, 0))
    assert (r1, r2) == (0.0, 2.0 / 8)
    assert env.matched[[0, pair_of(env, 0)]].all() and info["matched"] == 1
    assert not part(env, obs, "flipped_value").any()  # nothing waits for a partner any more
    go_to(env, 0)
    obs = env.step(FLIP)[0]  # flipping a matched card does nothing
    assert part(env, obs, "pointer_value").argmax() == env.values[0] and not part(env, obs, "flipped_index").any()


def test_a_mismatch_shows_both_cards_for_one_step_then_turns_back():
    env = make()
    flip(env, 0)
    second = other_value(env, 0)
    obs, reward, *_ = flip(env, second)
    assert reward == 0.0 and not env.matched.any()
    assert part(env, obs, "pointer_value").argmax() == env.values[second]
    assert part(env, obs, "flipped_index").argmax() == 0 and part(env, obs, "flipped_value").argmax() == env.values[0]
    obs, *_ = env.step(LEFT if second > 0 else RIGHT)  # acting again turns both back down
    assert not part(env, obs, "flipped_value").any()
    obs, *_ = go_to(env, second)
    assert not part(env, obs, "pointer_value").any()
    obs, *_ = go_to(env, 0)
    assert not part(env, obs, "pointer_value").any()


def test_face_down_values_are_hidden():
    env = make()
    obs = env._observation()
    assert not part(env, obs, "pointer_value").any()
    obs, *_ = env.step(FLIP)
    assert part(env, obs, "pointer_value").argmax() == env.values[env.pointer]
    assert part(env, obs, "flipped_index").argmax() == env.pointer


@pytest.mark.parametrize("n", [8, 10, 12])
def test_clearing_the_table_pays_one_and_ends_the_game(n):
    env = make(n, seed=n)
    total, done, seen = 0.0, False, set()
    for card in range(n):
        if card in seen:
            continue
        partner = pair_of(env, card)
        seen |= {card, partner}
        _, r1, t1, _, _ = flip(env, card)
        obs, r2, done, trunc, _ = flip(env, partner)
        total += r1 + r2
        assert not trunc
    assert done and np.isclose(total, 1.0)
    assert env.matched.all()


@pytest.mark.parametrize("n", [8, 10, 12])
def test_the_time_limit_truncates(n):
    env = make(n)
    for step in range(EPISODE_LENGTH[n]):
        _, _, term, trunc, _ = env.step(LEFT)
        assert not term
        assert trunc == (step == EPISODE_LENGTH[n] - 1)


def test_pointer_stops_at_the_ends_and_previous_action_is_observed():
    env = make()
    go_to(env, 0)
    obs, *_ = env.step(LEFT)
    assert env.pointer == 0 and part(env, obs, "action").argmax() == LEFT
    assert part(env, obs, "pointer_index").argmax() == 0


def test_observation_layout_covers_the_observation():
    env = make(10)
    sizes = {k: s.stop - s.start for k, s in env.layout.items()}
    assert sizes == {"pointer_index": 10, "pointer_value": 5, "flipped_index": 10, "flipped_value": 5, "action": 3}
    assert env.observation_space.shape == (33,)


def test_registered_and_passes_the_env_checker():
    env = gymnasium.make(CONCENTRATION, num_cards=10)
    assert env.unwrapped.num_cards == 10 and env.unwrapped.max_steps == 75
    check_env(env.unwrapped, skip_render_check=True)


def test_same_seed_same_game():
    a, b = make(seed=3), make(seed=3)
    assert (a.values == b.values).all() and a.pointer == b.pointer
    rng = np.random.default_rng(0)
    for action in rng.integers(0, 3, 60):
        oa, ob = a.step(action), b.step(action)
        assert np.array_equal(oa[0], ob[0]) and oa[1:4] == ob[1:4]
        if oa[2] or oa[3]:
            break


@pytest.mark.parametrize("bad", [7, 2, 0, "8"])
def test_bad_num_cards(bad):
    with pytest.raises(ValueError, match="num_cards"):
        Concentration(bad)


def test_bad_action():
    env = make()
    with pytest.raises(ValueError, match="invalid action"):
        env.step(3)


@pytest.mark.parametrize("n", [8, 10, 12])
def test_perfect_memory_clears_the_table_and_random_play_does_not(n):
    from gcmlite.worlds.concentration import RandomPlayer, RememberingPlayer
    from gcmlite.rl.imitation import record_games

    env = Concentration(n)
    remembering = record_games(env, lambda: RememberingPlayer(n), 20, seed=0)[2]  # a fresh memory per game
    random = record_games(env, lambda: RandomPlayer(0), 20, seed=0)[2]
    assert remembering.mean() > 0.95 and random.mean() < 0.3
