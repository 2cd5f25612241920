"""Players that need no training: random walks (the VAE's training images), a reactive player
with no memory at all, and a scripted explorer with a map, with and without its memory of places."""
from __future__ import annotations

import numpy as np

from .camera import MAX_DEPTH, MIN_DEPTH
from .env import FORWARD, LEFT, RIGHT, STEP, TURN, NavigationEnv
from .plans import CELL
from .vae import IMAGE_SIZE

WALK_STEPS = 128  # episode length of the random walks that made the VAE's training images


# -- data for the VAE ----------------------------------------------------------------------
def random_walk_images(num: int, seed: int = 0, plans=None, episode_steps: int = WALK_STEPS) -> np.ndarray:
    """Depth images (num, 32, 32) seen on random walks (uniform actions) over plans (default:
    the training plans), episode after episode; the first image of each episode included."""
    if num < 0:
        raise ValueError(f"num must be >= 0; got {num}")
    env = NavigationEnv(plans, observation="depth", episode_steps=episode_steps)
    rng = np.random.default_rng(seed)
    images = np.empty((num, IMAGE_SIZE, IMAGE_SIZE), dtype=np.float32)
    obs, _ = env.reset(seed=seed)
    for i in range(num):
        images[i] = obs
        obs, _, _, truncated, _ = env.step(int(rng.integers(3)))
        if truncated:
            obs, _ = env.reset()
    return images


def labelled_walks(walker: NavigationEnv, num: int, seed: int = 0, encoder=None):
    """Random walks labelled with the question a memory of places answers: *is this place new?*

    ``num`` episodes of uniform actions on ``walker`` (env seeds seed, seed + 1, ...). Returns
    the observation after each move, (num, T, F), and its label, (num, T): 1 where a forward
    move was paid (it reached a new area), 0 where it reached ground already paid for, and
    ``IGNORE`` (-100) at turns and at moves stopped by a wall, which are never paid and whose
    image shows the wall. With ``encoder`` (a BetaVAE in eval mode), the latent part of every
    observation is the encoder's code of its depth image, computed a walk per batched call
    (``encode_each``: the same bits as a walker with that encoder, at a fraction of its cost),
    so that the walker itself can use an encoder that returns zeros."""
    import torch

    from .env import LATENT_BOUND

    if num < 1:
        raise ValueError(f"num must be >= 1; got {num}")
    world = getattr(walker, "unwrapped", walker)
    rng = np.random.default_rng(seed)
    steps, size = world.episode_steps, world.observation_space.shape[0]
    obs = np.zeros((num, steps, size), np.float32)
    images = np.zeros((num, steps, IMAGE_SIZE, IMAGE_SIZE), np.float32) if encoder is not None else None
    paid = np.full((num, steps), -100, dtype=np.int64)
    for g in range(num):
        world.reset(seed=seed + g)
        for t in range(steps):
            action = int(rng.integers(3))
            obs[g, t], reward, _, _, info = world.step(action)
            if images is not None:
                images[g, t] = world.depth()
            if action == FORWARD and not info["collided"]:
                paid[g, t] = int(reward > 0)
    if images is not None:
        flat = torch.from_numpy(images.reshape(num * steps, IMAGE_SIZE, IMAGE_SIZE))
        with torch.inference_mode():
            z = torch.cat([encoder.encode_each(flat[k:k + steps]) for k in range(0, len(flat), steps)])
        obs[..., world.layout["latent"]] = z.clamp(-LATENT_BOUND, LATENT_BOUND).reshape(num, steps, -1).numpy()
    return torch.from_numpy(obs), torch.from_numpy(paid)


def playing(env, player) -> NavigationEnv:
    """The NavigationEnv under ``env`` (gymnasium wrappers removed), checked to be in an episode."""
    world = getattr(env, "unwrapped", env)
    if not isinstance(world, NavigationEnv):
        raise TypeError(f"{type(player).__name__} plays a NavigationEnv; got {type(world).__name__}")
    if world.plan is None:
        raise RuntimeError("reset the environment before asking the player to act")
    return world


