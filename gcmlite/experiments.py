"""The paper's experiments at three scales, and the summaries the chapters plot.

    GCMLITE_SCALE=book python -m gcmlite.experiments cartpole       # writes data/cartpole/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments cartpole_value # data/cartpole_value/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments concentration  # data/concentration/n*/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments navigation     # data/navigation/z*/*.json

Scales (``GCMLITE_SCALE``, default ``quick``):

- quick: what CI and the notebooks run; minutes on 2 CPU cores, still enough to show memory
  mattering;
- book: the runs whose results ship in data/ and are plotted in the chapters (3 seeds);
- paper: the paper's budget, for someone with more machines.

Every run writes one JSON file with its config, the git revision and per-iteration metrics
(see :func:`gcmlite.ppo.train`).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from .bench import git_revision
from .concentration import CONCENTRATION as CONCENTRATION_ID
from .navigation import NAVIGATION as NAVIGATION_ID
from .ppo import PPOConfig, train

__all__ = ["scale", "CARTPOLE", "cartpole_runs", "CARTPOLE_VALUE", "cartpole_value_runs",
           "CONCENTRATION", "CONCENTRATION_MODELS", "concentration_runs",
           "NAVIGATION", "NAVIGATION_MODELS", "navigation_runs", "run_all", "load_runs", "confidence_band",
           "steps_to_reach", "DATA"]

SCALES = ("quick", "book", "paper")
DATA = Path(__file__).resolve().parents[1] / "data"


def scale() -> str:
    """The scale named by GCMLITE_SCALE (quick if unset)."""
    name = os.environ.get("GCMLITE_SCALE", "quick")
    if name not in SCALES:
        raise ValueError(f"GCMLITE_SCALE={name!r} is not a scale; choose one of {SCALES}")
    return name


#: Stateless CartPole: which models, how many seeds and steps at each scale.
CARTPOLE = {
    "quick": {"models": ("gcm", "mlp"), "seeds": (0,), "total_steps": 100_000},
    "book": {"models": ("gcm", "mlp", "lstm", "gru", "gtrxl", "gcml", "dnc"), "seeds": (0, 1, 2),
             "total_steps": 300_000},
    "paper": {"models": ("gcm", "mlp", "lstm", "gru", "gtrxl", "dnc", "gcml"), "seeds": (0, 1, 2),
              "total_steps": 2_000_000},
}


def cartpole_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The PPO configurations of the stateless CartPole experiment at a scale."""
    s = CARTPOLE[scale_name or scale()]
    base = base or PPOConfig()
    return [replace(base, memory=m, seed=seed, total_steps=s["total_steps"], progress=False,
                    extra={"experiment": "cartpole", "scale": scale_name or scale()})
            for m in s["models"] for seed in s["seeds"]]


#: A sensitivity run of stateless CartPole: the models that missed 195 on some seed, trained
#: again with the paper's value-loss coefficient (1e-5) instead of gcmlite's 0.5.
CARTPOLE_VALUE = {
    "quick": {"models": ("gcm",), "seeds": (0,), "total_steps": 100_000},
    "book": {"models": ("gcm", "lstm", "gru"), "seeds": (0, 1, 2), "total_steps": 300_000},
    "paper": {"models": ("gcm", "lstm", "gru"), "seeds": (0, 1, 2), "total_steps": 2_000_000},
}
PAPER_VF_COEF = 1e-5


def cartpole_value_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """Stateless CartPole with the paper's value coefficient (``CARTPOLE_VALUE``)."""
    name = scale_name or scale()
    s = CARTPOLE_VALUE[name]
    base = base or PPOConfig()
    return [replace(base, memory=m, seed=seed, total_steps=s["total_steps"], vf_coef=PAPER_VF_COEF, progress=False,
                    extra={"experiment": "cartpole_value", "scale": name})
            for m in s["models"] for seed in s["seeds"]]


#: The concentration game's models: GCM with the paper's prior (temporal and identity), GCM
#: with the temporal prior alone, and the other memory models, all at |z| = 32.
CONCENTRATION_MODELS = {
    "gcm_identity": {"memory": "gcm", "gcm_prior": "temporal+identity"},
    "gcm_temporal": {"memory": "gcm", "gcm_prior": "temporal"},
    # The identity prior's neighbourhoods grow with every sighting of a value; mean aggregation
    # keeps the layer's input bounded where the paper's sum does not (Chapter 8).
    "gcm_identity_mean": {"memory": "gcm", "gcm_prior": "temporal+identity", "gcm_aggregation": "mean"},
    **{m: {"memory": m} for m in ("mlp", "lstm", "gru", "gtrxl", "gcml", "dnc")},
}

