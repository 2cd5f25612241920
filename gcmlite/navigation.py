"""The navigation experiment's world (the paper's experiment 3): explore floor plans by depth image.

    import gcmlite.navigation, gymnasium
    env = gymnasium.make("gcmlite/Navigation-v0")                       # latent observations
    env = gymnasium.make("gcmlite/Navigation-v0", observation="depth")  # 32x32 depth images
    python -m gcmlite.navigation pretrain-vae    # writes data/navigation/vae.pt and vae.json
    python -m gcmlite.navigation bench           # env steps per second

The paper's agent walks through a 3D building in the Habitat simulator and is paid for
exploring it: 0.01 for each new area of radius 0.2 m it reaches. Each step it sees a 32x32
depth image (79 degree field of view, depths clipped to [0.5, 5] m), compressed to a 64-d
latent by a pretrained beta-VAE (:mod:`gcmlite.vae`), along with its heading and position
relative to where the episode started and its previous action. It can turn 30 degrees left
or right or move 0.25 m forward. Rooms look alike, so an agent that remembers where it has
been, and what it saw there, explores better than one that does not: the spatial prior links
observations taken near each other, whatever the time between them.

This module keeps that task and replaces Habitat with a flat world:

- The world is a floor plan (``data/floorplans/*.txt``): a grid of 0.25 m cells, each wall or
  floor, read from an ASCII file. Walls are full height, from the floor to a flat ceiling;
  there is no furniture, clutter, stairs or open sky, and doorways are gaps in the walls.
  A Habitat scene is a scanned building (hundreds of square metres, with furniture); our
  plans are 36 to 80 square metres of rooms, doorways and corridors.
- The camera is a level pinhole camera CAMERA_HEIGHT above the floor. Each of the 32 image
  columns is one ray cast against the walls in the plane (:func:`cast_rays`); a column then
  shows its wall between floor and ceiling, the floor below it and the ceiling above, with
  exact pinhole depths (:func:`depth_image`). Depth is planar (along the optical axis), as
  Habitat's depth sensor gives it. There is no noise and no texture (depth has none anyway).
- Walls stop the agent: a forward move whose path would bring the agent's disc (radius
  AGENT_RADIUS) into a wall does not happen, and the agent stays where it was. Habitat's
  navmesh would instead slide the agent along the wall.
- Each episode picks one of several plans (the training plans by default; ``ring`` is held
  out) and a random start cell and heading, so a policy cannot memorise one layout.
- Episodes last EPISODE_STEPS = 256 steps by default (``episode_steps``; the paper does not
  give its length). That is 64 m of walking in plans of 36 to 80 square metres: long enough
  that exploring well means coming back past places already seen, which is where a memory of
  places pays (in 128 steps an agent seldom needs to return anywhere, and a memory of places
  has little to do). Each step renders and encodes an image, so longer episodes cost CPU time.

Reward: the agent remembers the points where it was paid (the start is one of them). After
each step it is paid 0.01 if it is farther than AREA_RADIUS = 0.2 m from every such point,
and its position joins them. Turning on the spot or bumping into a wall never pays; every
forward move into unexplored space does (a move is 0.25 m > 0.2 m).

The observation is a float32 vector of OBS_SIZE = 72, laid out as :attr:`NavigationEnv.OBS`:

- ``heading`` (0:2): sin and cos of the heading relative to the start heading;
- ``position`` (2:4): metres from the start, in the episode's start frame: x ahead along the
  start heading, y to the left of it (what Habitat's episodic GPS and compass report);
- ``action`` (4:8): the previous action, one-hot over (none, left, right, forward);
- ``latent`` (8:72): the VAE's latent mean of the depth image (clipped to +-LATENT_BOUND = 100
  so that the observation space is bounded; the shipped VAE's means stay within +-7).

The encoder runs on one image per step, on one torch thread (``encoder_threads``), and is most
of a step's cost (``python -m gcmlite.navigation bench`` measures it). Several envs stepped
together by a :class:`NavigationVectorEnv` (what PPO uses) encode their images in one batch
instead, with the same results.

The true world position and heading, the plan's name and whether the move was blocked are in
``info``. With ``observation="depth"`` the observation is the (32, 32) image instead.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import sys
import time
from copy import deepcopy
from pathlib import Path

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import concatenate

from .vae import IMAGE_SIZE, LATENT_SIZE, BetaVAE, evaluate_vae, pretrain_vae

__all__ = [
    "FloorPlan", "plan_names", "cast_rays", "column_angles", "depth_image", "NavigationEnv", "NAVIGATION",
    "random_walk_images", "load_vae", "draw_plan", "EPISODE_STEPS", "ExplorerPlayer", "play_explorer",
    "NavigationVectorEnv",
]

NAVIGATION = "gcmlite/Navigation-v0"
DATA = Path(__file__).resolve().parents[1] / "data"
PLANS = DATA / "floorplans"
VAE_PATH = DATA / "navigation" / "vae.pt"

CELL = 0.25  # metres per plan cell (one character of a plan file)
TURN = math.radians(30.0)  # actions 0 and 1
STEP = 0.25  # metres, action 2
AGENT_RADIUS = 0.1  # metres; walls keep the agent's disc out
AREA_RADIUS = 0.2  # metres; a new area is farther than this from every paid point
AREA_REWARD = 0.01
EPISODE_STEPS = 256
WALK_STEPS = 128  # episode length of the random walks that made the VAE's training images
NUM_RAYS = 32  # image columns
FOV_DEG = 79.0  # horizontal field of view, also the vertical one of the square image
MIN_DEPTH, MAX_DEPTH = 0.5, 5.0  # metres; depths are clipped to this range, then scaled to [0, 1]
CAMERA_HEIGHT = 1.25  # metres above the floor (habitat-lab's default depth sensor height)
WALL_HEIGHT = 2.5  # metres: walls reach a flat ceiling at this height
LATENT_BOUND = 100.0  # the latent is clipped to +-this, for a bounded observation space (never reached)
SYMBOLS = {"#": "wall", ".": "floor", "S": "start cell (floor)"}
SPLITS = ("train", "test")
LEFT, RIGHT, FORWARD = 0, 1, 2


# -- floor plans ----------------------------------------------------------------------------
def _runs(b: np.ndarray):
    """(L, P) bool -> (line, start, stop) of each run of True along P (stop exclusive)."""
    d = np.diff(np.pad(b, ((0, 0), (1, 1))).astype(np.int8), axis=1)  # (L, P + 1)
    line, start = np.nonzero(d == 1)
    _, stop = np.nonzero(d == -1)  # row-major order pairs each run's start with its stop
    return line, start, stop


def wall_segments(wall: np.ndarray, cell: float = CELL) -> np.ndarray:
    """Cell edges between wall and floor, merged into maximal straight segments (S, 4): x0 y0 x1 y1.

    Row 0 of the grid is the north (top) row: cell (r, c) spans x in [c, c + 1] * cell and
    y in [H - r - 1, H - r] * cell.
    """
    H, W = wall.shape
    vertical = (wall[:, :-1] != wall[:, 1:]).T  # (W - 1, H): edge between columns c and c + 1, by row
    line, r0, r1 = _runs(vertical)
    x = (line + 1) * cell
    v = np.stack([x, (H - r0) * cell, x, (H - r1) * cell], 1)
    horizontal = wall[:-1, :] != wall[1:, :]  # (H - 1, W): edge between rows r and r + 1, by column
    line, c0, c1 = _runs(horizontal)
    y = (H - 1 - line) * cell
    h = np.stack([c0 * cell, y, c1 * cell, y], 1)
    return np.concatenate([v, h]).astype(np.float64)


def point_segment_distance(p: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distances of points (..., 2) to segments (S, 4) -> (..., S)."""
    a, ab = segs[:, :2], segs[:, 2:] - segs[:, :2]  # (S, 2)
    ap = p[..., None, :] - a  # (..., S, 2)
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)  # (..., S)
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _gap(px, py, x0, y0, ex, ey) -> float:
    """:func:`point_segment_distance` of one point to one segment (x0, y0) + s (ex, ey), in floats."""
    apx, apy = px - x0, py - y0
    t = min(max((apx * ex + apy * ey) / max(ex * ex + ey * ey, 1e-300), 0.0), 1.0)
    qx, qy = apx - t * ex, apy - t * ey
    return math.sqrt(qx * qx + qy * qy)


