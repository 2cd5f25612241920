"""The experiment runner: scales, run lists, the command line's filters, summaries."""
import math

import pytest

from gcmlite import experiments as ex
from gcmlite.rl import PPOConfig


def test_book_scale_run_lists():
    assert len(ex.cartpole_runs("book")) == 7 * 3
    conc = ex.concentration_runs("book")
    assert len(conc) == 3 * 7 * 3
    assert {ex.label(c): c.gcm_aggregation for c in conc if c.memory == "gcm"} == {
        "gcm_identity": "sum", "gcm_temporal": "sum", "gcm_identity_mean": "mean"}
    nav = ex.navigation_runs("book")
    assert len(nav) == 3 * 11 * 3 and {c.gcm_aggregation for c in nav if c.memory == "gcm"} == {"mean"}
    flat = [c for c in nav if ex.label(c) == "gcm_flatglobal"]
    assert all(c.gcm_graph_layers == 1 and c.spatial_radius == 2 * ex.NAV_RADIUS for c in flat)
    radius = {ex.label(c): c.spatial_radius for c in nav if c.gcm_prior == "spatial" and c.gcm_graph_layers is None}
    assert radius == {"gcm_spatial": ex.NAV_RADIUS, "gcm_spatial_1m": 1.0}
    assert ex.NAV_RADIUS == 0.25  # one forward step, as in the paper's experiment code
    assert {ex.run_path(c, ex.DATA).parent.name for c in nav} == {"z8", "z16", "z32"}


def test_the_command_line_runs_only_what_it_is_asked(monkeypatch):
    seen = []
    monkeypatch.setattr(ex.runner, "run_all", lambda configs, folder, workers, skip_existing: seen.extend(configs))
    monkeypatch.setenv("GCMLITE_SCALE", "book")
    ex.main(["navigation", "--only", "gcm_spatial,gcm_empty", "--folders", "z16", "--seeds", "0"])
    assert sorted(ex.label(c) for c in seen) == ["gcm_empty", "gcm_spatial"]
    assert {c.hidden_size for c in seen} == {16} and {c.seed for c in seen} == {0}


def test_unknown_scale(monkeypatch):
    monkeypatch.setenv("GCMLITE_SCALE", "huge")
    with pytest.raises(ValueError, match="GCMLITE_SCALE"):
        ex.scale()


def test_steps_to_reach_and_band():
    rows = [{"env_steps": s, "return_100": r} for s, r in [(10, None), (20, 100.0), (30, 195.0), (40, 150.0)]]
    assert ex.steps_to_reach({"metrics": rows}) == 30
    assert ex.steps_to_reach({"metrics": rows[:2]}) == math.inf
    steps, mean, low, high = ex.confidence_band([{"metrics": rows[1:]}, {"metrics": rows[1:]}])
    assert list(steps) == [20, 30, 40] and mean[1] == 195.0 and low[1] == high[1] == 195.0


def test_a_runs_final_return_is_the_mean_of_its_last_iterations():
    rows = [{"env_steps": k, "return_100": None if k < 3 else float(k)} for k in range(30)]
    assert ex.FINAL_ITERATIONS == 10 and ex.final_return({"metrics": rows}) == pytest.approx(24.5)
    assert ex.final_return({"metrics": rows[:5]}) != ex.final_return({"metrics": rows[:5]})  # NaN: not all defined


def test_seeds_beyond_the_scales_and_stability(monkeypatch):
    seen = []
    monkeypatch.setattr(ex.runner, "run_all", lambda configs, folder, workers, skip_existing: seen.extend(configs))
    monkeypatch.setenv("GCMLITE_SCALE", "book")
    ex.main(["cartpole", "--only", "gcm,lstm", "--seeds", "3,4,5"])
    assert sorted((c.memory, c.seed) for c in seen) == [(m, s) for m in ("gcm", "lstm") for s in (3, 4, 5)]
    rows = [{"env_steps": s, "return_100": r} for s, r in enumerate([100.0, 196.0, 189.0, 195.0, 191.0])]
    assert ex.stability({"metrics": rows}) == 0.75
    assert math.isnan(ex.stability({"metrics": rows[:1]}))


