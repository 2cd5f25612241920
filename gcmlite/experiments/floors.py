"""Floors and ceilings: what each experiment's task pays a player with no memory, and one with
perfect memory, on the same episodes.

    python -m gcmlite.experiments.floors                # every experiment: data/floors/<experiment>.json
    python -m gcmlite.experiments.floors navigation     # one
    python -m gcmlite.experiments.floors sight          # after navigation: its floor copied into what agents see

A comparison of memories means something only where these two lines lie far apart. The floor
is the best memoryless player we could write (a trained MLP, whose results are in the runs'
files, may do better; the chapters take the higher of the two); the ceiling is a scripted
player with perfect memory. A model's result is then also the share of the memory gap it
closes, :func:`gap_closed`. Scripted players ignore the reward, so navigation's players are
played once and scored under each world's reward (the paper's, and "places", which charges
for walking where the agent has been).
"""
from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from ..provenance import DATA, cpu_name, git_revision
from .sweeps import PLACES_WORLD

SEED = 1000  # evaluation episodes: env seeds SEED, SEED + 1, ... (navigation: every plan in turn)
TUNE_SEED = 5000  # navigation's reactive player is chosen on other episodes than it is scored on
EPISODES = {"cartpole": 100, "concentration": 500, "navigation": 100}  # navigation: 25 per training plan
TUNE_EPISODES = 32
REACTIVE_GRID = {"clear": (0.6, 1.0, 1.5), "turn_prob": (0.05, 0.1, 0.15, 0.2, 0.3)}
COST_SCAN = (0.0, 0.005, 0.01, 0.015, 0.02)  # revisit costs the navigation file also scores
SIGHT_GAMES, SIGHT_STEPS, SIGHT_SEEDS = 100, 1000, (0, 1, 2)  # the floor's copy: games, cloning steps, seeds


def gap_closed(model: float, floor: float, ceiling: float) -> float:
    """The share of the memory gap a result closes: (model - floor) / (ceiling - floor)."""
    if not ceiling > floor:
        raise ValueError(f"the ceiling ({ceiling}) must lie above the floor ({floor})")
    return (model - floor) / (ceiling - floor)


def memoryless_floor(scripted: float, trained=()) -> float:
    """The floor a memory must rise above: the best scripted player without memory, or the
    trained MLP (the mean of its seeds' final returns) where that ends higher."""
    trained = list(trained)
    return max(float(scripted), float(np.mean(trained))) if trained else float(scripted)


def _summary(returns, **more) -> dict:
    r = np.asarray(returns, dtype=float)
    return {"mean": float(r.mean()), "std": float(r.std(ddof=1)) if len(r) > 1 else 0.0, "episodes": len(r),
            **more, "returns": [round(float(x), 6) for x in r]}


def cartpole_floors(episodes: int | None = None, out=None) -> dict:
    """Stateless CartPole: random pushes, the memoryless lean policy, two steps of perfect memory."""
    from ..worlds.cartpole import DifferencePolicy, lean_policy, play_scripted

    n = episodes or EPISODES["cartpole"]
    rng = np.random.default_rng(SEED)
    players = {"random": lambda obs: int(rng.integers(2)), "memoryless": lean_policy, "perfect": DifferencePolicy()}
    about = {"random": "uniform pushes", "memoryless": "lean_policy: push towards the side the pole leans to",
             "perfect": "DifferencePolicy: velocities from the last two observations, a linear controller"}
    return {"players": {k: _summary(play_scripted(p, n, seed=SEED), player=about[k]) for k, p in players.items()}}


def concentration_floors(episodes: int | None = None, out=None, cards=(8, 10, 12)) -> dict:
    """The concentration game at each n: random play, SweepingPlayer, RememberingPlayer."""
    from ..rl.imitation import record_games
    from ..worlds.concentration import Concentration, RandomPlayer, RememberingPlayer, SweepingPlayer

    n_games = episodes or EPISODES["concentration"]
    out = {}
    for n in cards:
        table, seeds = Concentration(n), itertools.count(SEED)
        makers = {"random": lambda: RandomPlayer(next(seeds)), "memoryless": lambda: SweepingPlayer(n, next(seeds)),
                  "perfect": lambda: RememberingPlayer(n)}
        about = {"random": "uniform actions", "memoryless": "SweepingPlayer", "perfect": "RememberingPlayer"}
        out[f"n{n}"] = {"players": {k: _summary(record_games(table, make, n_games, seed=SEED)[2], player=about[k])
                                    for k, make in makers.items()}}
    return out