class FloorPlan:
    """A floor plan: a grid of wall and floor cells, CELL metres each, with its wall segments.

    A plan file holds one text row per grid row, north at the top, one character per cell:
    ``#`` wall, ``.`` floor, ``S`` floor where an episode may start (if a plan has no ``S``,
    episodes start on any floor cell). Every row is equally long and the border is wall. Lines
    starting with ``;`` are comments; ``; split: train`` (or ``test``) says which experiment
    split the plan belongs to.

    World coordinates are metres with the origin at the plan's south-west corner, x east and
    y north; headings are counterclockwise from east.
    """

    def __init__(self, grid: np.ndarray, name: str = "plan", split: str | None = None, description: str = ""):
        self.name, self.split, self.description = name, split, description
        self.grid = np.asarray(grid)  # (H, W) characters
        self.wall = self.grid == "#"  # (H, W)
        self.height, self.width = self.wall.shape  # cells
        self.size = (self.width * CELL, self.height * CELL)  # metres east, north
        self.segments = wall_segments(self.wall)  # (S, 4)
        a, e = self.segments[:, :2], self.segments[:, 2:] - self.segments[:, :2]
        self._rays = (a[:, 0].copy(), a[:, 1].copy(), e[:, 0].copy(), e[:, 1].copy())  # for cast_rays
        self._walls = [(x0, y0, x1, y1, x1 - x0, y1 - y0, min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1))
                       for x0, y0, x1, y1 in self.segments.tolist()]  # for clear_path
        rows, cols = np.nonzero(self.grid == "S")
        if len(rows) == 0:
            rows, cols = np.nonzero(~self.wall)
        self.starts = np.stack([(cols + 0.5) * CELL, (self.height - rows - 0.5) * CELL], 1)  # (K, 2)
        for array in (self.grid, self.wall, self.segments, self.starts):
            array.setflags(write=False)  # plans are shared (FloorPlan.load caches them)

    def __repr__(self):
        return (f"FloorPlan({self.name!r}, {self.size[0]:g} m x {self.size[1]:g} m, {len(self.segments)} wall "
                f"segments, {len(self.starts)} start cells)")

    # -- reading ---------------------------------------------------------------------------
    @classmethod
    def parse(cls, text: str, name: str = "plan") -> "FloorPlan":
        """A plan from the text of a plan file (see the class doc); ValueError if malformed."""
        rows, split, description = [], None, ""
        for number, line in enumerate(text.splitlines(), 1):
            if line.startswith(";"):
                comment = line[1:].strip()
                if comment.lower().startswith("split:"):
                    split = comment.split(":", 1)[1].strip()
                    if split not in SPLITS:
                        raise ValueError(f"floor plan {name!r}, line {number}: unknown split {split!r}; "
                                         f"choose one of {SPLITS}")
                elif not description:
                    description = comment.removeprefix(f"{name}:").strip()
                continue
            if not line.strip():
                continue
            bad = [(i, ch) for i, ch in enumerate(line) if ch not in SYMBOLS]
            if bad:
                i, ch = bad[0]
                raise ValueError(f"floor plan {name!r}, line {number}, column {i + 1}: unknown cell {ch!r}; "
                                 "use '#' (wall), '.' (floor) or 'S' (start cell)")
            if rows and len(line) != len(rows[0][1]):
                raise ValueError(f"floor plan {name!r}, line {number}: {len(line)} cells, but the first grid "
                                 f"row has {len(rows[0][1])}; every row must be equally long")
            rows.append((number, line))
        if len(rows) < 3 or len(rows[0][1]) < 3:
            raise ValueError(f"floor plan {name!r} needs a grid of at least 3 x 3 cells; got "
                             f"{len(rows)} rows" + (f" of {len(rows[0][1])}" if rows else ""))
        grid = np.array([list(line) for _, line in rows])  # (H, W)
        border = np.ones(grid.shape, dtype=bool)
        border[1:-1, 1:-1] = False
        open_border = np.argwhere(border & (grid != "#"))
        if len(open_border):
            r, c = open_border[0]
            raise ValueError(f"floor plan {name!r}, line {rows[r][0]}, column {c + 1}: the border must be wall "
                             f"('#'), so that the agent cannot leave the plan; found {grid[r, c]!r}")
        if (grid == "#").all():
            raise ValueError(f"floor plan {name!r} has no floor cell ('.' or 'S')")
        return cls(grid, name, split, description)

    @classmethod
    def read(cls, path) -> "FloorPlan":
        """A plan from a file; its name is the file's stem."""
        path = Path(path)
        return cls.parse(path.read_text(), path.stem)

    @classmethod
    def load(cls, name: str) -> "FloorPlan":
        """The plan called ``name`` in data/floorplans (cached: plans are read-only)."""
        if not isinstance(name, str) or name not in plan_names():
            raise ValueError(f"unknown floor plan {name!r}; known plans: {', '.join(plan_names())}")
        return _load(name)

    # -- geometry --------------------------------------------------------------------------
    def cell_of(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Grid (row, column) of world points (..., 2); may lie outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        col = np.floor(xy[..., 0] / CELL).astype(np.int64)
        row = self.height - 1 - np.floor(xy[..., 1] / CELL).astype(np.int64)
        return row, col

    def free(self, xy, radius: float = 0.0):
        """Whether points (..., 2) lie on floor with no wall within ``radius`` -> bool (...)."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape[-1:] != (2,):
            raise ValueError(f"points must have shape (..., 2); got {xy.shape}")
        row, col = self.cell_of(xy)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        ok = inside & ~self.wall[np.clip(row, 0, self.height - 1), np.clip(col, 0, self.width - 1)]
        if radius > 0:
            ok &= point_segment_distance(xy, self.segments).min(-1) > radius
        return ok if ok.ndim else bool(ok)

    def clear_path(self, a, b, radius: float = 0.0) -> bool:
        """Whether a disc of ``radius`` moves in a straight line from a (2,) to b (2,) touching no wall.

        The rule of :meth:`clear_paths`, for one move, in plain floats: every env step asks it
        once, and on a few dozen segments numpy's cost per call, not the arithmetic, would set
        the time (``python -m gcmlite.navigation bench`` measures a step). Walls whose bounding
        box lies farther than ``radius`` (plus a centimetre) from the move's are skipped, since
        they can neither cross the move nor come within ``radius``; the others get the operations
        of :meth:`clear_paths` in the same order, so both give the same answer
        (tests/test_navigation.py checks it).
        """
        if np.shape(a) != (2,) or np.shape(b) != (2,):
            raise ValueError(f"need points a and b of shape (2,); got {np.shape(a)} and {np.shape(b)}")
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        row, col = self.height - 1 - math.floor(by / CELL), math.floor(bx / CELL)  # as cell_of
        if not (0 <= row < self.height and 0 <= col < self.width) or self.wall[row, col]:
            return False  # the target is not on the floor
        reach = radius + 0.01
        lo_x, hi_x, lo_y, hi_y = min(ax, bx) - reach, max(ax, bx) + reach, min(ay, by) - reach, max(ay, by) + reach
        dx, dy = bx - ax, by - ay
        for x0, y0, x1, y1, ex, ey, left, right, bottom, top in self._walls:
            if right < lo_x or left > hi_x or top < lo_y or bottom > hi_y:
                continue
            if ((dx * (y0 - ay) - dy * (x0 - ax)) * (dx * (y1 - ay) - dy * (x1 - ax)) < 0
                    and (ex * (ay - y0) - ey * (ax - x0)) * (ex * (by - y0) - ey * (bx - x0)) < 0):
                return False  # the move crosses this wall
            if min(_gap(ax, ay, x0, y0, ex, ey), _gap(bx, by, x0, y0, ex, ey),
                   _gap(x0, y0, ax, ay, dx, dy), _gap(x1, y1, ax, ay, dx, dy)) <= radius:
                return False
        return True

    def clear_paths(self, a, targets, radius: float = 0.0) -> np.ndarray:
        """:meth:`clear_path` from one point a (2,) to many targets (P, 2) at once -> bool (P,):
        no proper crossing of a wall segment, no wall within ``radius`` of the path, and the
        target on the floor."""
        a, b = np.asarray(a, dtype=np.float64), np.asarray(targets, dtype=np.float64)
        if a.shape != (2,) or b.ndim != 2 or b.shape[1] != 2:
            raise ValueError(f"need a of shape (2,) and targets of shape (P, 2); got {a.shape} and {b.shape}")
        s0, s1 = self.segments[:, :2], self.segments[:, 2:]  # (S, 2)
        d = (b - a)[:, None]  # (P, 1, 2)
        moves = np.concatenate([np.broadcast_to(a, b.shape), b], 1)  # (P, 4)
        crosses = ((_cross(d, s0 - a) * _cross(d, s1 - a) < 0)
                   & (_cross(s1 - s0, a - s0) * _cross(s1 - s0, b[:, None] - s0) < 0))  # (P, S)
        gap = np.minimum.reduce([np.broadcast_to(point_segment_distance(a, self.segments), crosses.shape),
                                 point_segment_distance(b, self.segments),
                                 point_segment_distance(s0, moves).T, point_segment_distance(s1, moves).T])
        return ~crosses.any(1) & (gap.min(1) > radius) & self.free(b)


@functools.lru_cache(maxsize=None)
def _load(name: str) -> FloorPlan:
    return FloorPlan.read(PLANS / f"{name}.txt")


def plan_names(split: str | None = None) -> list[str]:
    """Names of the plans in data/floorplans, sorted; only those of a split if given."""
    if split is not None and split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {SPLITS} or None")
    names = sorted(p.stem for p in PLANS.glob("*.txt"))
    return names if split is None else [n for n in names if _load(n).split == split]


# -- the camera -----------------------------------------------------------------------------
def column_angles(num_rays: int = NUM_RAYS, fov_deg: float = FOV_DEG) -> np.ndarray:
    """Angle of each image column's ray from the optical axis, left column first (radians, (R,)).

    A pinhole camera spaces its columns evenly on the image plane, not in angle.
    """
    u = (1.0 - 2.0 * (np.arange(num_rays) + 0.5) / num_rays) * math.tan(math.radians(fov_deg) / 2)
    return np.arctan(u)


def cast_rays(plan: FloorPlan, xy, heading: float, num_rays: int = NUM_RAYS, fov_deg: float = FOV_DEG,
              max_range: float = MAX_DEPTH, min_range: float = MIN_DEPTH, planar: bool = True) -> np.ndarray:
    """Distance to the nearest wall along each image column's ray -> (R,), left column first.

    ``planar`` (default) gives the depth along the optical axis, as a depth camera reports it;
    otherwise the Euclidean distance along the ray. Clipped to [min_range, max_range].
    All rays meet all wall segments at once (an (R, S) solve), with no loop over rays.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.shape != (2,):
        raise ValueError(f"xy must be one point of shape (2,); got {xy.shape}")
    if num_rays < 1 or not 0 < fov_deg < 180 or not 0 <= min_range < max_range:
        raise ValueError(f"need num_rays >= 1, 0 < fov_deg < 180 and 0 <= min_range < max_range; got "
                         f"num_rays={num_rays}, fov_deg={fov_deg}, range=[{min_range}, {max_range}]")
    offsets, cosines = _columns(num_rays, fov_deg)  # (R,) each
    angles = heading + offsets
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]  # (R, 1) ray directions
    ax, ay, ex, ey = plan._rays  # (S,) each: the segments' starts a and extents e
    wx, wy = ax - xy[0], ay - xy[1]  # (S,) w = a - xy
    # xy + t d = a + s e  =>  t = (w x e) / (d x e),  s = (w x d) / (d x e)
    denom = dx * ey - dy * ex  # (R, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom  # (R, S)
        s = (wx * dy - wy * dx) / denom  # (R, S)
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
    dist = np.where(hit, t, np.inf).min(1)  # (R,)
    if planar:
        dist = dist * cosines
    return np.clip(dist, min_range, max_range)


