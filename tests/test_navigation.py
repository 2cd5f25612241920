"""The navigation world: plans, the camera, the rules, the observation, and the VAE."""
import math

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from gcmlite.worlds import navigation as nav
from gcmlite.worlds.navigation import FORWARD, LEFT, RIGHT, FloorPlan, NavigationEnv, cast_rays, depth_image
from gcmlite.worlds.navigation.vae import BetaVAE, evaluate_vae, pretrain_vae
from gcmlite.plots import draw_plan

# A 4 m x 3 m room (16 x 12 cells, the border is wall): floor from x = 0.25 to 3.75, y = 0.25 to 2.75.
ROOM = "\n".join(["#" * 16] + ["#" + "." * 14 + "#"] * 10 + ["#" * 16])


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """The encoder runs on one image at a time: one torch thread is fastest, and steady on a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def room():
    return FloorPlan.parse(ROOM, "room")


def env_at(xy, heading, plans=None, **kwargs):
    """An env whose episode starts at a known point and heading (depth observations unless asked)."""
    plans = plans or [room()]
    env = NavigationEnv(plans, **{"observation": "depth", **kwargs})
    env.reset(seed=0, options={"plan": plans[0].name if isinstance(plans[0], FloorPlan) else plans[0],
                               "position": xy, "heading": heading})
    return env


def connected(floor):
    """Whether the True cells of a (H, W) grid form one 4-connected region."""
    seen = np.zeros_like(floor)
    seen[tuple(np.argwhere(floor)[0])] = True
    while True:
        grown = seen.copy()
        grown[1:] |= seen[:-1]
        grown[:-1] |= seen[1:]
        grown[:, 1:] |= seen[:, :-1]
        grown[:, :-1] |= seen[:, 1:]
        grown &= floor
        if (grown == seen).all():
            return bool((seen == floor).all())
        seen = grown


# -- plans ----------------------------------------------------------------------------------
def test_shipped_plans():
    names = nav.plan_names()
    assert len(names) >= 4 and len(nav.plan_names("train")) >= 3 and nav.plan_names("test")
    grids = set()
    for name in names:
        plan = FloorPlan.load(name)
        assert 6 <= plan.size[0] <= 10 and 6 <= plan.size[1] <= 8, f"{name} is {plan.size} m"
        assert connected(~plan.wall), f"{name} has floor that the agent cannot reach"
        assert plan.free(plan.starts, nav.AGENT_RADIUS).all()
        grids.add(plan.wall.tobytes())
    assert len(grids) == len(names)


def test_wall_cells_merge_into_segments():
    segs = {tuple(s) for s in room().segments.round(6).tolist()}
    assert segs == {(0.25, 2.75, 0.25, 0.25), (3.75, 2.75, 3.75, 0.25),  # west, east
                    (0.25, 2.75, 3.75, 2.75), (0.25, 0.25, 3.75, 0.25)}  # north, south
    pillar = FloorPlan.parse("#####\n#...#\n#.#.#\n#...#\n#####")
    assert len(pillar.segments) == 8  # the outer room's 4 walls and the pillar's 4 faces


def test_free_points():
    plan = room()
    assert plan.free([1.0, 1.0]) and not plan.free([0.1, 1.0]) and not plan.free([-1.0, 1.0])
    assert plan.free([0.3, 1.0]) and not plan.free([0.3, 1.0], radius=0.1)  # 0.05 m from the west wall
    assert plan.free(np.array([[1.0, 1.0], [0.1, 1.0]])).tolist() == [True, False]


def test_the_path_must_be_clear_not_only_its_end():
    """A diagonal move grazing a wall corner: both ends are 0.124 m from the wall, the middle 0.05 m."""
    plan = FloorPlan.load("three_rooms")  # a wall stub ends in a corner at (3.0, 5.0)
    corner, along, side = np.array([3.0, 5.0]), np.array([1.0, 1.0]) / math.sqrt(2), np.array([1.0, -1.0]) / math.sqrt(2)
    a, b = corner + 0.05 * side - 0.125 * along, corner + 0.05 * side + 0.125 * along
    assert plan.free(a, 0.1) and plan.free(b, 0.1)
    assert not plan.clear_path(a, b, 0.1)
    assert plan.clear_path(a, b, 0.04)


# -- the camera -----------------------------------------------------------------------------
def test_rays_hit_a_known_wall():
    plan = room()
    d = cast_rays(plan, [1.25, 1.5], math.pi)  # facing west, the wall 1 m away
    assert d.shape == (32,)
    np.testing.assert_allclose(d, 1.0, atol=1e-9)  # planar depth: the same for every column
    euclid = cast_rays(plan, [1.25, 1.5], math.pi, planar=False)
    np.testing.assert_allclose(euclid, 1.0 / np.cos(nav.column_angles()), atol=1e-9)
    np.testing.assert_allclose(cast_rays(plan, [1.25, 1.0], math.pi / 2)[15:17], 1.75, atol=1e-9)  # north
    # facing 60 degrees, the left column looks north (1.77 m along its ray), the right one east (2.68 m)
    left, right = math.radians(60) + nav.column_angles()[[0, -1]]
    d = cast_rays(plan, [1.25, 1.0], math.radians(60), planar=False)
    np.testing.assert_allclose([d[0], d[-1]], [1.75 / math.sin(left), 2.5 / math.cos(right)], atol=1e-9)


def test_columns_are_those_of_a_pinhole_camera():
    u = np.tan(nav.column_angles())  # (32,) positions on the image plane, left first
    np.testing.assert_allclose(np.diff(u), np.diff(u)[0])  # evenly spaced on the plane
    np.testing.assert_allclose(u[[0, -1]], [31 / 32 * math.tan(math.radians(39.5)), -31 / 32 * math.tan(math.radians(39.5))])


def test_distances_are_clipped():
    plan = room()
    near = cast_rays(plan, [0.4, 1.0], math.pi)  # 0.15 m from the west wall
    np.testing.assert_array_equal(near, 0.5)
    far = cast_rays(FloorPlan.load("corridor"), [0.5, 3.0], 0.0)  # 9.25 m down the hall
    assert far.max() == 5.0 and far.min() >= 0.5
    d = cast_rays(FloorPlan.load("ring"), [5.0, 6.0], 2.0)
    assert d.min() >= 0.5 and d.max() <= 5.0


def wall_rows(image, column=16):
    """Rows of a column showing a wall: all of them hold the column's middle (horizon) value."""
    return int(np.isclose(image[:, column], image[15, column]).sum())