def test_the_paper_scale_trains_with_the_papers_settings():
    """GCMLITE_SCALE=paper takes the paper's appendix table value for value (batch 4000 and
    its minibatches as environments), not only its budget; the other scales keep gcmlite's."""
    cart = ex.cartpole_runs("paper")[0]
    assert (cart.learning_rate, cart.gamma, cart.gae_lambda, cart.vf_coef, cart.update_epochs) == (5e-5, 0.99, 1.0, 1e-5, 30)
    assert cart.num_envs * cart.num_steps == 4000 and cart.replay == "segment" and not cart.obs_norm
    conc = ex.concentration_runs("paper")[0]
    assert (conc.learning_rate, conc.vf_coef, conc.num_minibatches, conc.replay) == (3e-4, 1.0, 1, "episode")
    assert conc.num_envs * conc.num_steps == 4000
    nav = ex.navigation_runs("paper")[0]
    assert (nav.learning_rate, nav.ent_coef, nav.max_grad_norm, nav.num_envs * nav.num_steps) == (0.005, 0.001, 40.0, 1024)
    book = ex.cartpole_runs("book")[0]
    assert book.learning_rate == PPOConfig().learning_rate and book.obs_norm
    assert {c.replay for c in ex.concentration_runs("book") + ex.navigation_runs("quick")} == {"episode"}


def test_stability_probes_retrain_the_worst_runs_and_a_fully_observed_ceiling():
    runs = ex.cartpole_stability_runs("book")
    paths = {str(ex.run_path(c, ex.DATA).relative_to(ex.DATA)): c for c in runs}
    assert len(paths) == 3 + 3 + 5 * 4
    ceiling = [c for c in runs if c.extra["subdir"] == "ceiling"]
    assert {(c.memory, c.env_id, c.seed) for c in ceiling} == {("mlp", "CartPole-v0", s) for s in (0, 1, 2)}
    for c in runs:  # every variant differs from the defaults only in the fields it names
        fields = ex.STABILITY_VARIANTS[c.extra["subdir"]]
        assert all(getattr(c, k) == v for k, v in fields.items())
        assert c.env_id == ("CartPole-v0" if ex.label(c) == "mlp_full" else "gcmlite/StatelessCartPole-v0")
    assert paths["kl_stop_episode/lstm_seed1.json"].replay == "episode"


def test_places_runs_train_in_the_places_world_where_they_decide_a_claim():
    runs = ex.places_runs("book")
    assert all(c.env_kwargs == ex.PLACES_WORLD and c.extra["experiment"] == "places" for c in runs)
    by_size = {z: {ex.label(c) for c in runs if c.hidden_size == z} for z in (8, 16, 32)}
    assert by_size[8] == by_size[16] == set(ex.sweeps.PLACES_CORE) < by_size[32]
    assert len(runs) == 3 * (len(by_size[32]) + 2 * len(ex.sweeps.PLACES_CORE))
    learned = {ex.label(c): c.learned_obs for c in runs if c.gcm_prior == "learned"}
    assert learned == {"gcm_learned": True, "gcm_learned_time": False}
    assert {c.spatial_radius for c in runs if c.gcm_prior == "spatial" and ex.label(c) == "gcm_spatial"} == {
        ex.NAV_RADIUS}
    paths = {ex.run_path(c, ex.DATA).relative_to(ex.DATA) for c in runs}
    assert len(paths) == len(runs)  # one file per run


def test_places_harness_probes_differ_from_the_defaults_only_where_they_say():
    import json

    from gcmlite.experiments import sweeps

    runs = ex.places_harness_runs("book")
    assert len(runs) == len(sweeps.PLACES_HARNESS_VARIANTS) * 5 * 3
    assert {c.extra["subdir"] for c in runs} == set(sweeps.PLACES_HARNESS_VARIANTS)
    defaults = {(ex.label(c), c.seed): c for c in runs if c.extra["subdir"] == "defaults"}
    # the book's PPO defaults, in the places world, at 500k steps
    base = ex.sweeps.navigation_base("book", env_kwargs=dict(ex.PLACES_WORLD))
    for (m, seed), c in defaults.items():
        assert c.total_steps == 500_000 and c.hidden_size == 32
        assert all(getattr(c, k) == getattr(base, k) for k in ("gamma", "gae_lambda", "num_steps",
                                                               "update_epochs", "num_minibatches"))
        assert all(getattr(c, k) == v for k, v in sweeps.PLACES_MODELS[m].items())
    for c in runs:
        fields = sweeps.PLACES_HARNESS_VARIANTS[c.extra["subdir"]]
        twin = defaults[(ex.label(c), c.seed)]
        same = {k: v for k, v in vars(twin).items() if k not in fields and k != "extra"}
        assert {k: getattr(c, k) for k in same} == same  # everything else as in the defaults
        assert all(getattr(c, k) == v for k, v in fields.items())
    # the warm start clones the floor's player as the floors file chose it
    floor = json.loads((ex.DATA / "floors" / "navigation.json").read_text())["places"]["reactive"]
    assert sweeps.PLACES_REACTIVE == floor