@functools.lru_cache(maxsize=None)
def _columns(num_rays: int, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    offsets = column_angles(num_rays, fov_deg)
    cosines = np.cos(offsets)
    for array in (offsets, cosines):
        array.setflags(write=False)
    return offsets, cosines


def depth_image(distances, size: int = IMAGE_SIZE, fov_deg: float = FOV_DEG) -> np.ndarray:
    """The depth image seen from planar wall depths (..., W), one per column -> (..., size, W) in [0, 1].

    A level pinhole camera at CAMERA_HEIGHT, focal length f = (W / 2) / tan(fov / 2) pixels (so
    a square image has the same vertical field of view). The ray through row i, v = size / 2 -
    i - 0.5 pixels above the horizon, meets a wall at planar depth D at height v D / f above the
    camera: the row shows the wall if that lies between the floor and the ceiling (WALL_HEIGHT),
    otherwise the floor (v < 0) at depth CAMERA_HEIGHT f / |v| or the ceiling (v > 0) at
    (WALL_HEIGHT - CAMERA_HEIGHT) f / |v|. Nearer walls cover more rows. Depths are clipped to
    [MIN_DEPTH, MAX_DEPTH] and scaled to [0, 1] (0: 0.5 m or nearer, 1: 5 m or farther).
    """
    D = np.asarray(distances, dtype=np.float64)  # (..., W)
    f = (D.shape[-1] / 2) / math.tan(math.radians(fov_deg) / 2)
    v = size / 2 - (np.arange(size) + 0.5)  # (size,) pixels above the horizon
    seen = v[:, None] * D[..., None, :] / f  # (..., size, W) height of the wall point, from the camera
    on_wall = (seen >= -CAMERA_HEIGHT) & (seen <= WALL_HEIGHT - CAMERA_HEIGHT)
    with np.errstate(divide="ignore"):
        beyond = np.where(v < 0, CAMERA_HEIGHT, WALL_HEIGHT - CAMERA_HEIGHT) * f / np.abs(v)  # (size,)
    depth = np.where(on_wall, D[..., None, :], beyond[:, None])
    return ((np.clip(depth, MIN_DEPTH, MAX_DEPTH) - MIN_DEPTH) / (MAX_DEPTH - MIN_DEPTH)).astype(np.float32)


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
        raise FileNotFoundError(f"no VAE weights at {path}; run `python -m gcmlite.navigation pretrain-vae`")
    return _load_vae(str(path.resolve()))


# -- the environment ------------------------------------------------------------------------
class NavigationEnv(gymnasium.Env):
    """Explore floor plans by depth image (see the module doc).

    Args:
        plans: plan names or FloorPlans to draw each episode's plan from (default: the training
            plans, ``plan_names("train")``).
        observation: "latent" (the 72-d vector of :attr:`OBS`) or "depth" (the (32, 32) image).
        encoder: maps images (B, 1, 32, 32) to latents (B, 64): a :class:`~gcmlite.vae.BetaVAE`
            (its ``encode``, the latent mean, in eval mode: the env sets it) or any callable.
            Default: the pretrained VAE of data/navigation/vae.pt (or ``vae_path``).
        episode_steps: the episode is truncated after this many steps (the env's own time
            limit: it is registered without a TimeLimit wrapper). Set it with
            ``gymnasium.make(NAVIGATION, episode_steps=256)``: gymnasium's own
            ``max_episode_steps`` only adds a wrapper, which can cut episodes shorter, not longer.
        encoder_threads: torch threads for the encoder's call on one image (restored after it);
            None keeps torch's setting. One is fastest for so small a call, and on a busy machine
            more can be a hundred times slower (threads that wait for each other).
    """

    metadata = {"render_modes": []}
    OBS = {"heading": slice(0, 2), "position": slice(2, 4), "action": slice(4, 8),
           "latent": slice(8, 8 + LATENT_SIZE)}
    OBS_SIZE = 8 + LATENT_SIZE
    ACTIONS = ("turn left", "turn right", "forward")

    def __init__(self, plans=None, observation: str = "latent", encoder=None,
                 episode_steps: int = EPISODE_STEPS, agent_radius: float = AGENT_RADIUS,
                 area_radius: float = AREA_RADIUS, vae_path=None, encoder_threads: int | None = 1):
        if observation not in ("latent", "depth"):
            raise ValueError(f"unknown observation {observation!r}; choose 'latent' or 'depth'")
        if not isinstance(episode_steps, (int, np.integer)) or episode_steps < 1:
            raise ValueError(f"episode_steps must be a positive integer; got {episode_steps!r}")
        plans = plan_names("train") if plans is None else [plans] if isinstance(plans, (str, FloorPlan)) else plans
        self.plans = [p if isinstance(p, FloorPlan) else FloorPlan.load(p) for p in plans]
        if not self.plans:
            raise ValueError("plans is empty; give at least one plan name or FloorPlan")
        self.observation, self.episode_steps = observation, int(episode_steps)
        self.agent_radius, self.area_radius = float(agent_radius), float(area_radius)
        self.encoder_threads = encoder_threads
        self.action_space = spaces.Discrete(3)
        if observation == "depth":
            self.layout = None
            self.observation_space = spaces.Box(0.0, 1.0, (IMAGE_SIZE, IMAGE_SIZE), dtype=np.float32)
            self.encoder = self._encode = None
        else:
            self.layout = dict(self.OBS)
            reach = max(math.hypot(*p.size) for p in self.plans)  # no plan lets the agent get farther
            high = np.full(self.OBS_SIZE, LATENT_BOUND, dtype=np.float32)
            high[self.OBS["heading"]], high[self.OBS["position"]], high[self.OBS["action"]] = 1.0, reach, 1.0
            low = -high
            low[self.OBS["action"]] = 0.0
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
        reward = AREA_REWARD if self._explore() else 0.0
        self.last_action = action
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
        obs = np.zeros(self.OBS_SIZE, dtype=np.float32)
        turned = self.heading - self.start_heading
        obs[self.OBS["heading"]] = math.sin(turned), math.cos(turned)
        dx, dy = self.xy - self.start_xy
        c, s = math.cos(self.start_heading), math.sin(self.start_heading)
        obs[self.OBS["position"]] = c * dx + s * dy, -s * dx + c * dy  # ahead, left of the start heading
        obs[self.OBS["action"].start + (0 if self.last_action is None else self.last_action + 1)] = 1.0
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
        world = getattr(env, "unwrapped", env)
        if not isinstance(world, NavigationEnv):
            raise TypeError(f"ExplorerPlayer plays a NavigationEnv; got {type(world).__name__}")
        if world.plan is None:
            raise RuntimeError("reset the environment before asking the player to act")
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


def play_explorer(env, remember: bool = True, num_episodes: int = 10, seed: int = 0, horizon: int = 8) -> np.ndarray:
    """Returns of ``num_episodes`` episodes (env seeds seed, seed + 1, ...) of an :class:`ExplorerPlayer`."""
    returns = []
    for g in range(num_episodes):
        player = ExplorerPlayer(remember, horizon, seed=seed + g)
        env.reset(seed=seed + g)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(player.act(env))
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    return np.array(returns)


# -- pictures -------------------------------------------------------------------------------
def draw_plan(plan, path=None, heading: float | None = None, ax=None, starts: bool = True, title: str | None = None):
    """Draw a plan from above (walls grey), optionally a path (T, 2) of world positions and, if
    ``heading`` is given, the camera's rays from the path's last point. Needs matplotlib."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    plan = FloorPlan.load(plan) if isinstance(plan, str) else plan
    if ax is None:
        _, ax = plt.subplots(figsize=(0.5 * plan.size[0] + 1, 0.5 * plan.size[1] + 0.5))
    ax.imshow(plan.wall, cmap="Greys", vmin=0, vmax=2, extent=(0, plan.size[0], 0, plan.size[1]),
              origin="upper", interpolation="nearest")
    ax.add_collection(LineCollection(plan.segments.reshape(-1, 2, 2), colors="k", linewidths=1))
    if starts:
        ax.plot(*plan.starts.T, "x", color="tab:gray", ms=4, label="start cells")
    if path is not None:
        path = np.asarray(path, dtype=np.float64)  # (T, 2)
        ax.plot(*path.T, "-", color="tab:blue", lw=1.5, label="path")
        ax.plot(*path[0], "o", color="tab:green", ms=6, label="start")
        ax.plot(*path[-1], "s", color="tab:red", ms=6, label="end")
        if heading is not None:
            offsets = column_angles()
            reach = cast_rays(plan, path[-1], heading, planar=False)  # (R,)
            ends = path[-1] + reach[:, None] * np.stack([np.cos(heading + offsets), np.sin(heading + offsets)], 1)
            rays = np.stack([np.broadcast_to(path[-1], ends.shape), ends], 1)  # (R, 2, 2)
            ax.add_collection(LineCollection(rays, colors="tab:orange", linewidths=0.5, alpha=0.7))
    ax.set_xlim(0, plan.size[0])
    ax.set_ylim(0, plan.size[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title if title is not None else plan.name)
    return ax


# -- command line ---------------------------------------------------------------------------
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


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="python -m gcmlite.navigation", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    pre = sub.add_parser("pretrain-vae", help="collect random-walk images, train the VAE, write vae.pt and vae.json")
    pre.add_argument("--images", type=int, default=30_000, help="random-walk images over the training plans")
    pre.add_argument("--heldout", type=int, default=2_000, help="images over the test plans, for evaluation only")
    pre.add_argument("--epochs", type=int, default=8)
    pre.add_argument("--batch-size", type=int, default=128)
    pre.add_argument("--lr", type=float, default=1e-3)
    pre.add_argument("--seed", type=int, default=0)
    pre.add_argument("--threads", type=int, default=1, help="torch threads (fixed, for the same weights each run)")
    pre.add_argument("--out", default=str(VAE_PATH.parent), help="folder for vae.pt and vae.json")
    b = sub.add_parser("bench", help="env steps per second, with and without the encoder")
    b.add_argument("--steps", type=int, default=2000)
    b.add_argument("--threads", type=int, default=1, help="torch threads of the process (the encoder uses one)")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    if args.command == "bench":
        for observation, rate in bench(args.steps).items():
            print(f"{observation:>31}: {rate:6.0f} steps/s")
        return

    from .bench import git_revision

    t0 = time.perf_counter()
    images = random_walk_images(args.images, args.seed)
    heldout = random_walk_images(args.heldout, args.seed + 1, plans=plan_names("test")) if args.heldout else None
    collect_s = time.perf_counter() - t0
    print(f"collected {len(images)} training images ({collect_s:.1f} s)")
    log = lambda r: print(f"epoch {r['epoch']}: loss {r['loss']:.3f}  reconstruction {r['reconstruction']:.3f}  "  # noqa: E731
                          f"kl {r['kl']:.2f}  ({r['seconds']:.0f} s)")
    t1 = time.perf_counter()
    vae, history = pretrain_vae(images, args.epochs, args.seed, args.batch_size, args.lr, args.threads, log=log)
    train_s = time.perf_counter() - t1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(vae.state_dict(), out / "vae.pt")
    record = {
        "command": "python -m gcmlite.navigation " + " ".join(argv),
        "config": {"images": args.images, "heldout_images": args.heldout, "epochs": args.epochs,
                   "batch_size": args.batch_size, "lr": args.lr, "threads": args.threads,
                   "latent_size": vae.latent_size, "channels": list(vae.channels), "beta": vae.beta,
                   "train_plans": plan_names("train"), "test_plans": plan_names("test"),
                   "episode_steps": WALK_STEPS},
        "seed": args.seed,
        "git": git_revision(),
        "torch": torch.__version__,
        "seconds": {"collect": round(collect_s, 1), "train": round(train_s, 1)},
        "final": {"reconstruction": history[-1]["reconstruction"], "kl": history[-1]["kl"],
                  "loss": history[-1]["loss"]},
        "eval_train": evaluate_vae(vae, images[:5000]),
        "eval_heldout": evaluate_vae(vae, heldout) if heldout is not None else None,
        "history": history,
        "notes": "reconstruction: squared error summed over an image's 1024 pixels (depths scaled to [0, 1]); "
                 "kl: summed over the 64 latent dimensions; both averaged over images. final: the last "
                 "epoch's training means (sampled latents); eval_*: eval mode, decoding the latent mean.",
    }
    (out / "vae.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {out / 'vae.pt'} and {out / 'vae.json'} (training {train_s:.0f} s)")


if __name__ == "__main__":
    main()
