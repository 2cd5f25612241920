"""The navigation experiment's world (the paper's experiment 3): explore floor plans by depth image.

    import gcmlite.worlds, gymnasium
    env = gymnasium.make("gcmlite/Navigation-v0")                       # latent observations
    env = gymnasium.make("gcmlite/Navigation-v0", observation="depth")  # 32x32 depth images
    python -m gcmlite.worlds.navigation pretrain-vae    # writes data/navigation/vae.pt and vae.json
    python -m gcmlite.worlds.navigation bench           # env steps per second

The paper's agent walks through a 3D building in the Habitat simulator and is paid for
exploring it: 0.01 for each new area of radius 0.2 m it reaches. Each step it sees a 32x32
depth image (79 degree field of view, depths clipped to [0.5, 5] m), compressed to a 64-d
latent by a pretrained beta-VAE (:mod:`gcmlite.worlds.navigation.vae`), along with its heading and position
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
of a step's cost (``python -m gcmlite.worlds.navigation bench`` measures it). Several envs stepped
together by a :class:`NavigationVectorEnv` (what PPO uses) encode their images in one batch
instead, with the same results.

The true world position and heading, the plan's name and whether the move was blocked are in
``info``. With ``observation="depth"`` the observation is the (32, 32) image instead.

The package's modules, by concern: ``plans`` (floor plans and their geometry), ``camera`` (rays
and depth images), ``vae`` (the image encoder), ``env`` (the environment and its vector form),
``explorer`` (random walks and the scripted explorer), ``__main__`` (the command line).
"""
from .camera import (CAMERA_HEIGHT, FOV_DEG, MAX_DEPTH, MIN_DEPTH, NUM_RAYS, WALL_HEIGHT, cast_rays,
                     column_angles, depth_image)
from .env import (AGENT_RADIUS, AREA_RADIUS, AREA_REWARD, EPISODE_STEPS, FORWARD, LATENT_BOUND, LEFT, NAVIGATION,
                  RIGHT, STEP, TURN, VAE_PATH, NavigationEnv, NavigationVectorEnv, bench, load_vae)
from .explorer import (WALK_STEPS, ExplorerPlayer, RandomPlayer, ReactivePlayer, labelled_walks, plan_in_turn, play,
                       play_explorer, random_walk_images)
from .plans import CELL, PLANS, FloorPlan, plan_names
from .vae import IMAGE_SIZE, LATENT_SIZE, BetaVAE

__all__ = [
    "FloorPlan", "plan_names", "cast_rays", "column_angles", "depth_image", "NavigationEnv", "NAVIGATION",
    "random_walk_images", "labelled_walks", "load_vae", "EPISODE_STEPS", "ExplorerPlayer", "play_explorer",
    "ReactivePlayer", "RandomPlayer", "play", "plan_in_turn", "NavigationVectorEnv", "BetaVAE", "bench", "LEFT", "RIGHT",
    "FORWARD", "NUM_RAYS", "FOV_DEG", "CAMERA_HEIGHT",
    "WALL_HEIGHT", "MIN_DEPTH", "MAX_DEPTH", "AGENT_RADIUS", "AREA_RADIUS", "AREA_REWARD", "STEP", "TURN",
    "LATENT_BOUND", "LATENT_SIZE", "IMAGE_SIZE", "VAE_PATH", "WALK_STEPS", "CELL", "PLANS",
]



