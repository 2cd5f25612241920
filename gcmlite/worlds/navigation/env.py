"""The navigation environment, and its vector form that encodes all envs' images in one batch."""
from __future__ import annotations

import contextlib
import functools
import math
import time
from copy import deepcopy
from pathlib import Path

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import concatenate

from ...provenance import DATA
from .camera import cast_rays, depth_image
from .plans import FloorPlan, plan_names
from .vae import IMAGE_SIZE, LATENT_SIZE, BetaVAE

NAVIGATION = "gcmlite/Navigation-v0"
VAE_PATH = DATA / "navigation" / "vae.pt"
TURN = math.radians(30.0)  # actions 0 and 1
STEP = 0.25  # metres, action 2
AGENT_RADIUS = 0.1  # metres; walls keep the agent's disc out
AREA_RADIUS = 0.2  # metres; a new area is farther than this from every paid point
AREA_REWARD = 0.01
EPISODE_STEPS = 256
LATENT_BOUND = 100.0  # the latent is clipped to +-this, for a bounded observation space (never reached)
LEFT, RIGHT, FORWARD = 0, 1, 2


# -- the encoder ----------------------------------------------------------------------------
@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run a block on ``n`` torch threads, then restore the count (None: leave it alone)."""
    old = torch.get_num_threads()
    if n is None or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


@functools.lru_cache(maxsize=None)
def _load_vae(path: str) -> BetaVAE:
    with torch.random.fork_rng(devices=[]):  # the random initial weights are overwritten: leave torch's RNG alone
        vae = BetaVAE()
    vae.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return vae.eval()


def load_vae(path=None) -> BetaVAE:
    """The pretrained VAE (default data/navigation/vae.pt), in eval mode; cached per path."""
    path = Path(path) if path is not None else VAE_PATH
    if not path.exists():
        raise FileNotFoundError(f"no VAE weights at {path}; run `python -m gcmlite.worlds.navigation pretrain-vae`")
    return _load_vae(str(path.resolve()))


# -- the environment ------------------------------------------------------------------------
class NavigationEnv(gymnasium.Env):
    """Explore floor plans by depth image (see the module doc).

    Args:
        plans: plan names or FloorPlans to draw each episode's plan from (default: the training
            plans, ``plan_names("train")``).
        observation: "latent" (the 72-d vector of :attr:`OBS`) or "depth" (the (32, 32) image).
        encoder: maps images (B, 1, 32, 32) to latents (B, 64): a :class:`~gcmlite.worlds.navigation.vae.BetaVAE`
            (its ``encode``, the latent mean, in eval mode: the env sets it) or any callable.
            Default: the pretrained VAE of data/navigation/vae.pt (or ``vae_path``).
        episode_steps: the episode is truncated after this many steps (the env's own time
            limit: it is registered without a TimeLimit wrapper). Set it with
            ``gymnasium.make(NAVIGATION, episode_steps=256)``: gymnasium's own
            ``max_episode_steps`` only adds a wrapper, which can cut episodes shorter, not longer.
        encoder_threads: torch threads for the encoder's call on one image (restored after it);
            None keeps torch's setting. One is fastest for so small a call, and on a busy machine
            more can be a hundred times slower (threads that wait for each other).
        revisit_cost: charged (as a negative reward) for each forward action that reaches no
            new area: a step onto ground already paid for, or into a wall. 0 (the default) is
            the paper's reward; with a cost, walking where it has been is a loss, not a pause.
        feel_bumps: add the part "bumped" to the (latent) observation: 1 when the last forward
            action was stopped by a wall, else 0. Depth is clipped at 0.5 m, so without it a
            wall at arm's length looks like one a step away.
    """

    metadata = {"render_modes": []}
    OBS = {"heading": slice(0, 2), "position": slice(2, 4), "action": slice(4, 8),
           "latent": slice(8, 8 + LATENT_SIZE)}
    OBS_SIZE = 8 + LATENT_SIZE
    ACTIONS = ("turn left", "turn right", "forward")

    def __init__(self, plans=None, observation: str = "latent", encoder=None,
                 episode_steps: int = EPISODE_STEPS, agent_radius: float = AGENT_RADIUS,
                 area_radius: float = AREA_RADIUS, vae_path=None, encoder_threads: int | None = 1,
                 revisit_cost: float = 0.0, feel_bumps: bool = False):
        if observation not in ("latent", "depth"):
            raise ValueError(f"unknown observation {observation!r}; choose 'latent' or 'depth'")
        if not revisit_cost >= 0:
            raise ValueError(f"revisit_cost must be >= 0; got {revisit_cost!r}")
        if feel_bumps and observation != "latent":
            raise ValueError("feel_bumps needs latent observations (it adds a part to the vector)")
        if not isinstance(episode_steps, (int, np.integer)) or episode_steps < 1:
            raise ValueError(f"episode_steps must be a positive integer; got {episode_steps!r}")
        plans = plan_names("train") if plans is None else [plans] if isinstance(plans, (str, FloorPlan)) else plans
        self.plans = [p if isinstance(p, FloorPlan) else FloorPlan.load(p) for p in plans]
        if not self.plans:
            raise ValueError("plans is empty; give at least one plan name or FloorPlan")
        self.observation, self.episode_steps = observation, int(episode_steps)
        self.agent_radius, self.area_radius = float(agent_radius), float(area_radius)
        self.encoder_threads = encoder_threads
        self.revisit_cost, self.feel_bumps = float(revisit_cost), bool(feel_bumps)
        self.action_space = spaces.Discrete(3)
        if observation == "depth":
            self.layout = None
            self.observation_space = spaces.Box(0.0, 1.0, (IMAGE_SIZE, IMAGE_SIZE), dtype=np.float32)
            self.encoder = self._encode = None
        else:
            self.layout = dict(self.OBS)
            if self.feel_bumps:
                self.layout["bumped"] = slice(self.OBS_SIZE, self.OBS_SIZE + 1)
            size = max(part.stop for part in self.layout.values())
            reach = max(math.hypot(*p.size) for p in self.plans)  # no plan lets the agent get farther
            high = np.full(size, LATENT_BOUND, dtype=np.float32)
            for part in ("heading", "action", "bumped"):
                if part in self.layout:
                    high[self.layout[part]] = 1.0
            high[self.layout["position"]] = reach
            low = -high
            for part in ("action", "bumped"):
                if part in self.layout:
                    low[self.layout[part]] = 0.0
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
            self.encoder = encoder if encoder is not None else load_vae(vae_path)
            self._encode = self._make_encoder(self.encoder, encoder_threads)
        self._pending: list | None = None  # a NavigationVectorEnv's: (observation, image) left to encode
        self.plan: FloorPlan | None = None
        self._image: tuple | None = None  # (pose, its depth image), the last one rendered

    @staticmethod
    def _make_encoder(encoder, threads):
        if isinstance(encoder, torch.nn.Module):
            encoder.eval()
        fn = encoder.encode if hasattr(encoder, "encode") else encoder
        if not callable(fn):
            raise TypeError(f"encoder must be a BetaVAE or a callable on images; got {type(encoder).__name__}")
        with torch.inference_mode(), torch_threads(threads):
            z = fn(torch.zeros(1, 1, IMAGE_SIZE, IMAGE_SIZE))
        if tuple(z.shape) != (1, LATENT_SIZE):
            raise ValueError(f"the encoder must map images (B, 1, {IMAGE_SIZE}, {IMAGE_SIZE}) to latents "
                             f"(B, {LATENT_SIZE}); it gave {tuple(z.shape)} for B = 1")
        return fn

    # -- the rules -------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """A new episode. ``options`` may fix "plan" (a name among the env's plans), "position"
        (world metres, (2,)) and "heading" (radians, counterclockwise from east)."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"plan", "position", "heading"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; choose from 'plan', 'position', 'heading'")
        names = [p.name for p in self.plans]
        if "plan" in options:
            if options["plan"] not in names:
                raise ValueError(f"plan {options['plan']!r} is not one of this env's plans {names}")
            self.plan = self.plans[names.index(options["plan"])]
        else:
            self.plan = self.plans[int(self.np_random.integers(len(self.plans)))]
        if "position" in options:
            xy = np.asarray(options["position"], dtype=np.float64)
            if xy.shape != (2,) or not self.plan.free(xy, self.agent_radius):
                raise ValueError(f"start position {options['position']!r} is not a free point (2,) of plan "
                                 f"{self.plan.name!r} (floor, more than {self.agent_radius} m from walls)")
        else:
            xy = self.plan.starts[int(self.np_random.integers(len(self.plan.starts)))]
        heading = options["heading"] if "heading" in options else self.np_random.uniform(0.0, 2 * math.pi)
        self.xy, self.heading = np.array(xy, dtype=np.float64), float(heading) % (2 * math.pi)
        self.start_xy, self.start_heading = self.xy.copy(), self.heading
        self.last_action: int | None = None
        self.collided = False
        self.steps = 0
        self.paid = np.empty((self.episode_steps + 1, 2))  # (K, 2) the points paid for so far
        self.paid[0], self.num_paid = self.xy, 1
        return self._observation(), self._info(collided=False)

    def step(self, action):
        if self.plan is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r}; choose 0 (turn left), 1 (turn right) or 2 (forward)")
        action, collided = int(action), False
        if action == LEFT:
            self.heading = (self.heading + TURN) % (2 * math.pi)
        elif action == RIGHT:
            self.heading = (self.heading - TURN) % (2 * math.pi)
        else:
            target = self.xy + STEP * np.array([math.cos(self.heading), math.sin(self.heading)])
            if self.plan.clear_path(self.xy, target, self.agent_radius):
                self.xy = target
            else:
                collided = True
        if self._explore():
            reward = AREA_REWARD
        else:
            reward = -self.revisit_cost if action == FORWARD and self.revisit_cost else 0.0
        self.last_action, self.collided = action, collided
        self.steps += 1
        truncated = self.steps >= self.episode_steps
        return self._observation(), reward, False, truncated, self._info(collided)

    def _explore(self) -> bool:
        """Pay for a new area: farther than area_radius from every point paid so far."""
        gaps = np.linalg.norm(self.paid[:self.num_paid] - self.xy, axis=1)  # (K,)
        if gaps.min() <= self.area_radius:
            return False
        if self.num_paid == len(self.paid):  # stepping on past the time limit
            self.paid = np.concatenate([self.paid, np.empty_like(self.paid)])
        self.paid[self.num_paid] = self.xy
        self.num_paid += 1
        return True

    def _info(self, collided: bool) -> dict:
        return {"position": self.xy.copy(), "heading": self.heading, "plan": self.plan.name, "collided": collided}

    # -- what the agent sees ---------------------------------------------------------------
    def depth(self) -> np.ndarray:
        """The (32, 32) depth image the agent sees now (a fresh copy; rendered once per pose)."""
        pose = (self.plan, float(self.xy[0]), float(self.xy[1]), self.heading)
        if self._image is None or self._image[0] != pose:
            self._image = pose, depth_image(cast_rays(self.plan, self.xy, self.heading))
        return self._image[1].copy()

    def _observation(self) -> np.ndarray:
        image = self.depth()  # (32, 32)
        if self.observation == "depth":
            return image
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        turned = self.heading - self.start_heading
        obs[self.OBS["heading"]] = math.sin(turned), math.cos(turned)
        dx, dy = self.xy - self.start_xy
        c, s = math.cos(self.start_heading), math.sin(self.start_heading)
        obs[self.OBS["position"]] = c * dx + s * dy, -s * dx + c * dy  # ahead, left of the start heading
        obs[self.OBS["action"].start + (0 if self.last_action is None else self.last_action + 1)] = 1.0
        if self.feel_bumps:
            obs[self.layout["bumped"]] = float(self.collided)
        if self._pending is not None:  # the vector env fills in the latent, with the other envs' images
            self._pending.append((obs, image))
            return obs
        with torch.inference_mode(), torch_threads(self.encoder_threads):
            z = self._encode(torch.from_numpy(image)[None, None])[0].numpy()  # (64,)
        obs[self.OBS["latent"]] = np.clip(z, -LATENT_BOUND, LATENT_BOUND)
        return obs


