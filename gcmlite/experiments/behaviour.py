"""What the trained agents do with their steps, and what their memory is worth to them.

A return in the places world is 0.01 for every step that reaches new ground, less
``REVISIT_COST`` for every forward step that reaches nothing new (onto ground already paid for,
or into a wall). Two agents with the same return can walk very differently, so this module
plays each trained agent of a folder, and the floor's own player, on the same episodes and
counts what each step did: "new" (steps that were paid), "wasted" (forward steps that were
not), "bumps" (into a wall) and "turns". Each agent is played twice: with its memory, and with
its memory emptied before every step (``forget``), which shows what the memory is used for.

    python -m gcmlite.experiments.behaviour --workers 2   # writes data/behaviour/places.json

The concentration agents are played the same two ways, on the same games, and only their
return is kept: what an agent loses when its memory is emptied is what its memory earned.

    python -m gcmlite.experiments.behaviour concentration   # data/behaviour/concentration.json

Counting is slow (about a minute and a half of CPU per places agent, ten seconds or so per
concentration agent), so agents whose weights have not changed since the last count keep their
counts; ``--rerun`` counts every agent again.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..provenance import DATA, cpu_name, git_revision
from .floors import EPISODES as EPISODES_FLOORS
from .floors import SEED
from .sweeps import PLACES_REACTIVE, PLACES_WORLD

__all__ = ["COUNTS", "tally", "count_steps", "agent_behaviour", "places_behaviour", "weights_digest", "FOLDERS",
           "EPISODES", "game_returns", "concentration_behaviour", "CONCENTRATION_FOLDERS", "GAMES"]

COUNTS = ("return", "new", "wasted", "bumps", "turns")
#: Episodes per agent and per way of playing: the floors' own episodes (env seeds SEED, SEED + 1,
#: ..., every plan in turn). Fewer leave too much noise: a mean return over 20 episodes moves by
#: about 0.1 from one set of 20 to the next.
EPISODES = EPISODES_FLOORS["navigation"]
#: The folders of places agents that are played: the book's PPO defaults at 500k steps, the
#: paper's navigation batch at 500k and at 2M steps (the book-scale sweep, |z| = 32), and the
#: same at 2M with PPOConfig.reward_aux (Chapter 9).
FOLDERS = ("places_harness/defaults", "places_harness/batch", "places/z32", "places_harness/batch_2m_aux")
#: The concentration agents that are played: today's book-scale runs at every number of cards
#: (Chapter 8), and those of its budget probe.
CONCENTRATION_FOLDERS = ("concentration/n8", "concentration/n10", "concentration/n12",
                         "concentration_harness/budget_2m_n8", "concentration_harness/budget_2m_n10")
#: Games per concentration agent and per way of playing (game g seeds the table and the agent
#: with SEED + g). The mean return over 100 games has a standard error of about 0.03.
GAMES = 100


def tally(actions, rewards, collided) -> dict[str, float]:
    """COUNTS of one episode from its actions, rewards and whether each step bumped."""
    from ..worlds.navigation import FORWARD

    actions, paid = np.asarray(actions), np.asarray(rewards) > 0
    forward = actions == FORWARD
    return {"return": float(np.sum(rewards)), "new": float(paid.sum()), "wasted": float((forward & ~paid).sum()),
            "bumps": float(np.sum(collided)), "turns": float((~forward).sum())}


def _mean(episodes: list[dict]) -> dict[str, float]:
    return {k: float(np.mean([e[k] for e in episodes])) for k in COUNTS}


def count_steps(env, act, reset, episodes: int = EPISODES, seed: int = SEED) -> dict[str, float]:
    """Play ``episodes`` episodes (env seeds seed, seed + 1, ..., every plan in turn, as the
    floors do): ``reset(episode_seed)`` before each, then ``act(obs) -> action`` every step.
    Returns the mean of each of COUNTS per episode."""
    from ..worlds.navigation import plan_in_turn

    out = []
    for g in range(episodes):
        obs, _ = env.reset(seed=seed + g, options=plan_in_turn(env, g))
        reset(seed + g)
        actions, rewards, collided, done = [], [], [], False
        while not done:
            actions.append(int(act(obs)))
            obs, reward, terminated, truncated, info = env.step(actions[-1])
            rewards.append(float(reward))
            collided.append(bool(info["collided"]))
            done = terminated or truncated
        out.append(tally(actions, rewards, collided))
    return _mean(out)


def agent_behaviour(agent, env, forget: bool = False, episodes: int = EPISODES, seed: int = SEED) -> dict:
    """:func:`count_steps` for a trained agent, each episode played by
    :func:`gcmlite.rl.play_episode` (actions sampled as in training, the episode's seed seeding
    the environment, the sampling and GCM's noise). ``forget``: its memory is emptied before
    every step."""
    from ..rl import play_episode
    from ..worlds.navigation import plan_in_turn

    out = []
    for g in range(episodes):
        ep = play_episode(agent, env, seed=seed + g, forget=forget, options=plan_in_turn(env, g))
        out.append(tally(ep["actions"], ep["rewards"], [info["collided"] for info in ep["infos"][1:]]))
    return _mean(out)


def _agent_counts(path: str, episodes: int) -> dict:
    """The counts of one saved agent, with and without its memory (a worker's task)."""
    import torch

    from ..rl import load_agent
    from ..worlds.navigation import NavigationEnv

    torch.set_num_threads(1)
    agent, _ = load_agent(path)
    env = NavigationEnv(**PLACES_WORLD)
    return {"memory": agent_behaviour(agent, env, False, episodes),
            "forget": agent_behaviour(agent, env, True, episodes)}


def weights_digest(path) -> str:
    """The SHA-256 of a run's weights (the ``.pt`` beside its JSON): what its counts are of."""
    import hashlib

    return hashlib.sha256(Path(path).with_suffix(".pt").read_bytes()).hexdigest()


def _count_agents(data: Path, folders, task, args: tuple, workers: int, known: dict | None) -> dict:
    """``task(path, *args)`` for every run in ``folders`` under ``data`` whose counts ``known`` does not
    hold for its current weights, in ``workers`` processes; each entry records the digest of
    the weights it was counted from (``weights``)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1; got {workers}")
    paths = {f"{folder}/{path.stem}": str(path) for folder in folders
             for path in sorted((data / folder).glob("*.json"))}
    digests = {key: weights_digest(path) for key, path in paths.items()}
    known = known or {}
    kept = {key: known[key] for key in paths if known.get(key, {}).get("weights") == digests[key]}
    todo = {key: path for key, path in paths.items() if key not in kept}
    if workers == 1:
        counted = {key: task(path, *args) for key, path in todo.items()}
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            done = {key: pool.submit(task, path, *args) for key, path in todo.items()}
            counted = {key: f.result() for key, f in done.items()}
    return {key: kept[key] if key in kept else {**counted[key], "weights": digests[key]} for key in paths}


def places_behaviour(data=None, episodes: int = EPISODES, folders=FOLDERS, workers: int = 1,
                     known: dict | None = None) -> dict:
    """The floor's reactive player and every agent found in ``folders`` under ``data`` (default
    data/), with and without memory, on the same episodes of the places world; ``workers``
    processes count agents side by side (every episode is seeded, so the counts are the same).
    Each agent's counts record the digest of the weights they were counted from (``weights``);
    ``known``: counts from an earlier call on the same episodes, kept for every agent whose
    weights have that digest still, so that only new or retrained agents are played."""
    import torch

    from ..rl.imitation import WARM_PLAYERS
    from ..worlds.navigation import NavigationEnv

    torch.set_num_threads(1)
    data = Path(DATA if data is None else data)
    agents = _count_agents(data, folders, _agent_counts, (episodes,), workers, known)
    env = NavigationEnv(**PLACES_WORLD)
    player = {}

    def reset(s):  # the reactive player as a warm start records it: it reads the world
        player["p"] = WARM_PLAYERS["reactive"](env, s, **PLACES_REACTIVE)

    players = {"reactive": count_steps(env, lambda obs: player["p"].act(obs), reset, episodes)}
    return {"players": players, "agents": agents}


def game_returns(agent, env, forget: bool = False, games: int = GAMES, seed: int = SEED) -> float:
    """A trained agent's mean return over ``games`` games of ``env``, game g played by
    :func:`gcmlite.rl.play_episode` with seed ``seed + g`` (the table's deal, the sampling and
    GCM's noise); ``forget``: its memory emptied before every step."""
    from ..rl import play_episode

    return float(np.mean([np.sum(play_episode(agent, env, seed=seed + g, forget=forget)["rewards"])
                          for g in range(games)]))


def _game_counts(path: str, games: int) -> dict:
    """One saved concentration agent's mean return with and without its memory (a worker's task)."""
    import torch

    from ..rl import load_agent
    from ..worlds.concentration import Concentration

    torch.set_num_threads(1)
    agent, result = load_agent(path)
    table = Concentration(**result["config"]["env_kwargs"])
    return {way: {"return": game_returns(agent, table, forget, games)}
            for way, forget in (("memory", False), ("forget", True))}


def concentration_behaviour(data=None, games: int = GAMES, folders=CONCENTRATION_FOLDERS, workers: int = 1,
                            known: dict | None = None) -> dict:
    """Every concentration agent found in ``folders`` under ``data`` (default data/), its mean
    return on the same games with its memory and with it emptied before every step; ``workers``
    and ``known`` as for :func:`places_behaviour`."""
    data = Path(DATA if data is None else data)
    return {"agents": _count_agents(data, folders, _game_counts, (games,), workers, known)}


#: What the command counts in each world: the counting function, the name and default of its
#: number of episodes, and what a count holds.
WORLDS = {"places": (places_behaviour, "episodes", EPISODES,
                     "per episode: return; new = steps paid; wasted = forward steps not paid; bumps; turns"),
          "concentration": (concentration_behaviour, "games", GAMES, "per game: return")}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Count what the trained agents do with their steps, with their "
                                                 "memory and with it emptied before every step.")
    parser.add_argument("world", nargs="?", default="places", choices=list(WORLDS),
                        help="whose agents: the places world's (default) or the concentration game's")
    parser.add_argument("--episodes", type=int, default=None,
                        help=f"episodes (games) per agent and way of playing (default: places {EPISODES}, "
                             f"concentration {GAMES})")
    parser.add_argument("--out", default=None, help="the results file (default: data/behaviour/<world>.json)")
    parser.add_argument("--workers", type=int, default=1, help="processes counting agents side by side")
    parser.add_argument("--rerun", action="store_true",
                        help="count every agent again (else the counts in --out of agents whose weights are "
                             "unchanged are kept)")
    args = parser.parse_args(argv)
    count, per_agent, default, counts = WORLDS[args.world]
    episodes = default if args.episodes is None else args.episodes
    revision = git_revision()
    out = Path(args.out or DATA / "behaviour" / f"{args.world}.json")
    known = None
    if out.exists() and not args.rerun:
        before = json.loads(out.read_text())
        if (before.get("episodes"), before.get("seed")) == (episodes, SEED):
            known = before["agents"]
    result = {"world": args.world, "episodes": episodes, "seed": SEED, "git": revision, "cpu": cpu_name(),
              "counts": counts + "; each agent's weights: the SHA-256 of the weights counted",
              **count(**{per_agent: episodes}, workers=args.workers, known=known)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}: {len(result['agents'])} agents")


if __name__ == "__main__":
    main()