def navigation_floors(episodes: int | None = None, out=None) -> dict:
    """Navigation: random actions, the best ReactivePlayer of REACTIVE_GRID (chosen on other
    episodes, per world), the ExplorerPlayer without and with its memory of places; scored
    under the paper's reward, under the "places" world's, and at every cost of COST_SCAN."""
    from ..worlds.navigation import AREA_REWARD, ExplorerPlayer, NavigationEnv, RandomPlayer, ReactivePlayer, play

    env = NavigationEnv(observation="depth")  # the players read the world itself; the rules are the same
    n = episodes or EPISODES["navigation"]
    if n % len(env.plans) or TUNE_EPISODES % len(env.plans):
        raise ValueError(f"navigation floors play every plan in turn: episodes ({n}) and TUNE_EPISODES "
                         f"({TUNE_EPISODES}) must be multiples of the {len(env.plans)} training plans")

    def score(stats, cost):
        return AREA_REWARD * stats["new"] - cost * stats["wasted"]

    grid = [dict(zip(REACTIVE_GRID, v)) for v in itertools.product(*REACTIVE_GRID.values())]
    tuning = [play(env, lambda s, k=k: ReactivePlayer(**k, seed=s), TUNE_EPISODES, TUNE_SEED, each_plan=True)
              for k in grid]
    played = {"random": play(env, lambda s: RandomPlayer(s), n, SEED, each_plan=True),
              "blind explorer": play(env, lambda s: ExplorerPlayer(False, seed=s), n, SEED, each_plan=True),
              "perfect": play(env, lambda s: ExplorerPlayer(True, seed=s), n, SEED, each_plan=True)}
    best = {}
    for cost in sorted({*COST_SCAN, PLACES_WORLD["revisit_cost"]}):
        i = int(np.argmax([score(t, cost).mean() for t in tuning]))
        best[cost] = grid[i]
    for kwargs in {json.dumps(k, sort_keys=True) for k in best.values()}:
        k = json.loads(kwargs)
        played[f"reactive {kwargs}"] = play(env, lambda s: ReactivePlayer(**k, seed=s), n, SEED, each_plan=True)

    def world(cost):
        players = {name: played[name] for name in ("random", "blind explorer", "perfect")}
        players["memoryless"] = played[f"reactive {json.dumps(best[cost], sort_keys=True)}"]
        about = {"random": "uniform actions", "blind explorer": "ExplorerPlayer(remember=False): its map, no memory",
                 "perfect": "ExplorerPlayer(remember=True): its map and every point paid for",
                 "memoryless": f"ReactivePlayer{best[cost]}, the best of REACTIVE_GRID on other episodes"}
        return {"revisit_cost": cost, "reactive": best[cost], "players": {
            k: _summary(score(s, cost), player=about[k], new=float(s["new"].mean()), wasted=float(s["wasted"].mean()),
                        bumps=float(s["bumps"].mean())) for k, s in players.items()}}

    return {"plans": [str(p) for p in played["perfect"]["plan"]],  # every player's, episode by episode
            "navigation": world(0.0), "places": world(PLACES_WORLD["revisit_cost"]),
            "cost_scan": {str(c): {k: v["mean"] for k, v in world(c)["players"].items()} for c in COST_SCAN}}