if NAVIGATION not in gymnasium.registry:
    # The time limit is the environment's own (episode_steps), not a wrapper's.
    gymnasium.register(id=NAVIGATION, entry_point=NavigationEnv)


class NavigationVectorEnv(gymnasium.vector.SyncVectorEnv):
    """gymnasium's SyncVectorEnv over NavigationEnvs (latent observations), encoding in one batch.

    Each env steps as it would alone but leaves the latent of its observation blank; after a
    step (or reset) of all envs, the encoder runs once on all their images, final observations
    of ended episodes included, and fills the latents in. The results are those of a
    SyncVectorEnv over the same envs, bit for bit when the encoder is a BetaVAE (its
    ``encode_each``; tests/test_navigation.py checks it). Takes the arguments of SyncVectorEnv;
    the envs must share one encoder.
    """

    def __init__(self, env_fns, **kwargs):
        super().__init__(env_fns, **kwargs)
        self._worlds = [env.unwrapped for env in self.envs]
        for w in self._worlds:
            if not isinstance(w, NavigationEnv):
                raise ValueError(f"NavigationVectorEnv steps NavigationEnvs; got {type(w).__name__}")
            if w.observation != "latent":
                raise ValueError("NavigationVectorEnv encodes latent observations; "
                                 f"an env has observation={w.observation!r}")
        encoder, self._threads = self._worlds[0].encoder, self._worlds[0].encoder_threads
        if any(w.encoder is not encoder for w in self._worlds):
            raise ValueError("the envs of a NavigationVectorEnv must share one encoder (the default VAE is shared)")
        if isinstance(encoder, BetaVAE):
            self._encode_each = encoder.encode_each
        else:  # any callable: one image at a time, as the env itself calls it
            fn = self._worlds[0]._encode
            self._encode_each = lambda x: torch.cat([fn(x[i:i + 1]) for i in range(len(x))])
        for w in self._worlds:
            w._pending = []

    def reset(self, *, seed=None, options=None):
        _, info = super().reset(seed=seed, options=options)
        return self._encode_pending(), info

    def step(self, actions):
        _, reward, terminated, truncated, info = super().step(actions)
        return self._encode_pending(), reward, terminated, truncated, info

    def _encode_pending(self):
        pending = [item for w in self._worlds for item in w._pending]  # (observation, image) in order
        images = torch.from_numpy(np.stack([image for _, image in pending]))[:, None]  # (P, 1, 32, 32)
        with torch.inference_mode(), torch_threads(self._threads):
            z = self._encode_each(images).numpy()  # (P, 64)
        for (obs, _), row in zip(pending, z):
            obs[NavigationEnv.OBS["latent"]] = np.clip(row, -LATENT_BOUND, LATENT_BOUND)
        for w in self._worlds:
            w._pending.clear()
        # The observations were batched before their latents were in: batch them again.
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return deepcopy(self._observations) if self.copy else self._observations


def bench(steps: int = 2000, seed: int = 0, num_envs: int = 8) -> dict:
    """Env steps per second under random actions: one env with depth observations, one with
    latent ones, and ``num_envs`` latent envs stepped together by gymnasium's SyncVectorEnv
    (one encoder call per env) and by a NavigationVectorEnv (one call per step)."""
    out = {}
    for observation in ("depth", "latent"):
        env = NavigationEnv(observation=observation)
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for _ in range(steps):
            *_, truncated, _ = env.step(int(rng.integers(3)))
            if truncated:
                env.reset()
        out[observation] = steps / (time.perf_counter() - t0)
    mode = gymnasium.vector.AutoresetMode.SAME_STEP
    rounds = max(1, steps // num_envs)
    for vector in (gymnasium.vector.SyncVectorEnv, NavigationVectorEnv):
        vec = vector([NavigationEnv for _ in range(num_envs)], autoreset_mode=mode)
        rng = np.random.default_rng(seed)
        vec.reset(seed=seed)
        t0 = time.perf_counter()
        for _ in range(rounds):
            vec.step(rng.integers(3, size=num_envs))
        out[f"{num_envs} x latent, {vector.__name__}"] = num_envs * rounds / (time.perf_counter() - t0)
    return out
