"""The experiment runner: scales, run lists, the command line's filters, summaries."""
import math

import pytest

from gcmlite import experiments as ex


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
    monkeypatch.setattr(ex, "run_all", lambda configs, folder, workers, skip_existing: seen.extend(configs))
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
