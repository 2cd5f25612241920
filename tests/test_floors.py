"""Floors and ceilings: the memoryless and perfect-memory players of every experiment."""
import json
import math

import numpy as np
import pytest
import torch

from gcmlite.experiments import floors
from gcmlite.worlds.concentration import FLIP, RIGHT, SweepingPlayer, obs_layout
from gcmlite.worlds.navigation import FORWARD, FloorPlan, NavigationEnv, ReactivePlayer

ROOM = "\n".join(["#" * 16] + ["#" + "." * 14 + "#"] * 10 + ["#" * 16])


def test_gap_closed():
    assert floors.gap_closed(0.5, 0.2, 0.8) == pytest.approx(0.5)
    assert floors.gap_closed(0.2, 0.2, 0.8) == 0.0 and floors.gap_closed(0.8, 0.2, 0.8) == 1.0
    with pytest.raises(ValueError, match="ceiling"):
        floors.gap_closed(0.5, 0.8, 0.8)


def test_the_floor_is_the_better_of_the_scripted_player_and_the_trained_mlp():
    assert floors.memoryless_floor(0.5) == 0.5
    assert floors.memoryless_floor(0.5, [0.4, 0.8]) == pytest.approx(0.6)  # the MLP's seeds, averaged
    assert floors.memoryless_floor(0.5, [0.1, 0.2]) == 0.5


def test_sweeping_player_flips_face_down_cards_and_walks_away_from_a_mismatch():
    n, L = 8, obs_layout(8)
    obs = np.zeros(L["action"].stop, np.float32)
    obs[L["pointer_index"].start + 3] = 1.0
    player = SweepingPlayer(n, seed=0)
    assert player.act(obs) == FLIP  # face down under the pointer
    obs[L["pointer_value"].start + 1] = 1.0  # face up: the second card of a mismatch ...
    obs[L["flipped_index"].start + 2] = 1.0  # ... beside the first, left of it
    obs[L["flipped_value"].start + 0] = 1.0
    assert all(SweepingPlayer(n, seed=s).act(obs) == RIGHT for s in range(20))
    # It keeps nothing between steps but its random generator.
    assert set(vars(player)) == {"n", "layout", "rng"}


def test_reactive_player_walks_while_clear_and_turns_at_walls_and_bumps():
    plan = FloorPlan.parse(ROOM, "room")
    env = NavigationEnv([plan], observation="depth")
    player = ReactivePlayer(clear=0.6, turn_prob=0.0)
    env.reset(seed=0, options={"plan": "room", "position": [1.0, 1.5], "heading": 0.0})
    assert player.act(env) == FORWARD  # 2.75 m of floor ahead
    env.reset(seed=0, options={"plan": "room", "position": [0.55, 1.5], "heading": math.pi})
    assert player.act(env) != FORWARD  # the west wall 0.3 m ahead
    env.reset(seed=0, options={"plan": "room", "position": [1.0, 1.5], "heading": 0.0})
    env.collided = True  # as after a step that bumped
    assert player.act(env) != FORWARD
    with pytest.raises(ValueError, match="turn_prob"):
        ReactivePlayer(turn_prob=1.5)


def test_floors_lie_below_ceilings_and_are_written_with_their_provenance(tmp_path, monkeypatch):
    monkeypatch.setattr(floors, "TUNE_EPISODES", 4)
    monkeypatch.setattr(floors, "REACTIVE_GRID", {"clear": (0.6,), "turn_prob": (0.1, 0.2)})
    floors.main(["cartpole", "concentration", "navigation", "--episodes", "4", "--out", str(tmp_path)])
    cart = json.loads((tmp_path / "cartpole.json").read_text())
    assert cart["git"] and cart["cpu"] and cart["seed"] == floors.SEED
    p = cart["players"]
    assert p["random"]["mean"] < p["perfect"]["mean"] and p["memoryless"]["mean"] < p["perfect"]["mean"]
    assert len(p["perfect"]["returns"]) == 4
    conc = json.loads((tmp_path / "concentration.json").read_text())
    assert set(conc) >= {"n8", "n10", "n12"}
    assert all(conc[n]["players"]["perfect"]["mean"] > conc[n]["players"]["memoryless"]["mean"] for n in ("n8", "n10"))
    nav = json.loads((tmp_path / "navigation.json").read_text())
    paper, places = nav["navigation"]["players"], nav["places"]["players"]
    assert nav["plans"] == [p.name for p in NavigationEnv(observation="depth").plans]  # every plan its turn
    assert nav["places"]["revisit_cost"] == floors.PLACES_WORLD["revisit_cost"] > 0
    # the same episodes under two rewards: the same areas found, charged only in "places"
    assert paper["perfect"]["new"] == places["perfect"]["new"]
    c = floors.PLACES_WORLD["revisit_cost"]
    expected = 0.01 * places["perfect"]["new"] - c * places["perfect"]["wasted"]
    assert places["perfect"]["mean"] == pytest.approx(expected)
    assert set(nav["cost_scan"]) == {str(c) for c in floors.COST_SCAN}
    assert set(nav["places"]["reactive"]) == {"clear", "turn_prob"}
    # the places floor copied into what the agents see, on the same episodes, once per seed
    monkeypatch.setattr(floors, "SIGHT_GAMES", 2)
    monkeypatch.setattr(floors, "SIGHT_STEPS", 3)
    monkeypatch.setattr(floors, "SIGHT_SEEDS", (0, 1))
    floors.main(["sight", "--episodes", "2", "--out", str(tmp_path)])
    sight = json.loads((tmp_path / "sight.json").read_text())
    assert sight["reactive"] == nav["places"]["reactive"] and set(sight["copies"]) == {"0", "1"}
    assert sight["players"]["memoryless"]["returns"] == places["memoryless"]["returns"][:2]
    assert sight["players"]["copy"]["episodes"] == 4
    # the same copies again, whatever the global generator holds
    torch.manual_seed(123)
    again = floors.sight_floors(2, out=tmp_path)
    assert again["copies"] == sight["copies"]


def test_navigation_floors_want_as_many_episodes_of_every_plan(tmp_path):
    with pytest.raises(ValueError, match="multiples of the 4 training plans"):
        floors.navigation_floors(6, out=tmp_path)


def test_the_sight_floor_needs_the_navigation_floor_first(tmp_path):
    with pytest.raises(FileNotFoundError, match="floors navigation"):
        floors.sight_floors(2, out=tmp_path)


def test_a_missing_floors_file_names_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(floors, "DATA", tmp_path)
    with pytest.raises(FileNotFoundError, match="python -m gcmlite.experiments.floors cartpole"):
        floors.load_floors("cartpole")


def test_the_command_runs_every_experiment_by_default_and_refuses_unknown_ones(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(floors, "FLOORS", {"a": lambda n, out: ran.append("a") or {"players": {}},
                                           "b": lambda n, out: ran.append("b") or {"players": {}}})
    floors.main(["--out", str(tmp_path)])
    assert ran == ["a", "b"] and (tmp_path / "b.json").exists()
    with pytest.raises(SystemExit):
        floors.main(["c", "--out", str(tmp_path)])
