"""Each experiment's runs at each scale, as lists of PPOConfigs; the paper's settings."""
from __future__ import annotations

import math
import os
from dataclasses import replace

from ..rl import LEGACY, PPOConfig
from ..worlds import CONCENTRATION as CONCENTRATION_ID
from ..worlds import NAVIGATION as NAVIGATION_ID


SCALES = ("quick", "book", "paper")




def scale() -> str:
    """The scale named by GCMLITE_SCALE (quick if unset)."""
    name = os.environ.get("GCMLITE_SCALE", "quick")
    if name not in SCALES:
        raise ValueError(f"GCMLITE_SCALE={name!r} is not a scale; choose one of {SCALES}")
    return name


#: RLlib's defaults where the paper's table is silent, as PPOConfig fields: no observation or
#: reward normalisation, torch's initialisation, a constant step size, an unbounded adaptive
#: KL coefficient and no gradient clipping.
RLLIB_DEFAULTS = {"obs_norm": False, "reward_norm": False, "ortho_init": False, "anneal_lr": False,
                  "kl_coef_bounds": (0.0, math.inf), "max_grad_norm": math.inf}

#: The paper's training settings (its appendix, "Experiment Hyperparameters"), value for value,
#: as PPOConfig fields: what GCMLITE_SCALE=paper trains with. Where our PPO cannot take a value
#: as it is, the comment says what stands in for it.
PAPER_PPO = {
    "cartpole": {**RLLIB_DEFAULTS, "gamma": 0.99, "vf_coef": 1e-5, "ent_coef": 0.0, "vf_clip": 10.0,
                 "kl_target": 0.01, "kl_coef": 0.2, "clip_coef": 0.3, "learning_rate": 5e-5, "update_epochs": 30,
                 "gae_lambda": 1.0,
                 # batch 4000 = 200 environments x 20 steps, 20 being the truncation (max_seq_len) of
                 # the paper's released CartPole configuration; minibatch 128 steps -> 25 minibatches
                 # of 8 whole environments (160 steps), since minibatches here are environments
                 "num_envs": 200, "num_steps": 20, "num_minibatches": 25, "replay": "segment"},
    "concentration": {**RLLIB_DEFAULTS, "gamma": 0.99, "vf_coef": 1.0, "ent_coef": 0.0, "vf_clip": 10.0,
                      "kl_target": 0.01, "kl_coef": 0.2, "clip_coef": 0.3, "learning_rate": 3e-4,
                      "update_epochs": 30, "gae_lambda": 1.0,
                      # batch 4000 = 40 environments x 100 steps in one minibatch; whole episodes
                      "num_envs": 40, "num_steps": 100, "num_minibatches": 1, "replay": "episode"},
    # The paper trained navigation with IMPALA. Here PPO stands in for it: V-trace's off-policy
    # correction becomes PPO's clipped ratio (RLlib's 0.3, no KL penalty), and one SGD pass with
    # a 1:1 experience replay ratio becomes two epochs over each batch.
    "navigation": {**RLLIB_DEFAULTS, "gamma": 0.99, "vf_coef": 0.5, "ent_coef": 0.001, "max_grad_norm": 40.0,
                   "learning_rate": 0.005, "update_epochs": 2, "gae_lambda": 1.0, "clip_coef": 0.3, "kl_coef": 0.0,
                   # batch 1024 = 8 environments x 128 steps in one minibatch; whole episodes
                   "num_envs": 8, "num_steps": 128, "num_minibatches": 1, "replay": "episode"},
}

#: What the paper's released configurations backpropagate through, where they differ from
#: PPOConfig's default (truncated segments, as its CartPole configuration does): whole episodes
#: in concentration and navigation. Used at every scale.
REPLAY = {"concentration": "episode", "navigation": "episode"}


def label(config: PPOConfig | dict) -> str:
    """The name a run is plotted under: its variant (e.g. "gcm_identity") or its memory model.
    ``config``: a PPOConfig, or the config a results file stores (a dict)."""
    extra, memory = (config["extra"], config["memory"]) if isinstance(config, dict) else (config.extra, config.memory)
    return extra.get("label", memory)