#: The concentration game: numbers of cards, models, seeds and steps at each scale.
CONCENTRATION = {
    "quick": {"cards": (8,), "models": ("gcm_identity", "gcm_temporal"), "seeds": (0,), "total_steps": 200_000},
    "book": {"cards": (8, 10, 12), "models": ("gcm_identity", "gcm_temporal", "mlp", "lstm", "gtrxl", "gcml",
                                             "gcm_identity_mean"),
             "seeds": (0, 1, 2), "total_steps": 1_000_000},
    "paper": {"cards": (8, 10, 12), "models": tuple(CONCENTRATION_MODELS), "seeds": (0, 1, 2),
              "total_steps": 10_000_000},
}


def concentration_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The PPO configurations of the concentration experiment at a scale (one folder per n)."""
    name = scale_name or scale()
    s = CONCENTRATION[name]
    base = base or PPOConfig(env_id=CONCENTRATION_ID)
    return [replace(base, **CONCENTRATION_MODELS[m], seed=seed, total_steps=s["total_steps"], progress=False,
                    env_kwargs={"num_cards": n},
                    extra={"experiment": "concentration", "scale": name, "label": m, "subdir": f"n{n}"})
            for n in s["cards"] for m in s["models"] for seed in s["seeds"]]


#: Navigation: the paper's prior ablation (GCM with each prior, and the FlatLocal and FlatGlobal
#: variants: one graph layer, spatial radius r or 2r), then GCM against the other models.
#: GCM aggregates by mean here, as in the paper.
#: The spatial prior's c, in metres. The paper's text does not give it; the configuration of its
#: published experiment code (smorad/graph-conv-memory-paper, src/cfg/spatial_sweep.py) uses
#: 0.25 m, one forward step. Chapter 9 shows why it matters: with c = 1 m most of a vertex's
#: neighbours lie farther than the reward's 0.2 m, and GCM tells a revisited place from a new
#: one much less well.
NAV_RADIUS = 0.25
NAVIGATION_MODELS = {
    "gcm_empty": {"memory": "gcm", "gcm_prior": "empty"},
    "gcm_dense": {"memory": "gcm", "gcm_prior": "dense"},
    "gcm_temporal": {"memory": "gcm", "gcm_prior": "temporal"},
    "gcm_spatial": {"memory": "gcm", "gcm_prior": "spatial"},
    "gcm_spatial_1m": {"memory": "gcm", "gcm_prior": "spatial", "spatial_radius": 1.0},  # c = 1 m instead
    "gcm_learned": {"memory": "gcm", "gcm_prior": "learned"},
    "gcm_flatlocal": {"memory": "gcm", "gcm_prior": "spatial", "gcm_graph_layers": 1},
    "gcm_flatglobal": {"memory": "gcm", "gcm_prior": "spatial", "gcm_graph_layers": 1,
                       "spatial_radius": 2 * NAV_RADIUS},
    **{m: {"memory": m} for m in ("mlp", "lstm", "gru", "gtrxl", "dnc")},
}
NAVIGATION = {
    "quick": {"sizes": (16,), "models": ("gcm_spatial", "gcm_empty"), "seeds": (0,), "total_steps": 100_000},
    "book": {"sizes": (8, 16, 32), "models": ("gcm_empty", "gcm_dense", "gcm_temporal", "gcm_spatial", "gcm_learned",
                                             "gcm_flatlocal", "gcm_flatglobal", "mlp", "lstm", "gtrxl",
                                             "gcm_spatial_1m"),
             "seeds": (0, 1, 2), "total_steps": 500_000},
    "paper": {"sizes": (8, 16, 32), "models": tuple(NAVIGATION_MODELS), "seeds": (0, 1, 2), "total_steps": 10_000_000},
}


def navigation_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The PPO configurations of the navigation experiment at a scale (one folder per |z|)."""
    name = scale_name or scale()
    s = NAVIGATION[name]
    base = base or PPOConfig(env_id=NAVIGATION_ID, gcm_aggregation="mean", spatial_radius=NAV_RADIUS)
    return [replace(base, **NAVIGATION_MODELS[m], hidden_size=z, seed=seed, total_steps=s["total_steps"],
                    progress=False, extra={"experiment": "navigation", "scale": name, "label": m, "subdir": f"z{z}"})
            for z in s["sizes"] for m in s["models"] for seed in s["seeds"]]


EXPERIMENTS = {"cartpole": cartpole_runs, "cartpole_value": cartpole_value_runs, "concentration": concentration_runs,
               "navigation": navigation_runs}


def label(config: PPOConfig) -> str:
    """The name a run is plotted under: its variant (e.g. "gcm_identity") or its memory model."""
    return config.extra.get("label", config.memory)


def run_path(config: PPOConfig, folder: Path) -> Path:
    return folder / config.extra.get("subdir", "") / f"{label(config)}_seed{config.seed}.json"