# -- a reactive player: what no memory at all can do ------------------------------------------
class ReactivePlayer:
    """A player with no memory: it acts on what it sees and feels now, the way a memoryless
    policy must.

    It reads the horizon row of the depth image (the wall's planar depth in each column,
    clipped to [0.5, 5] m, as the agent sees it) and whether its last step bumped into a
    wall. With probability ``turn_prob`` it turns left or right at random; otherwise it walks
    forward while the two centre columns are clear beyond ``clear`` metres and its last step
    did not bump, and else turns towards the more open half of the image.
    """

    def __init__(self, clear: float = 0.6, turn_prob: float = 0.15, seed: int = 0):
        if not clear > 0 or not 0 <= turn_prob <= 1:
            raise ValueError(f"ReactivePlayer needs clear > 0 and 0 <= turn_prob <= 1; got {clear}, {turn_prob}")
        self.clear, self.turn_prob = float(clear), float(turn_prob)
        self.rng = np.random.default_rng(seed)

    def act(self, env) -> int:
        world = playing(env, self)
        depth = MIN_DEPTH + world.depth()[IMAGE_SIZE // 2 - 1] * (MAX_DEPTH - MIN_DEPTH)  # (32,) metres
        if self.rng.random() < self.turn_prob:
            return int(self.rng.integers(2))  # LEFT or RIGHT
        half = len(depth) // 2
        if depth[half - 1:half + 1].min() > self.clear and not world.collided:
            return FORWARD
        return LEFT if depth[:half].sum() > depth[half:].sum() else RIGHT


# -- a scripted explorer: what a memory of places is worth ----------------------------------
class ExplorerPlayer:
    """A scripted explorer with a map: a yardstick for what memory is worth in this world.

    It is privileged: it knows the floor plan and its true pose (``env.unwrapped``), which the
    learning agent does not. Each step it plans by lookahead. For each of the 12 headings it
    can turn to (up to 6 turns left or 5 right), it walks forward up to ``horizon`` steps in
    its head, with the environment's collision rule, and counts the new areas it would be paid
    for; it takes the first action of the plan with the most new areas per step, turns
    counting as steps (ties: fewer turns, then at random).

    With ``remember=True`` it remembers every point it was paid at, so "new" is exactly the
    reward's rule; when nothing new lies within its lookahead it heads for the nearest
    unexplored floor along the plan (a breadth-first search over the plan's cells). With
    ``remember=False`` it remembers nothing but where it stands, so every step away looks new:
    the same planner, without a memory of places.
    """

    HEADINGS = tuple(range(-5, 7))  # turns: negative right, positive left

    def __init__(self, remember: bool = True, horizon: int = 8, seed: int = 0):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1 step; got {horizon}")
        self.remember, self.horizon = bool(remember), int(horizon)
        self.rng = np.random.default_rng(seed)
        self.visited: list[np.ndarray] = []

    def act(self, env) -> int:
        world = playing(env, self)
        if world.area_radius >= STEP:
            raise ValueError(f"ExplorerPlayer needs an area radius below the step of {STEP} m; "
                             f"the env has {world.area_radius}")
        if world.steps == 0:  # a new episode: forget the last one
            self.visited = [world.xy.copy()]
        elif np.linalg.norm(np.array(self.visited) - world.xy, axis=1).min() > world.area_radius:
            self.visited.append(world.xy.copy())
        seen = np.array(self.visited if self.remember else [world.xy])  # (K, 2)
        new, ends = self._walks(world, seen)
        turns_of = np.array(self.HEADINGS)
        steps = np.abs(turns_of)[:, None] + np.arange(1, self.horizon + 1)  # (12, horizon)
        rate = np.where(np.isnan(new), 0.0, new) / steps
        best = rate.max(axis=1)  # (12,) the best rate of each heading's walks
        if best.max() > 0:
            choice = turns_of[best >= best.max() - 1e-12]
        else:  # nothing new in reach: walk towards the nearest unexplored floor
            field = self._distance_to_unexplored(world, seen)
            row, col = world.plan.cell_of(ends)  # (12, horizon) each
            here = field[world.plan.cell_of(world.xy)]
            ahead = field[np.clip(row, 0, field.shape[0] - 1), np.clip(col, 0, field.shape[1] - 1)]  # (12, horizon)
            cost = np.where(np.isnan(new), np.inf, ahead + 0.01 * steps)  # a little for every step spent
            scores = np.minimum(cost.min(axis=1), here + 0.01 * np.abs(turns_of))
            choice = turns_of[scores <= scores.min() + 1e-9]
        fewest = np.abs(choice).min()
        options = choice[np.abs(choice) == fewest]
        turns = int(options[int(self.rng.integers(len(options)))])
        return FORWARD if turns == 0 else LEFT if turns > 0 else RIGHT

    def _walks(self, world: "NavigationEnv", seen: np.ndarray):
        """For each heading, walk up to ``horizon`` steps straight ahead after turning to it.
        Returns the cumulative new areas (12, horizon), NaN past where a wall stops the walk,
        and the walk's points (12, horizon, 2)."""
        headings = world.heading + np.array(self.HEADINGS) * TURN
        direction = np.stack([np.cos(headings), np.sin(headings)], -1)  # (12, 2)
        ends = world.xy + STEP * np.arange(1, self.horizon + 1)[None, :, None] * direction[:, None]  # (12, h, 2)
        # A straight walk is clear for n steps when the straight path to its n-th point is.
        clear = world.plan.clear_paths(world.xy, ends.reshape(-1, 2), world.agent_radius).reshape(len(headings), -1)
        reached = np.cumprod(clear, axis=1).astype(bool)  # stopped at the first blocked step
        # Points of one walk are STEP = 0.25 m apart, more than the area radius, so none of
        # them shadows another: each is new when it is far from everything seen.
        gaps = np.linalg.norm(ends[:, :, None] - seen[None, None], axis=-1).min(-1)  # (12, h)
        new = np.cumsum(gaps > world.area_radius, axis=1).astype(float)
        return np.where(reached, new, np.nan), ends

    @staticmethod
    def _distance_to_unexplored(world: "NavigationEnv", seen: np.ndarray) -> np.ndarray:
        """Steps (4-neighbour, over the plan's cells) from each cell to the nearest free cell
        whose centre is farther than the area radius from every point seen; inf if none."""
        plan = world.plan
        rows, cols = np.mgrid[0:plan.height, 0:plan.width]
        centres = np.stack([(cols + 0.5) * CELL, (plan.height - 1 - rows + 0.5) * CELL], -1)  # (H, W, 2)
        floor = plan.free(centres, world.agent_radius)
        gaps = np.linalg.norm(centres[:, :, None] - seen[None, None], axis=-1).min(-1)
        dist = np.full(floor.shape, np.inf)
        frontier = list(zip(*np.nonzero(floor & (gaps > world.area_radius + CELL / 2))))
        for cell in frontier:
            dist[cell] = 0.0
        passable = ~plan.wall
        while frontier:
            nxt = []
            for r, c in frontier:
                for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                    if 0 <= rr < plan.height and 0 <= cc < plan.width and passable[rr, cc] and dist[rr, cc] == np.inf:
                        dist[rr, cc] = dist[r, c] + 1
                        nxt.append((rr, cc))
            frontier = nxt
        return dist


class RandomPlayer:
    """Uniformly random actions: the floor of every measure."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def act(self, env) -> int:
        return int(self.rng.integers(3))


def plan_in_turn(env, g: int) -> dict:
    """Reset options for the g-th of a set of evaluation episodes: the plan g mod the number of
    the env's plans. The env draws each episode's plan at random, and the plans differ in size,
    so a mean over a few dozen drawn episodes also measures how the draws fell (50 episodes on
    four plans can give one of them 21); in turn, every plan is played equally often."""
    plans = getattr(env, "unwrapped", env).plans
    return {"plan": plans[g % len(plans)].name}


def play(env, make_player, num_episodes: int = 10, seed: int = 0, each_plan: bool = False) -> dict[str, np.ndarray]:
    """Play ``num_episodes`` episodes (env seeds seed, seed + 1, ...), each with a fresh
    ``make_player(episode_seed)``, whose ``act(env)`` returns the next action. ``each_plan``:
    episode g plays plan :func:`plan_in_turn` (otherwise the env draws it). Returns arrays
    (num_episodes,): "return", "new" (areas paid for), "wasted" (forward steps that reached
    nothing new: onto ground already paid for, or into a wall), "bumps" (into a wall) and
    "plan" (its name)."""
    world = getattr(env, "unwrapped", env)
    out = {k: [] for k in ("return", "new", "wasted", "bumps", "plan")}
    for g in range(num_episodes):
        player = make_player(seed + g)
        env.reset(seed=seed + g, options=plan_in_turn(env, g) if each_plan else None)
        total, new, wasted, bumps, done = 0.0, 0, 0, 0, False
        while not done:
            action = player.act(env)
            paid = world.num_paid
            _, reward, terminated, truncated, info = env.step(action)
            found = world.num_paid > paid
            total, done = total + float(reward), terminated or truncated
            new, bumps = new + found, bumps + bool(info["collided"])
            wasted += action == FORWARD and not found
        for k, v in zip(out, (total, new, wasted, bumps, world.plan.name)):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}


def play_explorer(env, remember: bool = True, num_episodes: int = 10, seed: int = 0, horizon: int = 8) -> np.ndarray:
    """Returns of ``num_episodes`` episodes (env seeds seed, seed + 1, ...) of an :class:`ExplorerPlayer`."""
    return play(env, lambda s: ExplorerPlayer(remember, horizon, seed=s), num_episodes, seed)["return"]