def base_config(experiment: str, scale_name: str, **fields) -> PPOConfig:
    """The PPOConfig every run of an experiment starts from at a scale: gcmlite's defaults (and
    the paper's kind of replay) at quick and book scale, the paper's settings at paper scale."""
    replay = {"replay": REPLAY[experiment]} if experiment in REPLAY else {}
    paper = PAPER_PPO[experiment] if scale_name == "paper" else {}
    return replace(PPOConfig(**fields), **{**replay, **paper})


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
    base = base or base_config("cartpole", scale_name or scale())
    return [replace(base, memory=m, seed=seed, total_steps=s["total_steps"], progress=False,
                    extra={"experiment": "cartpole", "scale": scale_name or scale()})
            for m in s["models"] for seed in s["seeds"]]


#: What the harness does to the ranking: stateless CartPole trained by variants of the PPO
#: harness, from the one the first book-scale runs used ("legacy": raw observations and
#: rewards, torch's initialisation, constant step size, unbounded KL coefficient) to today's
#: defaults, and the defaults with whole-episode replay. Each variant names the PPOConfig
#: fields it sets; "defaults" sets none. One folder per variant (data/cartpole_harness/<variant>).
HARNESS_VARIANTS = {
    "legacy": dict(LEGACY),
    "normalised": {**LEGACY, "obs_norm": True, "reward_norm": True},
    "defaults": {},
    "episode": {"replay": "episode"},
}
CARTPOLE_HARNESS = {
    "quick": {"variants": ("legacy", "defaults"), "models": ("gcm",), "seeds": (0,), "total_steps": 50_000},
    "book": {"variants": tuple(HARNESS_VARIANTS), "models": ("gcm", "lstm", "gru"), "seeds": (0, 1, 2),
             "total_steps": 300_000},
    "paper": {"variants": tuple(HARNESS_VARIANTS), "models": ("gcm", "lstm", "gru"), "seeds": (0, 1, 2),
              "total_steps": 2_000_000},
}


def cartpole_harness_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """Stateless CartPole under each variant of the harness (``HARNESS_VARIANTS``)."""
    name = scale_name or scale()
    s = CARTPOLE_HARNESS[name]
    base = base or PPOConfig()
    return [replace(base, **HARNESS_VARIANTS[v], memory=m, seed=seed, total_steps=s["total_steps"], progress=False,
                    extra={"experiment": "cartpole_harness", "scale": name, "label": m, "subdir": v})
            for v in s["variants"] for m in s["models"] for seed in s["seeds"]]


#: What holds a solved stateless CartPole? After first reaching 195, book-scale runs fall back
#: below 190 for a share of their iterations (Chapter 7). Candidate changes to the harness, each
#: tried on the runs that fell furthest (``STABILITY_RUNS``), and the harness's own ceiling: an
#: MLP that sees CartPole's full state (gymnasium's CartPole-v0, 200 steps), trained alike.
#: Every variant names the PPOConfig fields it sets (kl_stop=None: the defaults the runs of
#: data/cartpole were made with). One folder per variant (data/cartpole_stability/<variant>).
FULL_CARTPOLE = "CartPole-v0"
STABILITY_VARIANTS = {
    "ceiling": {"kl_stop": None},
    "defaults": {"kl_stop": None},  # the same runs again, under this revision's code: the baseline
    "lr5e-4": {"kl_stop": None, "learning_rate": 5e-4},
    "kl_stop": {"kl_stop": 1.5},
    "kl_stop_episode": {"kl_stop": 1.5, "replay": "episode"},
    "clip0.2": {"kl_stop": None, "clip_coef": 0.2},  # CleanRL's and SB3's clip
    "batch512": {"kl_stop": None, "num_envs": 16, "update_epochs": 10},  # 2x the data, 1/4 the reuse
}
#: (label, seed) of the runs each variant retrains; "mlp_full" is the MLP on the full state.
STABILITY_RUNS = {"ceiling": (("mlp_full", 0), ("mlp_full", 1), ("mlp_full", 2)),
                  "defaults": (("gcm", 5), ("lstm", 1), ("gru", 0)),
                  **{v: (("gcm", 5), ("lstm", 1), ("gru", 0), ("mlp_full", 1))
                     for v in ("lr5e-4", "kl_stop", "kl_stop_episode", "clip0.2", "batch512")}}
CARTPOLE_STABILITY = {"quick": {"variants": ("kl_stop",), "runs": (("gcm", 5),), "total_steps": 20_000},
                      "book": {"variants": tuple(STABILITY_VARIANTS), "total_steps": 300_000},
                      "paper": {"variants": tuple(STABILITY_VARIANTS), "total_steps": 2_000_000}}