def test_the_places_sweep_is_the_batch_probe_for_2m_steps():
    """The places sweep's |z| = 32 runs are the harness probe "batch" at 2M steps: the files the
    probe "batch_2m" wrote are the sweep's, and its taught probe differs from it only in its loss."""
    from dataclasses import replace

    from gcmlite.experiments import sweeps

    probes = {(c.extra["subdir"], ex.label(c), c.seed): c for c in ex.places_harness_runs("book")}
    sweep = [c for c in ex.places_runs("book") if c.hidden_size == 32]
    assert all(c.total_steps == 2_000_000 for c in ex.places_runs("book"))
    checked = 0
    for c in sweep:
        for variant, extra_fields in (("batch", {"total_steps": 2_000_000}),
                                      ("batch_2m_aux", {"reward_aux": 0.0})):
            probe = probes.get((variant, ex.label(c), c.seed))
            if probe is not None:
                assert replace(probe, **extra_fields, extra=c.extra) == c
                checked += 1
    assert checked == 2 * 5 * 3  # every model of the probes, at every seed, in both probes
    assert sweeps.PLACES_SWEEP == sweeps.PLACES_BATCH


def test_concentration_harness_probes_differ_from_the_sweep_only_in_their_variant():
    from gcmlite.experiments import sweeps

    sweep = {(ex.label(c), c.env_kwargs["num_cards"], c.seed): c for c in ex.concentration_runs("book")}
    runs = ex.concentration_harness_runs("book")
    assert len(runs) == 3 * 4 * 3 and {c.extra["subdir"] for c in runs} == {"horizon_n8", "budget_2m_n8",
                                                                           "budget_2m_n10"}
    for c in runs:
        twin = sweep[(ex.label(c), c.env_kwargs["num_cards"], c.seed)]
        variant = c.extra["subdir"].rsplit("_n", 1)[0]
        fields = sweeps.CONCENTRATION_HARNESS_VARIANTS[variant]
        if variant == "horizon":
            assert (c.gamma, c.gae_lambda) == (0.99, 1.0) == (ex.PAPER_PPO["concentration"]["gamma"],
                                                               ex.PAPER_PPO["concentration"]["gae_lambda"])
        else:  # twice the sweep's budget
            assert c.total_steps == 2 * twin.total_steps == 2_000_000
        assert {k: getattr(c, k) for k in fields} == fields
        same = {k: v for k, v in vars(twin).items() if k not in fields and k != "extra"}
        assert {k: getattr(c, k) for k in same} == same


def test_the_revision_is_dirty_when_code_changes_not_when_data_does(tmp_path):
    import subprocess

    from gcmlite.provenance import git_revision

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "data").mkdir()
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "data" / "run.json").write_text("{}\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    clean = git_revision(tmp_path)
    assert clean and not clean.endswith("-dirty")
    (tmp_path / "data" / "run.json").write_text('{"return": 1}\n')  # a run wrote its results
    assert git_revision(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_revision(tmp_path) == clean + "-dirty"


def test_plot_curves_draws_every_model_once_and_the_reference_lines():
    import matplotlib

    matplotlib.use("Agg")
    from gcmlite.plots import plot_curves

    def run(values):
        return {"metrics": [{"env_steps": 100 * (i + 1), "return_100": v} for i, v in enumerate(values)]}

    runs = {8: {"a": [run([0.1, 0.2]), run([0.2, 0.3])], "b": [run([0.5, 0.6])]}, 10: {"a": [run([0.1, 0.1])]},
            12: {}}
    refs = {8: [(0.25, ":", "floor")], 10: [(0.3, ":", "floor"), (1.0, "--", "ceiling")]}
    fig = plot_curves(runs, ["a", "b"], refs, lambda n: f"n = {n}", ylim=(0, 1))
    assert len(fig.axes) == 2  # the empty folder gets no panel
    assert [t.get_text() for t in fig.legends[0].texts] == ["a (2)", "b (1)", "floor", "ceiling"]
    assert [ax.get_title() for ax in fig.axes] == ["n = 8", "n = 10"]
    assert plot_curves({8: {}}, ["a"], {}, str) is None


def test_the_ahead_prior_looks_a_step_ahead_within_the_rewards_radius():
    from gcmlite.experiments import sweeps
    from gcmlite.worlds.navigation import env as nav_env
    ahead = sweeps.PLACES_MODELS["gcm_ahead"]
    assert ahead["spatial_radius"] == nav_env.AREA_RADIUS < nav_env.STEP
    from gcmlite.rl import PPOConfig
    assert PPOConfig().ahead_step == nav_env.STEP