def test_depth_image():
    rng = np.random.default_rng(0)
    image = depth_image(rng.uniform(0.3, 7.0, 32))
    assert image.shape == (32, 32) and image.dtype == np.float32
    assert 0.0 <= image.min() and image.max() <= 1.0
    near, mid, far = (wall_rows(depth_image(np.full(32, d))) for d in (1.0, 3.0, 4.5))
    assert near == 32 > mid > far  # nearer walls look taller
    # a wall 3 m away, focal length 16 / tan(39.5 deg) = 19.4 px, camera 1.25 m below the ceiling
    # and above the floor: it covers the rows within 1.25 * 19.4 / 3 = 8.1 px of the horizon
    assert mid == 16
    far_image = depth_image(np.full(32, 4.5))
    np.testing.assert_allclose(far_image[15], (4.5 - 0.5) / 4.5, rtol=1e-6)
    assert far_image[-1, 16] < far_image[15, 16]  # the floor at the bottom is nearer than the wall
    assert depth_image(np.full((5, 32), 2.0)).shape == (5, 32, 32)  # batched


# -- the rules ------------------------------------------------------------------------------
def test_walls_stop_the_agent():
    env = env_at([0.55, 1.0], math.pi)  # 0.3 m from the west wall: one step would end 0.05 m from it
    _, reward, _, _, info = env.step(FORWARD)
    np.testing.assert_array_equal(info["position"], [0.55, 1.0])
    assert info["collided"] and reward == 0.0
    env = env_at([1.0, 1.0], math.pi)
    _, _, _, _, info = env.step(FORWARD)
    np.testing.assert_allclose(info["position"], [0.75, 1.0], atol=1e-12)
    assert not info["collided"]