def cartpole_stability_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The stability probes of stateless CartPole (``STABILITY_VARIANTS``)."""
    name = scale_name or scale()
    s = CARTPOLE_STABILITY[name]
    base = base or base_config("cartpole", name)
    configs = []
    for v in s["variants"]:
        for run_label, seed in s.get("runs", STABILITY_RUNS[v]):
            memory, env = ("mlp", FULL_CARTPOLE) if run_label == "mlp_full" else (run_label, base.env_id)
            configs.append(replace(base, **STABILITY_VARIANTS[v], memory=memory, env_id=env, seed=seed,
                                   total_steps=s["total_steps"], progress=False,
                                   extra={"experiment": "cartpole_stability", "scale": name, "label": run_label,
                                          "subdir": v}))
    return configs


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
    "quick": {"cards": (8,), "models": ("gcm_identity", "gcm_temporal"), "seeds": (0,), "total_steps": 60_000},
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
    base = base or base_config("concentration", name, env_id=CONCENTRATION_ID)
    return [replace(base, **CONCENTRATION_MODELS[m], seed=seed, total_steps=s["total_steps"], progress=False,
                    env_kwargs={"num_cards": n},
                    extra={"experiment": "concentration", "scale": name, "label": m, "subdir": f"n{n}"})
            for n in s["cards"] for m in s["models"] for seed in s["seeds"]]


#: Does the harness decide the concentration results? The book's PPO settings were chosen on
#: CartPole; "horizon" trains with the paper's return for this game instead (gamma 0.99, GAE
#: lambda 1, its Appendix D), everything else as in the concentration sweep. Are the curves
#: that still rise at 1M steps cut short by the budget? "budget_2m" trains twice as long (the
#: step size still anneals to zero at the end), everything else as in the sweep. One folder
#: per variant and number of cards (data/concentration_harness/<variant>_n<n>); each scale
#: names the numbers of cards each variant is run at.
CONCENTRATION_HARNESS_VARIANTS = {"horizon": {"gamma": 0.99, "gae_lambda": 1.0},
                                  "budget_2m": {"total_steps": 2_000_000}}
CONCENTRATION_HARNESS = {
    "quick": {"variants": {"horizon": (8,)}, "models": ("gcm_identity_mean",), "seeds": (0,),
              "total_steps": 20_000},
    "book": {"variants": {"horizon": (8,), "budget_2m": (8, 10)},
             "models": ("gcm_identity_mean", "lstm", "gcm_identity", "mlp"), "seeds": (0, 1, 2),
             "total_steps": 1_000_000},
    "paper": {"variants": {"horizon": (8, 10, 12)}, "models": tuple(CONCENTRATION_MODELS),
              "seeds": (0, 1, 2), "total_steps": 10_000_000},
}


def concentration_harness_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The concentration game's harness probes (``CONCENTRATION_HARNESS_VARIANTS``)."""
    name = scale_name or scale()
    s = CONCENTRATION_HARNESS[name]
    base = base or base_config("concentration", name, env_id=CONCENTRATION_ID)
    return [replace(base, **CONCENTRATION_MODELS[m], **{"total_steps": s["total_steps"],
                                                        **CONCENTRATION_HARNESS_VARIANTS[v]},
                    seed=seed, progress=False, env_kwargs={"num_cards": n},
                    extra={"experiment": "concentration_harness", "scale": name, "label": m, "subdir": f"{v}_n{n}"})
            for v, cards in s["variants"].items() for n in cards for m in s["models"] for seed in s["seeds"]]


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
    "quick": {"sizes": (16,), "models": ("gcm_spatial", "gcm_empty"), "seeds": (0,), "total_steps": 10_000},
    "book": {"sizes": (8, 16, 32), "models": ("gcm_empty", "gcm_dense", "gcm_temporal", "gcm_spatial", "gcm_learned",
                                             "gcm_flatlocal", "gcm_flatglobal", "mlp", "lstm", "gtrxl",
                                             "gcm_spatial_1m"),
             "seeds": (0, 1, 2), "total_steps": 500_000},
    "paper": {"sizes": (8, 16, 32), "models": tuple(NAVIGATION_MODELS), "seeds": (0, 1, 2), "total_steps": 10_000_000},
}


def navigation_base(scale_name: str, **fields) -> PPOConfig:
    """The PPOConfig navigation runs start from: GCM aggregates by mean, spatial radius NAV_RADIUS."""
    return base_config("navigation", scale_name, env_id=NAVIGATION_ID, gcm_aggregation="mean",
                       spatial_radius=NAV_RADIUS, **fields)


