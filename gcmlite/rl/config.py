"""What a training run is: :class:`PPOConfig`, the names its fields may take, and how to read
the config back from a results file."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..worlds.cartpole import STATELESS_CARTPOLE


MEMORY_MODELS = ("mlp", "lstm", "gru", "gtrxl", "dnc", "gcm", "gcml")
REPLAYS = ("segment", "episode")

#: "return_100" is the mean return of the last 100 finished episodes, RLlib's smoothing of the
#: training reward that the paper plots; "mean_return" is that of the iteration's episodes only.
SMOOTHING_EPISODES = 100


@dataclass
class PPOConfig:
    """Every knob of a run. Defaults: stateless CartPole, settings measured to learn on a CPU."""

    env_id: str = STATELESS_CARTPOLE
    """gymnasium id of the environment"""
    env_kwargs: dict = field(default_factory=dict)
    """keyword arguments of gymnasium.make (e.g. num_cards for the concentration game)"""
    memory: str = "gcm"
    """one of MEMORY_MODELS"""
    hidden_size: int = 32
    """|z| of the memory model"""
    gcm_prior: str = "temporal"
    """prior of "gcm": names from PRIORS joined by "+" (a union), e.g. "temporal+identity\""""
    gcm_offsets: tuple[int, ...] = (1, 2)
    """the temporal prior: N(o_t) = {t - c for c in gcm_offsets}"""
    identity_keys: tuple[str, str] = ("pointer_value", "flipped_value")
    """the identity prior links o_i to o_t when part a of o_i equals part b of o_t (a, b: names
    in the environment's observation layout); empty parts never link"""
    spatial_radius: float = 1.0
    """the spatial prior links observations taken within this distance (the "position" part);
    the ahead prior, those taken within it of the place a forward step would reach"""
    ahead_step: float = 0.25
    """the ahead prior looks this far along the heading (the navigation world's forward step)"""
    gcm_graph_layers: int | None = None
    """how many of GCM's two layers are graph layers (1: the paper's FlatLocal); None: both"""
    gcm_aggregation: str = "sum"
    """aggregation of GCM's graph layers"""
    learned_k: int = 5
    """K of the learned prior ("gcml", or "learned" in gcm_prior)"""
    learned_obs: bool = False
    """the learned prior's phi also reads the two observations, so edges can depend on what was
    seen; False: positional encodings only, as the paper's Eq. (10)"""
    warm_start: dict | None = None
    """start PPO from a behaviour clone of a scripted player instead of a fresh agent: e.g.
    {"player": "reactive", "kwargs": {"clear": 1.0}, "games": 100, "steps": 1000} (see
    gcmlite.rl.imitation.warm_start); None: a fresh agent"""
    seed: int = 0
    """seeds the environments, the networks and the action sampling"""
    total_steps: int = 300_000
    """environment steps to train for"""
    num_envs: int = 8
    """environments stepped together"""
    num_steps: int = 32
    """rollout segment length per environment"""
    update_epochs: int = 20
    """passes over each segment"""
    num_minibatches: int = 1
    """minibatches per pass, split by environment"""
    learning_rate: float = 1e-3
    """Adam step size"""
    anneal_lr: bool = True
    """decay the step size linearly to 0 over the run (else constant)"""
    gamma: float = 0.98
    """discount"""
    obs_norm: bool = True
    """normalise observations by a running mean and variance, clipped to +-10 (the parts the
    priors read, card values and positions, keep their units)"""
    reward_norm: bool = True
    """divide rewards by a running standard deviation of the discounted return"""
    reward_scale: float = 1.0
    """rewards are multiplied by this for learning, after reward_norm (returns are reported unscaled)"""
    gae_lambda: float = 0.8
    """GAE lambda"""
    replay: str = "segment"
    """what an update backpropagates through: "segment" (from the stored state at its start) or
    "episode" (from the first step of each episode running in the segment)"""
    ortho_init: bool = True
    """CleanRL's orthogonal initialisation (hidden layers gain sqrt 2, LSTM/GRU gain 1, policy
    head 0.01, value head 1, biases 0); else torch's defaults"""
    clip_coef: float = 0.3
    """PPO clipping of the probability ratio"""
    vf_clip: float = 10.0
    """the value prediction may move at most this far from the old one per update"""
    vf_coef: float = 0.5
    """weight of the value loss"""
    ent_coef: float = 0.0
    """weight of the entropy bonus"""
    reward_aux: float = 0.0
    """weight of an auxiliary loss that asks the memory what its last step earned: a linear head
    on the belief at each step predicts whether the reward of the step before was negative, zero
    or positive (UNREAL's reward prediction, read from the belief that has seen the step's
    outcome); 0: no head and no loss"""
    kl_coef: float = 0.2
    """initial coefficient of the KL penalty (0: no penalty)"""
    kl_target: float = 0.01
    """the KL coefficient adapts towards this KL per update (x1.5 above 2x, x0.5 below 0.5x)"""
    kl_coef_bounds: tuple[float, float] = (1e-3, 1.0)
    """the adaptive KL coefficient stays within these bounds"""
    kl_stop: float | None = None
    """end an update's passes early once the KL from the rollout's policy, measured before a
    gradient step, exceeds this multiple of kl_target (as Spinning Up's and Stable-Baselines3's
    target_kl do); None: always run all update_epochs"""
    max_grad_norm: float = 0.5
    """gradient clipping by global norm"""
    threads: int = 1
    """torch threads (policy calls are overhead-bound; one thread is fastest per run)"""
    progress: bool = True
    """show a progress bar"""
    extra: dict = field(default_factory=dict)
    """free-form notes stored with the results"""


#: Prior names of ``PPOConfig.gcm_prior``.
PRIORS = ("empty", "dense", "temporal", "identity", "spatial", "ahead", "learned")


#: What the harness did before these options existed: a results file without a field ran so.
LEGACY = {"obs_norm": False, "reward_norm": False, "ortho_init": False, "replay": "segment",
          "anneal_lr": False, "kl_coef_bounds": (0.0, math.inf), "kl_stop": None}


def config_of(result: dict) -> PPOConfig:
    """The PPOConfig of a results file (fields it predates take their LEGACY values)."""
    c = {**LEGACY, **result["config"]}
    tuples = ("gcm_offsets", "identity_keys", "kl_coef_bounds")
    return PPOConfig(**{k: tuple(v) if k in tuples else v for k, v in c.items()})
