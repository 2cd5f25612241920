"""The paper's experiments at three scales, and the summaries the chapters plot.

    GCMLITE_SCALE=book python -m gcmlite.experiments cartpole       # writes data/cartpole/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments cartpole_value # data/cartpole_value/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments cartpole_stability  # data/cartpole_stability/<variant>/
    GCMLITE_SCALE=book python -m gcmlite.experiments concentration  # data/concentration/n*/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments navigation     # data/navigation/z*/*.json
    GCMLITE_SCALE=book python -m gcmlite.experiments places         # data/places/z*/*.json
    python -m gcmlite.experiments.floors                            # data/floors/<experiment>.json
    python -m gcmlite.experiments.claims                            # data/claims/<experiment>.json

Scales (``GCMLITE_SCALE``, default ``quick``):

- quick: what CI and the notebooks run; minutes on 2 CPU cores, still enough to show memory
  mattering;
- book: the runs whose results ship in data/ and are plotted in the chapters (3 seeds);
- paper: the paper's budgets and its appendix's training settings (PAPER_PPO), for someone
  with more machines.

Every run writes one JSON file with its config, the git revision and per-iteration metrics
(see :func:`gcmlite.rl.train`).

Modules: ``sweeps`` (each experiment's runs at each scale, and the paper's settings),
``runner`` (running a sweep, resumably, and its command line), ``summaries`` (what the
chapters read from the results files), ``floors`` (each task's floor and ceiling players),
``claims`` (the paper's claims, checked against the results files).
"""
from ..provenance import DATA
from .runner import load_runs, main, run_all, run_path
from .summaries import FINAL_ITERATIONS, confidence_band, curve, final_return, stability, steps_to_reach
from .sweeps import (AHEAD_RADIUS, CARTPOLE, CARTPOLE_HARNESS, CARTPOLE_STABILITY, CARTPOLE_VALUE, CONCENTRATION,
                     CONCENTRATION_HARNESS, CONCENTRATION_HARNESS_VARIANTS,
                     CONCENTRATION_MODELS, EXPERIMENTS, FULL_CARTPOLE, HARNESS_VARIANTS, NAV_RADIUS, NAVIGATION,
                     NAVIGATION_MODELS, PAPER_PPO, PAPER_VF_COEF, PLACES, PLACES_HARNESS, PLACES_HARNESS_VARIANTS,
                     PLACES_MODELS, PLACES_SWEEP, PLACES_WORLD, REPLAY,
                     REVISIT_COST, RLLIB_DEFAULTS, SCALES, STABILITY_RUNS,
                     STABILITY_VARIANTS, base_config, cartpole_harness_runs, cartpole_runs, cartpole_stability_runs,
                     cartpole_value_runs, concentration_harness_runs, concentration_runs, label, navigation_runs,
                     places_harness_runs, places_runs, scale)

__all__ = ["scale", "base_config", "PAPER_PPO", "RLLIB_DEFAULTS", "CARTPOLE", "cartpole_runs",
           "HARNESS_VARIANTS", "CARTPOLE_HARNESS", "cartpole_harness_runs", "FULL_CARTPOLE", "REPLAY",
           "STABILITY_VARIANTS", "STABILITY_RUNS", "CARTPOLE_STABILITY", "cartpole_stability_runs",
           "CARTPOLE_VALUE", "cartpole_value_runs", "PAPER_VF_COEF", "SCALES", "EXPERIMENTS",
           "CONCENTRATION", "CONCENTRATION_MODELS", "concentration_runs", "CONCENTRATION_HARNESS",
           "CONCENTRATION_HARNESS_VARIANTS", "concentration_harness_runs", "NAV_RADIUS", "AHEAD_RADIUS",
           "NAVIGATION", "NAVIGATION_MODELS", "navigation_runs", "PLACES", "PLACES_MODELS", "PLACES_WORLD",
           "REVISIT_COST", "places_runs", "PLACES_HARNESS", "PLACES_HARNESS_VARIANTS", "places_harness_runs",
           "PLACES_SWEEP",
           "run_all", "run_path", "label", "main",
           "load_runs", "curve", "final_return", "FINAL_ITERATIONS", "confidence_band", "steps_to_reach",
           "stability", "DATA"]