def navigation_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The PPO configurations of the navigation experiment at a scale (one folder per |z|)."""
    name = scale_name or scale()
    s = NAVIGATION[name]
    base = base or navigation_base(name)
    return [replace(base, **NAVIGATION_MODELS[m], hidden_size=z, seed=seed, total_steps=s["total_steps"],
                    progress=False, extra={"experiment": "navigation", "scale": name, "label": m, "subdir": f"z{z}"})
            for z in s["sizes"] for m in s["models"] for seed in s["seeds"]]


#: "places": navigation in a world where memory pays (Chapter 9). In the paper's world an agent
#: with no memory scores more than half of what a player with perfect memory scores (data/floors/
#: navigation.json); here a forward step that finds nothing new, onto ground already paid for or
#: into a wall, costs REVISIT_COST, and the agent feels its bumps (a reactive policy avoids
#: walls without memory). Camera, VAE, actions and position are the paper's.
#: The ahead prior's radius: the reward's (navigation.AREA_RADIUS), so that a neighbour of the
#: place ahead means the step there finds nothing new. It is below the 0.25 m step, so the place
#: the agent stands on is not a neighbour; at 0.25 m it always is, and a mean over the
#: neighbours dilutes what lies ahead (Chapter 9's detectors measure both).
AHEAD_RADIUS = 0.2
REVISIT_COST = 0.015  # the smallest of floors.COST_SCAN at which no memory scores <= 40% of perfect memory
PLACES_WORLD = {"revisit_cost": REVISIT_COST, "feel_bumps": True}
PLACES_MODELS = {**NAVIGATION_MODELS,
                 "gcm_learned": {"memory": "gcm", "gcm_prior": "learned", "learned_obs": True},  # phi reads o_i, o_t
                 "gcm_learned_time": {"memory": "gcm", "gcm_prior": "learned"},  # the paper's Eq. (10)
                 # not the paper's: the spatial prior around the place a forward step would reach,
                 # which is what deciding to step asks (Chapter 9)
                 "gcm_ahead": {"memory": "gcm", "gcm_prior": "ahead", "spatial_radius": AHEAD_RADIUS}}
PLACES_CORE = ("gcm_spatial", "gcm_temporal", "gcm_learned", "mlp", "lstm")
#: The places world's harness probes, at |z| = 32 (Chapter 9): what holds the agents at the floor?
#: Trained with the book's defaults (chosen on CartPole), PPO's MLP ends below the reactive
#: player, though the agents' observations hold what that player reads (data/floors/sight.json).
#: Each variant names the PPOConfig fields it sets over those defaults; one folder per variant
#: (data/places_harness/<variant>):
#: - "defaults": nothing set, the book's PPO at 500k steps;
#: - "horizon": the paper's return for this experiment (gamma 0.99, GAE lambda 1: its navigation
#:   and concentration configurations), where the defaults were chosen on CartPole (0.98, 0.8);
#: - "warm": PPO started from a behaviour clone of the floor's own player (PLACES_REACTIVE, as the
#:   floors file chose it), so that every model begins at the floor and only memory can lift it;
#: - "warm_horizon": both;
#: - "batch": horizon's return, and 1,024 steps a batch (8 envs x 128 steps: the paper's
#:   navigation batch) used in 4 passes of 4 minibatches of 2 envs, where the defaults take 20
#:   passes over 256 steps (chosen on CartPole, whose episodes are short and rewards dense);
#: - "batch_2m_aux": "batch" for 2M steps (the places sweep's harness) with the loss of
#:   PPOConfig.reward_aux (weight PLACES_REWARD_AUX, the value loss's): the belief is asked, at
#:   every step, whether the step before paid, was free or cost. Not a harness for the
#:   comparison but a probe of it: does a memory that is taught to recognise places, rather than
#:   left to find out from the return, then pay?
#: "batch" at 2M steps, four times the book's budget, is the places sweep itself (PLACES_SWEEP).
PLACES_REACTIVE = {"clear": 1.0, "turn_prob": 0.15}  # data/floors/navigation.json["places"]["reactive"]
PLACES_WARM = {"player": "reactive", "kwargs": PLACES_REACTIVE, "games": 100, "steps": 1000}
PLACES_HORIZON = {"gamma": 0.99, "gae_lambda": 1.0}  # the paper's return for navigation
PLACES_BATCH = {**PLACES_HORIZON, "num_steps": 128, "update_epochs": 4, "num_minibatches": 4}
PLACES_REWARD_AUX = 0.5  # as much weight as the value loss (PPOConfig.vf_coef)
#: The places sweep's harness at every scale: the paper's navigation return and batch. Under
#: it the MLP walks past the reactive player, and the memories have something to rise above.
PLACES_SWEEP = PLACES_BATCH
PLACES_HARNESS_VARIANTS = {
    "defaults": {},
    "horizon": PLACES_HORIZON,
    "warm": {"warm_start": PLACES_WARM},
    "warm_horizon": {**PLACES_HORIZON, "warm_start": PLACES_WARM},
    "batch": PLACES_BATCH,
    "batch_2m_aux": {**PLACES_BATCH, "total_steps": 2_000_000, "reward_aux": PLACES_REWARD_AUX},
}
PLACES_HARNESS = {
    "quick": {"variants": ("horizon",), "models": ("mlp",), "seeds": (0,), "total_steps": 20_000},
    "book": {"variants": tuple(PLACES_HARNESS_VARIANTS),
             "models": ("mlp", "lstm", "gcm_temporal", "gcm_spatial", "gcm_ahead"),
             "seeds": (0, 1, 2), "total_steps": 500_000},
    "paper": {"variants": tuple(v for v, f in PLACES_HARNESS_VARIANTS.items() if "total_steps" not in f),  # at 10M
              "models": tuple(PLACES_CORE), "seeds": (0, 1, 2),
              "total_steps": 10_000_000},
}
#: The places sweep: every model at |z| = 32 (the ahead prior, ours, included), the core models
#: at 8 and 16, under PLACES_SWEEP; at book scale for 2M steps, where the LSTM's curve is still
#: rising at 500k (Chapter 9). Its |z| = 32 runs of the MLP, the LSTM, the temporal, spatial and
#: ahead GCMs were first run as the harness probe "batch_2m" (the same configurations).
PLACES = {
    "quick": {"runs": {16: ("gcm_spatial", "gcm_empty")}, "seeds": (0,), "total_steps": 100_000},
    "book": {"runs": {32: tuple(m for m in PLACES_MODELS if m not in ("gru", "dnc")), 16: PLACES_CORE,
                      8: PLACES_CORE}, "seeds": (0, 1, 2), "total_steps": 2_000_000},
    "paper": {"runs": {z: tuple(PLACES_MODELS) for z in (8, 16, 32)},
              "seeds": (0, 1, 2), "total_steps": 10_000_000},
}


def places_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The PPO configurations of navigation in the "places" world (one folder per |z|), under
    the paper's navigation return and batch (PLACES_SWEEP)."""
    name = scale_name or scale()
    s = PLACES[name]
    base = base or navigation_base(name, env_kwargs=dict(PLACES_WORLD), **PLACES_SWEEP)
    return [replace(base, **PLACES_MODELS[m], hidden_size=z, seed=seed, total_steps=s["total_steps"],
                    progress=False, extra={"experiment": "places", "scale": name, "label": m, "subdir": f"z{z}"})
            for z, models in s["runs"].items() for m in models for seed in s["seeds"]]


def places_harness_runs(scale_name: str | None = None, base: PPOConfig | None = None) -> list[PPOConfig]:
    """The places world's harness probes (``PLACES_HARNESS_VARIANTS``), at |z| = 32."""
    name = scale_name or scale()
    s = PLACES_HARNESS[name]
    base = base or navigation_base(name, env_kwargs=dict(PLACES_WORLD))
    return [replace(base, **PLACES_MODELS[m], **{"total_steps": s["total_steps"], **PLACES_HARNESS_VARIANTS[v]},
                    hidden_size=32, seed=seed, progress=False,
                    extra={"experiment": "places_harness", "scale": name, "label": m, "subdir": v})
            for v in s["variants"] for m in s["models"] for seed in s["seeds"]]


EXPERIMENTS = {"cartpole": cartpole_runs, "cartpole_harness": cartpole_harness_runs,
               "cartpole_stability": cartpole_stability_runs,
               "cartpole_value": cartpole_value_runs, "concentration": concentration_runs,
               "navigation": navigation_runs, "places": places_runs,
               "places_harness": places_harness_runs, "concentration_harness": concentration_harness_runs}