def test_turns_are_30_degrees():
    env = env_at([1.0, 1.0], 0.1)
    obs, _, _, _, info = env.step(LEFT)
    assert info["heading"] == pytest.approx(0.1 + math.pi / 6, abs=1e-12)
    env.step(RIGHT)
    _, _, _, _, info = env.step(RIGHT)
    assert info["heading"] == pytest.approx(0.1 - math.pi / 6 + 2 * math.pi, abs=1e-12)
    np.testing.assert_array_equal(info["position"], [1.0, 1.0])


def test_exploration_reward():
    env = env_at([1.5, 1.0], 0.0)
    turn = [LEFT] * 6  # half a turn
    actions = [FORWARD] + turn + [FORWARD] + turn + [FORWARD] + [LEFT] * 3 + [FORWARD]
    rewards = [env.step(a)[1] for a in actions]
    # 0.25 m east: new; turning: nothing; back to the start, then east again: both seen;
    # a quarter turn and 0.25 m north: 0.25 m from the first spot, 0.35 m from the start: new
    assert rewards == [0.01] + [0.0] * 6 + [0.0] + [0.0] * 6 + [0.0] + [0.0] * 3 + [0.01]


def test_the_area_radius_decides_what_is_new():
    env = env_at([1.0, 1.0], 0.0, area_radius=0.3)
    assert [env.step(FORWARD)[1] for _ in range(3)] == [0.0, 0.01, 0.0]  # 0.25, 0.5 (new), 0.75 m


# -- the observation ------------------------------------------------------------------------
def test_observation_layout():
    layout = NavigationEnv.OBS
    parts = sorted(layout.values(), key=lambda s: s.start)
    assert parts[0].start == 0 and parts[-1].stop == NavigationEnv.OBS_SIZE == 72
    assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))
    assert {k: s.stop - s.start for k, s in layout.items()} == {"heading": 2, "position": 2, "action": 4, "latent": 64}
    env = env_at([1.0, 1.0], 2.0, observation="latent", plans=[room()])
    assert env.layout == layout and env.observation_space.shape == (72,)


def test_heading_and_position_are_in_the_start_frame():
    env = NavigationEnv([room()])
    obs, _ = env.reset(seed=0, options={"plan": "room", "position": [1.0, 1.0], "heading": 2.0})
    P = NavigationEnv.OBS
    np.testing.assert_array_equal(obs[P["heading"]], [0.0, 1.0])
    np.testing.assert_array_equal(obs[P["position"]], [0.0, 0.0])
    np.testing.assert_array_equal(obs[P["action"]], [1, 0, 0, 0])  # no previous action
    obs = env.step(LEFT)[0]
    np.testing.assert_allclose(obs[P["heading"]], [0.5, math.sqrt(3) / 2], atol=1e-6)
    np.testing.assert_array_equal(obs[P["action"]], [0, 1, 0, 0])
    env.reset(seed=0, options={"plan": "room", "position": [1.0, 1.0], "heading": 2.0})
    for a in (FORWARD, LEFT, LEFT, LEFT, FORWARD):  # ahead 0.25, a quarter turn left, 0.25
        obs = env.step(a)[0]
    np.testing.assert_allclose(obs[P["position"]], [0.25, 0.25], atol=1e-6)
    np.testing.assert_array_equal(obs[P["action"]], [0, 0, 0, 1])