def sight_floors(episodes: int | None = None, out=None) -> dict:
    """Is the places world's floor within the agents' sight? Its ReactivePlayer reads the depth
    image; the agents read the VAE's code of it. The player, as navigation.json in ``out`` (the
    floors folder, default data/floors) chose it for that world, is copied by behaviour cloning
    from SIGHT_GAMES recorded games into an MLP that sees what the agents see, SIGHT_STEPS
    minibatches, once per seed of SIGHT_SEEDS; each copy plays the floor's own episodes,
    sampling its actions."""
    import torch

    from ..rl import PPOConfig, make_memory
    from ..rl.imitation import WARM_PLAYERS, clone, record_games
    from ..worlds.navigation import NavigationEnv, plan_in_turn

    path = Path(DATA / "floors" if out is None else out) / "navigation.json"
    if not path.exists():
        raise FileNotFoundError(f"the sight floor copies the navigation floor: run "
                                f"`python -m gcmlite.experiments.floors navigation` first (no {path})")
    floor = json.loads(path.read_text())["places"]
    n = episodes or EPISODES["navigation"]
    seeds, games, steps = SIGHT_SEEDS, SIGHT_GAMES, SIGHT_STEPS
    world = NavigationEnv(**PLACES_WORLD)

    reactive = WARM_PLAYERS["reactive"]  # the player as a warm start records it: it reads the world
    player_seeds = itertools.count()
    obs, actions, _ = record_games(world, lambda: reactive(world, next(player_seeds), **floor["reactive"]), games,
                                   seed=7_000)
    copies = {}
    for s in seeds:
        torch.manual_seed(s)  # the copy's initial weights: the seed's, whatever ran before
        mlp = make_memory(PPOConfig(memory="mlp", hidden_size=64), obs.shape[-1])  # sees what the agents see
        copy = clone(mlp, obs, actions, num_actions=3, steps=steps, seed=s)
        pick, returns = torch.Generator().manual_seed(s), []
        for g in range(n):
            o, _ = world.reset(seed=SEED + g, options=plan_in_turn(world, g))
            total, done = 0.0, False
            while not done:
                with torch.no_grad():
                    logits = copy(torch.as_tensor(o)[None, None])[0][0, 0]
                a = int(torch.multinomial(torch.softmax(logits, -1), 1, generator=pick))
                o, r, terminated, truncated, _ = world.step(a)
                total, done = total + r, terminated or truncated
            returns.append(total)
        copies[str(s)] = _summary(returns, player=f"the copy of clone seed {s}")
    pooled = [r for c in copies.values() for r in c["returns"]]
    memoryless = floor["players"]["memoryless"]
    return {"world": "places", "reactive": floor["reactive"], "games": games, "steps": steps, "players": {
        "memoryless": _summary(memoryless["returns"][:n], player=memoryless["player"]),
        "copy": _summary(pooled, player="MLP(64) cloned from the memoryless player, on the agents' observations, "
                                        f"{len(seeds)} clone seeds pooled")}, "copies": copies}


FLOORS = {"cartpole": cartpole_floors, "concentration": concentration_floors, "navigation": navigation_floors,
          "sight": sight_floors}


def load_floors(experiment: str, data=None) -> dict:
    """``data``/floors/<experiment>.json (default data/), written by ``python -m gcmlite.experiments.floors``."""
    path = Path(DATA if data is None else data) / "floors" / f"{experiment}.json"
    if not path.exists():
        raise FileNotFoundError(f"no floors at {path}; run `python -m gcmlite.experiments.floors {experiment}`")
    return json.loads(path.read_text())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Score each experiment's floor and ceiling players.")
    parser.add_argument("experiments", nargs="*", help=f"any of {', '.join(FLOORS)} (default: every one)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per player (default: EPISODES)")
    parser.add_argument("--out", default=str(DATA / "floors"), help="the folder of the floors files (the sight "
                        "floor reads the navigation file there)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.experiments) - set(FLOORS))
    if unknown:
        parser.error(f"unknown experiments {unknown}; choose from {list(FLOORS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    revision = git_revision()  # before the first file is written, which may be a tracked one
    for name in args.experiments or FLOORS:
        result = {"experiment": name, "seed": SEED, "git": revision, "cpu": cpu_name(),
                  **FLOORS[name](args.episodes, out=out)}
        (out / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
        print(f"{name}: {out / (name + '.json')}")
        for world, r in ([(name, result)] if "players" in result else
                         [(w, r) for w, r in result.items() if isinstance(r, dict) and "players" in r]):
            line = "  ".join(f"{k} {v['mean']:.3f}" for k, v in r["players"].items())
            print(f"  {world}: {line}")


if __name__ == "__main__":
    main()