def _run(args):
    config, path, revision = args
    result = train(config, out=path, revision=revision)
    return str(path), result["metrics"][-1]["seconds"]


def run_all(configs: list[PPOConfig], folder: str | Path, workers: int = 2, skip_existing: bool = True) -> list[Path]:
    """Run configurations in ``workers`` processes (one torch thread each); one JSON per run."""
    folder = Path(folder)
    # The revision of the code the workers load now, read once: later commits do not change it.
    revision = git_revision()
    todo = [(c, run_path(c, folder), revision) for c in configs if not (skip_existing and run_path(c, folder).exists())]
    from tqdm.auto import tqdm

    with ProcessPoolExecutor(max_workers=workers) as pool, tqdm(total=len(todo), unit="run") as bar:
        for path, seconds in pool.map(_run, todo):
            bar.write(f"wrote {path} ({seconds:.0f} s)")
            bar.update(1)
    return [run_path(c, folder) for c in configs]


def load_runs(folder: str | Path) -> dict[str, list[dict]]:
    """{label: [result, ...]} for every run file in a folder, seeds in order."""
    runs: dict[str, list[dict]] = {}
    for path in sorted(Path(folder).glob("*.json")):
        result = json.loads(path.read_text())
        name = result["config"]["extra"].get("label", result["config"]["memory"])
        runs.setdefault(name, []).append(result)
    for results in runs.values():
        results.sort(key=lambda r: r["config"]["seed"])
    return runs


def curve(result: dict, key: str = "return_100") -> tuple[np.ndarray, np.ndarray]:
    """(env steps, metric) of one run, NaN where the metric is not defined yet."""
    m = result["metrics"]
    steps = np.array([row["env_steps"] for row in m], dtype=float)
    values = np.array([np.nan if row[key] is None else row[key] for row in m], dtype=float)
    return steps, values


# Two-sided 90% Student t quantiles t_{0.95, dof} for small samples (dof = seeds - 1).
T_95 = {1: 6.314, 2: 2.920, 3: 2.353, 4: 2.132, 5: 2.015, 6: 1.943, 7: 1.895, 8: 1.860, 9: 1.833}


def confidence_band(results: list[dict], key: str = "return_100"):
    """Mean over seeds and its 90% confidence interval (Student t), per iteration.

    Returns (steps, mean, low, high); with one seed the band is the curve itself."""
    curves = [curve(r, key) for r in results]
    n = min(len(s) for s, _ in curves)
    steps = curves[0][0][:n]
    values = np.stack([v[:n] for _, v in curves])  # (seeds, iterations)
    with warnings.catch_warnings():  # iterations before any episode ended are NaN for every seed
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=0)
        if len(results) < 2:
            return steps, mean, mean, mean
        half = T_95[len(results) - 1] * np.nanstd(values, axis=0, ddof=1) / math.sqrt(len(results))
    return steps, mean, mean - half, mean + half


def steps_to_reach(result: dict, threshold: float = 195.0, key: str = "return_100") -> float:
    """Environment steps until the metric first reaches the threshold (inf if never)."""
    steps, values = curve(result, key)
    hit = np.nonzero(values >= threshold)[0]
    return float(steps[hit[0]]) if len(hit) else math.inf


def main(argv=None):
    parser = argparse.ArgumentParser(description="Run an experiment of the book at GCMLITE_SCALE.")
    parser.add_argument("experiment", choices=sorted(EXPERIMENTS))
    parser.add_argument("--workers", type=int, default=2, help="parallel runs (one thread each)")
    parser.add_argument("--out", default=None, help="folder for the run files (default data/<experiment>)")
    parser.add_argument("--rerun", action="store_true", help="run again even where a file exists")
    parser.add_argument("--only", default=None, help="comma-separated labels to run (e.g. gcm_spatial,mlp)")
    parser.add_argument("--folders", default=None, help="comma-separated folders to run (e.g. n8 or z16,z32)")
    parser.add_argument("--seeds", default=None, help="comma-separated seeds to run, of the scale's seeds")
    args = parser.parse_args(argv)
    folder = Path(args.out) if args.out else DATA / args.experiment
    configs = EXPERIMENTS[args.experiment]()
    if args.only:
        configs = [c for c in configs if label(c) in args.only.split(",")]
    if args.folders:
        configs = [c for c in configs if c.extra.get("subdir") in args.folders.split(",")]
    if args.seeds:
        configs = [c for c in configs if str(c.seed) in args.seeds.split(",")]
    print(f"{args.experiment} at scale {scale()}: {len(configs)} runs into {folder}")
    run_all(configs, folder, args.workers, skip_existing=not args.rerun)


if __name__ == "__main__":
    main()