def test_latent_is_the_vae_mean_of_the_depth_image():
    vae = nav.load_vae()
    env = NavigationEnv([room()], encoder=vae)
    obs, _ = env.reset(seed=1)
    with torch.inference_mode():
        z = vae.encode(torch.from_numpy(env.depth())[None])[0].numpy()
    np.testing.assert_allclose(obs[NavigationEnv.OBS["latent"]], z, atol=1e-6)


def test_depth_is_the_image_of_the_current_pose():
    env = NavigationEnv([room()], observation="depth")
    image, _ = env.reset(seed=3)
    for action in (FORWARD, LEFT, FORWARD, FORWARD, RIGHT):
        expected = depth_image(cast_rays(env.plan, env.xy, env.heading))
        np.testing.assert_array_equal(env.depth(), expected)
        np.testing.assert_array_equal(image, expected)
        env.depth()[:] = 0.0  # a copy: writing to it changes nothing
        np.testing.assert_array_equal(env.depth(), expected)
        image = env.step(action)[0]
    env.xy = env.xy + [0.3, 0.0]  # a pose set by hand is rendered anew
    np.testing.assert_array_equal(env.depth(), depth_image(cast_rays(env.plan, env.xy, env.heading)))


def test_the_encoder_runs_on_one_thread_and_restores_the_count():
    seen = []

    def encoder(images):
        seen.append(torch.get_num_threads())
        return torch.zeros(len(images), 64)

    torch.set_num_threads(2)
    try:
        env = NavigationEnv([room()], encoder=encoder)
        env.reset(seed=0)
        env.step(FORWARD)
        assert seen[-2:] == [1, 1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_encode_each_gives_every_image_the_bits_it_gets_alone():
    vae = nav.load_vae()
    images = torch.from_numpy(nav.random_walk_images(40, seed=3))[:, None]
    with torch.inference_mode():
        alone = torch.cat([vae.encode(images[i:i + 1]) for i in range(len(images))])
        for size in (1, 3, 8, 40):
            together = torch.cat([vae.encode_each(images[i:i + size]) for i in range(0, len(images), size)])
            assert torch.equal(together, alone), size


def vector_runs(vector, num_envs=4, steps=60, seed=0):
    """Observations, rewards, flags and final observations of a vector env under fixed random actions."""
    fns = [lambda: gymnasium.make(nav.NAVIGATION, episode_steps=20) for _ in range(num_envs)]
    vec = vector(fns, autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP)
    obs, _ = vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = vec.step(rng.integers(3, size=num_envs))
        final = [info["final_obs"][i] for i in np.nonzero(terminated | truncated)[0]]
        out += [obs, reward, terminated, truncated, *final]
    return out


def test_the_vector_env_gives_what_one_env_at_a_time_gives():
    batched, one_by_one = vector_runs(nav.NavigationVectorEnv), vector_runs(gymnasium.vector.SyncVectorEnv)
    assert len(batched) == len(one_by_one) > 4 * 60  # episodes of 20 steps: final observations are compared too
    for a, b in zip(batched, one_by_one):
        np.testing.assert_array_equal(a, b)
    assert np.abs(batched[0][:, NavigationEnv.OBS["latent"]]).max() > 0.1  # the latents are there


def test_ppo_steps_navigation_with_the_vector_env():
    from gcmlite.rl import PPOConfig, make_envs
    assert isinstance(make_envs(PPOConfig(env_id=nav.NAVIGATION, num_envs=2)), nav.NavigationVectorEnv)
    assert type(make_envs(PPOConfig(num_envs=2))) is gymnasium.vector.SyncVectorEnv


def test_the_vector_env_wants_latent_navigation_envs():
    with pytest.raises(ValueError, match="latent"):
        nav.NavigationVectorEnv([lambda: NavigationEnv(observation="depth")])
    with pytest.raises(ValueError, match="NavigationEnv"):
        nav.NavigationVectorEnv([lambda: gymnasium.make("CartPole-v1")])
    with pytest.raises(ValueError, match="one encoder"):
        nav.NavigationVectorEnv([lambda: NavigationEnv(), lambda: NavigationEnv(encoder=BetaVAE())])


@pytest.mark.parametrize("observation", ["latent", "depth"])
def test_env_checker(observation):
    env = gymnasium.make(nav.NAVIGATION, observation=observation)
    check_env(env.unwrapped, skip_render_check=True)


def test_episodes_last_episode_steps():
    env = NavigationEnv(observation="depth", episode_steps=20)
    env.reset(seed=0)
    truncated = [env.step(FORWARD)[3] for _ in range(20)]
    assert truncated == [False] * 19 + [True]


def test_same_seed_same_episode():
    def episode(seed):
        env = NavigationEnv(nav.plan_names())
        obs, info = env.reset(seed=seed)
        actions = np.random.default_rng(0).integers(3, size=40)
        out = [(obs, 0.0, info["position"])]
        for a in actions:
            obs, reward, _, _, info = env.step(a)
            out.append((obs, reward, info["position"]))
        return out

    a, b, c = episode(5), episode(5), episode(6)
    for (oa, ra, pa), (ob, rb, pb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(pa, pb)
        assert ra == rb
    assert any(not np.array_equal(oa, oc) for (oa, _, _), (oc, _, _) in zip(a, c))


# -- bad input ------------------------------------------------------------------------------
def test_unknown_plan():
    with pytest.raises(ValueError, match="unknown floor plan 'nowhere'; known plans: corridor"):
        FloorPlan.load("nowhere")
    with pytest.raises(ValueError, match="unknown floor plan 'nowhere'"):
        NavigationEnv(["three_rooms", "nowhere"], observation="depth")


@pytest.mark.parametrize("text, message", [
    ("#####\n#...#\n#..#\n#####", r"line 3: 4 cells, but the first grid row has 5"),
    ("#####\n#.x.#\n#####", r"line 2, column 3: unknown cell 'x'"),
    ("#####\n#....\n#####", r"line 2, column 5: the border must be wall"),
    ("; split: train\n###\n###\n###", r"has no floor cell"),
    ("; split: holdout\n###\n#.#\n###", r"unknown split 'holdout'"),
    ("#.#", r"at least 3 x 3 cells"),
])
def test_malformed_plans(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        FloorPlan.read(path)


@pytest.mark.parametrize("action", [3, -1, 1.0, "2", None])
def test_invalid_actions(action):
    env = env_at([1.0, 1.0], 0.0)
    with pytest.raises(ValueError, match=r"invalid action .*; choose 0 \(turn left\), 1 \(turn right\) or 2"):
        env.step(action)


def test_bad_options():
    with pytest.raises(ValueError, match="unknown observation 'rgb'"):
        NavigationEnv(observation="rgb")
    with pytest.raises(ValueError, match=r"must map images .* to latents \(B, 64\); it gave \(1, 8\)"):
        NavigationEnv([room()], encoder=lambda x: torch.zeros(len(x), 8))
    env = NavigationEnv([room()], observation="depth")
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(FORWARD)
    with pytest.raises(ValueError, match="is not a free point"):
        env.reset(options={"position": [0.1, 1.0]})
    with pytest.raises(ValueError, match=r"unknown reset options \['start'\]"):
        env.reset(options={"start": [1.0, 1.0]})
    with pytest.raises(ValueError, match="not one of this env's plans"):
        env.reset(options={"plan": "corridor"})


# -- the VAE --------------------------------------------------------------------------------
def test_vae_shapes():
    vae = BetaVAE().eval()
    for images in (torch.rand(5, 32, 32), torch.rand(5, 1, 32, 32)):
        assert vae.encode(images).shape == (5, 64)
        recon, mean, logvar = vae(images)
        assert recon.shape == images.shape and mean.shape == logvar.shape == (5, 64)
        assert 0 <= recon.min() and recon.max() <= 1
    with pytest.raises(ValueError, match=r"shape \(B, 32, 32\) or \(B, 1, 32, 32\); got \(5, 16, 16\)"):
        vae.encode(torch.rand(5, 16, 16))


def test_pretraining_is_deterministic():
    images = nav.random_walk_images(96, seed=0)
    assert images.shape == (96, 32, 32) and images.dtype == np.float32
    np.testing.assert_array_equal(images, nav.random_walk_images(96, seed=0))
    a, history = pretrain_vae(images, epochs=1, seed=0, batch_size=32)
    b, _ = pretrain_vae(images, epochs=1, seed=0, batch_size=32)
    c, _ = pretrain_vae(images, epochs=1, seed=1, batch_size=32)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    assert set(history[0]) >= {"loss", "reconstruction", "kl"} and not a.training


def test_the_shipped_vae_reconstructs_a_held_out_plan():
    images = nav.random_walk_images(256, seed=3, plans=nav.plan_names("test"))
    assert evaluate_vae(nav.load_vae(), images)["pixel_rmse"] < 0.05


def test_draw_plan():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax = draw_plan("three_rooms", [[1.0, 1.0], [1.25, 1.0], [1.5, 1.25]], heading=0.5)
    assert len(ax.lines) == 4 and len(ax.collections) == 2  # starts, path, start, end; walls, rays
    plt.close(ax.figure)


def test_loading_the_vae_leaves_torchs_random_state_alone():
    """Otherwise a run's numbers would depend on whether the VAE was loaded before in the process."""
    nav.env._load_vae.cache_clear()
    before = torch.random.get_rng_state()
    nav.load_vae()
    assert torch.equal(before, torch.random.get_rng_state())


# -- the scripted explorer: what a memory of places is worth -----------------------------------

from gcmlite.worlds.navigation import ExplorerPlayer, play_explorer


def _blind_env(**kwargs):
    return nav.NavigationEnv(encoder=lambda images: torch.zeros(len(images), nav.LATENT_SIZE), **kwargs)


def test_explorer_acts_with_valid_actions_and_never_walks_into_walls_on_purpose():
    env = _blind_env(episode_steps=64)
    env.reset(seed=0)
    player = ExplorerPlayer(remember=True, seed=0)
    for _ in range(64):
        action = player.act(env)
        assert action in (nav.LEFT, nav.RIGHT, nav.FORWARD)
        _, _, _, _, info = env.step(action)
        assert not info["collided"]  # it only steps forward where its lookahead found room


def test_explorer_is_deterministic_given_its_seed():
    a = play_explorer(_blind_env(episode_steps=64), remember=True, num_episodes=2, seed=3)
    b = play_explorer(_blind_env(episode_steps=64), remember=True, num_episodes=2, seed=3)
    assert np.array_equal(a, b)


def test_remembering_where_it_was_paid_is_worth_more_than_forgetting():
    env = _blind_env(episode_steps=256)
    remembering = play_explorer(env, remember=True, num_episodes=4, seed=0)
    forgetting = play_explorer(env, remember=False, num_episodes=4, seed=0)
    assert remembering.mean() > forgetting.mean() + 0.2


def test_explorer_refuses_an_env_that_is_not_navigation():
    import gymnasium
    with pytest.raises(TypeError, match="NavigationEnv"):
        ExplorerPlayer().act(gymnasium.make("CartPole-v1"))


def test_clear_paths_to_many_targets_agree_with_one_at_a_time():
    rng = np.random.default_rng(0)
    for name in nav.plan_names():
        plan = FloorPlan.load(name)
        for _ in range(20):
            a = rng.uniform(0, plan.size)
            targets = a + rng.normal(0, 1.0, (30, 2))
            expected = [plan.clear_path(a, b, nav.AGENT_RADIUS) for b in targets]
            assert plan.clear_paths(a, targets, nav.AGENT_RADIUS).tolist() == expected
    with pytest.raises(ValueError, match="targets"):
        plan.clear_paths(a, targets[0])


def test_one_move_in_floats_agrees_with_the_vectorised_rule():
    """clear_path (plain floats, far walls skipped) answers as clear_paths does, on env-like moves:
    0.25 m steps from points near the start cells, many of them touching or crossing walls."""
    rng = np.random.default_rng(1)
    answers = []
    for name in nav.plan_names():
        plan = FloorPlan.load(name)
        for _ in range(600):
            a = plan.starts[rng.integers(len(plan.starts))] + rng.uniform(-0.9, 0.9, 2)
            heading = rng.uniform(0, 2 * math.pi)
            b = a + nav.STEP * np.array([math.cos(heading), math.sin(heading)])
            radius = float(rng.choice([0.0, nav.AGENT_RADIUS, 0.2]))
            answers.append((plan.clear_path(a, b, radius), bool(plan.clear_paths(a, b[None], radius)[0])))
    one, many = np.array(answers).T
    assert (one == many).all(), f"{(one != many).sum()} of {len(one)} moves disagree"
    assert one.sum() > 100 and (~one).sum() > 100  # both kinds of move were tried
    with pytest.raises(ValueError, match="shape"):
        plan.clear_path([1.0, 1.0, 0.0], [1.2, 1.0])


def test_bench_measures_every_way_of_stepping():
    rates = nav.bench(steps=8, num_envs=2)
    assert list(rates) == ["depth", "latent", "2 x latent, SyncVectorEnv", "2 x latent, NavigationVectorEnv"]
    assert all(r > 0 for r in rates.values())


def test_encode_each_wants_eval_mode():
    with pytest.raises(RuntimeError, match="eval mode"):
        BetaVAE().train().encode_each(torch.zeros(2, 32, 32))


def test_revisit_cost_charges_forward_steps_that_find_nothing_new():
    env = env_at([1.5, 1.0], 0.0, revisit_cost=0.01)
    turn = [LEFT] * 6  # half a turn
    actions = [FORWARD] + turn + [FORWARD, FORWARD] + [LEFT] * 3
    rewards = [env.step(a)[1] for a in actions]
    # new ground pays; turning is free; back onto the start, then onto new ground west of it
    assert rewards == [0.01] + [0.0] * 6 + [-0.01, 0.01] + [0.0] * 3
    env = env_at([0.55, 1.0], math.pi, revisit_cost=0.01)  # facing the west wall, 0.3 m from it
    assert env.step(FORWARD)[1] == -0.01  # a bump is a forward step that finds nothing new
    with pytest.raises(ValueError, match="revisit_cost must be >= 0"):
        NavigationEnv([room()], observation="depth", revisit_cost=-0.01)


def test_feel_bumps_adds_what_the_agent_felt_to_the_observation():
    plain = env_at([0.55, 1.0], math.pi, observation="latent")
    assert "bumped" not in plain.layout and plain.observation_space.shape == (72,)
    env = env_at([0.55, 1.0], math.pi, observation="latent", feel_bumps=True)
    assert env.layout["bumped"] == slice(72, 73) and env.observation_space.shape == (73,)
    assert env.layout["latent"] == NavigationEnv.OBS["latent"]
    felt = [env.step(a)[0][72] for a in (FORWARD, FORWARD, LEFT, RIGHT, RIGHT)]
    assert felt == [1.0, 1.0, 0.0, 0.0, 0.0]
    check_env(env.unwrapped, skip_render_check=True)
    with pytest.raises(ValueError, match="feel_bumps needs latent observations"):
        NavigationEnv([room()], observation="depth", feel_bumps=True)


def test_evaluation_episodes_can_give_every_plan_its_turn():
    """The env draws each episode's plan at random; with each_plan=True episode g plays plan
    g mod the number of plans, so a mean over the episodes weighs every plan the same."""
    env = NavigationEnv(observation="depth")
    names = [p.name for p in env.plans]
    assert nav.plan_in_turn(env, 5) == {"plan": names[5 % len(names)]}
    fair = nav.play(env, lambda s: nav.RandomPlayer(s), 2 * len(names), seed=3, each_plan=True)
    assert list(fair["plan"]) == names * 2
    drawn = nav.play(env, lambda s: nav.RandomPlayer(s), 2 * len(names), seed=3)
    expected = []
    for g in range(2 * len(names)):
        env.reset(seed=3 + g)
        expected.append(env.plan.name)
    assert list(drawn["plan"]) == expected and expected != names * 2  # these seeds draw unevenly


def test_labelled_walks_label_every_free_forward_move_by_whether_it_paid():
    zeros = lambda images: torch.zeros(len(images), nav.LATENT_SIZE)  # noqa: E731
    walker = NavigationEnv(encoder=zeros, episode_steps=30)
    obs, paid = nav.labelled_walks(walker, 3, seed=4)
    assert obs.shape == (3, 30, 72) and paid.shape == (3, 30) and paid.dtype == torch.int64
    rng, again = np.random.default_rng(4), NavigationEnv(encoder=zeros, episode_steps=30)
    for g in range(3):
        again.reset(seed=4 + g)
        for t in range(30):
            action = int(rng.integers(3))
            o, reward, _, _, info = again.step(action)
            assert np.array_equal(obs[g, t].numpy(), o)
            free = action == FORWARD and not info["collided"]
            assert paid[g, t] == (int(reward > 0) if free else -100)
    assert set(paid.unique().tolist()) == {-100, 0, 1}
    # with an encoder: the latents of a walker that encodes every image itself
    vae = nav.load_vae()
    coded, paid_coded = nav.labelled_walks(walker, 2, seed=4, encoder=vae)
    seeing, _ = nav.labelled_walks(NavigationEnv(encoder=vae, episode_steps=30), 2, seed=4)
    assert torch.equal(coded, seeing) and torch.equal(paid_coded, paid[:2])
    with pytest.raises(ValueError, match="num must be >= 1"):
        nav.labelled_walks(walker, 0)


def test_the_ahead_prior_links_the_place_a_forward_step_would_reach():
    """gcm_prior="ahead": the spatial prior around the point one step ahead, in the start frame
    the observation gives (position ahead/left of the start, heading as sin and cos of the
    angle turned); the agent keeps the heading unnormalised, as it does the position."""
    from gcmlite.rl import PPOConfig, make_agent
    env = env_at([1.5, 1.0], 0.3, observation="latent")
    # two steps, then half a turn on the spot: the last observation faces the first's place
    x = torch.tensor(np.stack([env.step(a)[0] for a in [FORWARD, FORWARD] + [LEFT] * 6]))[None]
    agent = make_agent(PPOConfig(memory="gcm", gcm_prior="ahead", spatial_radius=0.1), env)
    e = agent.memory.edges(agent.normalize(x))
    assert list(zip(e.query.tolist(), e.key.tolist())) == [(7, 0)]
    heading = env.layout["heading"]
    assert agent.obs_norm.keep[heading].all()
    plain = make_agent(PPOConfig(memory="gcm", gcm_prior="spatial"), env)
    assert not plain.obs_norm.keep[heading].any()


@pytest.mark.parametrize("step", [0.0, -0.25, float("nan"), float("inf")])
def test_the_ahead_prior_refuses_a_step_that_is_not_a_positive_distance(step):
    from gcmlite.rl import PPOConfig, make_agent
    env = env_at([1.5, 1.0], 0.3, observation="latent")
    with pytest.raises(ValueError, match="ahead_step must be a finite distance > 0"):
        make_agent(PPOConfig(memory="gcm", gcm_prior="ahead", ahead_step=step), env)
