"""The claims files: current with the results files, and verdicts that follow the runs."""
import json

import pytest

from gcmlite.experiments import claims
from gcmlite.provenance import DATA


def test_the_claims_files_are_what_the_results_files_give_today():
    for name, compute in claims.CLAIMS.items():
        stored = claims.load_claims(name)
        assert stored == claims.as_json(compute(DATA)), (
            f"data/claims/{name}.json is stale: run `python -m gcmlite.experiments.claims {name}`")
        assert all(c["verdict"] in ("holds", "fails", "open") for c in stored["claims"])


def fake_run(folder, memory, seed, returns):
    """A results file whose return_100 follows ``returns``, one iteration per 1000 steps."""
    folder.mkdir(parents=True, exist_ok=True)
    metrics = [{"env_steps": 1000 * (k + 1), "return_100": r} for k, r in enumerate(returns)]
    result = {"config": {"memory": memory, "seed": seed, "extra": {}}, "metrics": metrics}
    (folder / f"{memory}_seed{seed}.json").write_text(json.dumps(result))


def fake_data(tmp_path, solvers, models=("gcm", "mlp", "lstm", "gru", "gtrxl", "gcml", "dnc")):
    (tmp_path / "floors").mkdir(parents=True)
    (tmp_path / "floors" / "cartpole.json").write_text(json.dumps(
        {"players": {"memoryless": {"mean": 42.0}, "perfect": {"mean": 200.0}}}))
    for m in models:
        for s in (0, 1, 2):
            fake_run(tmp_path / "cartpole", m, s, [50.0] * 5 + ([199.0] * 10 if m in solvers else [60.0] * 10))
    for m in ("gcm", "lstm"):
        for s in (0, 1, 2):
            fake_run(tmp_path / "cartpole_harness" / "legacy", m, s, [42.0] * 15)
    return tmp_path


def verdicts(data):
    return {c["claim"]: c["verdict"] for c in claims.cartpole_claims(data)["claims"]}


def test_only_gcm_holds_when_gcm_alone_solves_every_seed(tmp_path):
    v = verdicts(fake_data(tmp_path, {"gcm"}))
    assert v["only GCM reliably reaches 195"] == "holds"
    assert v["the LSTM does not reliably reach 195"] == "holds"
    assert v["the LSTM works nearly as well as GCM"] == "fails"
    assert v["memory matters: the MLP is the lower bound"] == "holds"


def test_only_gcm_fails_once_another_model_solves_and_waits_for_missing_models(tmp_path):
    assert verdicts(fake_data(tmp_path / "a", {"gcm", "lstm"}))["only GCM reliably reaches 195"] == "fails"
    partial = fake_data(tmp_path / "b", {"gcm"}, models=("gcm", "mlp", "lstm"))
    assert verdicts(partial)["only GCM reliably reaches 195"] == "open"


def test_a_missing_claims_file_names_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="python -m gcmlite.experiments.claims cartpole"):
        claims.load_claims("cartpole", tmp_path)


def test_pairs_read_by_the_strict_test():
    finals = {"a": [3.0, 4.0, 5.0], "b": [0.0, 1.0, 2.0], "c": [2.5, 6.0, 7.0], "d": [9.0]}
    assert claims.clearly_above(finals["a"], finals["b"]) and not claims.clearly_above(finals["c"], finals["a"])
    assert [claims.compare(finals["a"], finals[x]) for x in ("b", "c", "d")] == ["above", "overlaps", "below"]
    assert claims.pairs_verdict(finals, [("a", "b")], 3) == "holds"
    assert claims.pairs_verdict(finals, [("a", "b"), ("c", "a")], 3) == "fails"  # c's worst seed is below a's best
    assert claims.pairs_verdict(finals, [("a", "b"), ("d", "a")], 3) == "open"  # d has one seed of three
    assert claims.pairs_verdict(finals, [("d", "a"), ("c", "a")], 3) == "fails"  # a known no decides


def fake_navigation(tmp_path, folder, finals, sizes=(8, 16, 32)):
    (tmp_path / "floors").mkdir(parents=True, exist_ok=True)
    players = {"memoryless": {"mean": 1.0}, "perfect": {"mean": 2.0}}
    (tmp_path / "floors" / "navigation.json").write_text(json.dumps({"navigation": {"players": players},
                                                                    "places": {"players": players}}))
    for z in sizes:
        for m, value in finals.items():
            for s in (0, 1, 2):
                fake_run(tmp_path / folder / f"z{z}", m, s, [value + 0.01 * s] * 12)
    return tmp_path


def test_navigation_claims_follow_the_runs(tmp_path):
    from gcmlite.experiments import NAVIGATION

    finals = {m: 1.0 for m in NAVIGATION["book"]["models"]}
    finals.update(gcm_spatial=1.8, gcm_dense=1.0, gcm_empty=1.0)
    c = {k["claim"]: k for k in claims.navigation_claims(fake_navigation(tmp_path, "navigation", finals))["claims"]}
    assert c["the spatial prior performs best"]["verdict"] == "holds"
    assert c["GCM beats the other memory models"]["verdict"] == "holds"
    assert c["the dense prior does about as badly as the empty one"]["verdict"] == "holds"
    assert set(c["the spatial prior performs best"]["by_size"]) == {"8", "16", "32"}
    finals.update(gcm_dense=1.5)  # now dense ends clearly above empty, at every size
    c = {k["claim"]: k for k in claims.navigation_claims(fake_navigation(tmp_path / "b", "navigation", finals))["claims"]}
    dense = c["the dense prior does about as badly as the empty one"]
    assert dense["verdict"] == "fails"
    # a failed claim's cause begins with the pairs that decide it
    assert dense["cause"].startswith("|z| = 8: gcm_dense (1.51) clearly above gcm_empty (1.01); |z| = 16: ")
    finals.update(gcm_spatial=1.0)  # the spatial GCM now level with every prior: many pairs decide
    c = {k["claim"]: k for k in claims.navigation_claims(fake_navigation(tmp_path / "c", "navigation", finals))["claims"]}
    best = c["the spatial prior performs best"]
    assert best["verdict"] == "fails" and best["cause"].count("not clearly above") == 3
    assert "; and 15 more pairs. A walker without memory" in best["cause"]  # 6 priors x 3 sizes


def test_places_claims_wait_for_their_seeds(tmp_path):
    data = fake_navigation(tmp_path, "places", {"gcm_spatial": 1.8, "gcm_temporal": 1.0, "mlp": 0.5, "lstm": 1.0},
                           sizes=(32,))
    c = {k["claim"]: k for k in claims.places_claims(data)["claims"]}
    best = c["the spatial prior performs best"]
    assert best["verdict"] == "open" and "gcm_empty" in best["cause"]  # the other priors are not run
    assert c["GCM beats the other memory models"]["by_size"] == {"8": "open", "16": "open", "32": "open"}
    table = claims.places_claims(data)["sizes"]["32"]
    assert table["floor"] == 1.0 and table["models"]["gcm_spatial"]["gap"] == pytest.approx(0.81)


def test_concentration_claims_read_each_number_of_cards_against_its_own_floor(tmp_path):
    from gcmlite.experiments import CONCENTRATION

    (tmp_path / "floors").mkdir(parents=True)
    (tmp_path / "floors" / "concentration.json").write_text(json.dumps(
        {f"n{n}": {"players": {"memoryless": {"mean": 0.1 * k}, "perfect": {"mean": 1.0}}}
         for k, n in enumerate((8, 10, 12), start=1)}))
    finals = {m: 0.4 for m in CONCENTRATION["book"]["models"]}
    finals.update(gcm_identity=0.9, mlp=0.05)
    for n in (8, 10, 12):
        for m, value in finals.items():
            for s in (0, 1, 2):
                fake_run(tmp_path / "concentration" / f"n{n}", m, s, [value + 0.01 * s] * 12)
    result = claims.concentration_claims(tmp_path)
    c = {k["claim"]: k["verdict"] for k in result["claims"]}
    assert c["GCM with the identity prior beats every other model"] == "holds"
    assert c["memory matters: every memory above the MLP"] == "holds"
    assert [result["sizes"][n]["floor"] for n in ("8", "10", "12")] == pytest.approx([0.1, 0.2, 0.3])
    assert result["sizes"]["12"]["models"]["gcm_identity"]["gap"] == pytest.approx((0.91 - 0.3) / 0.7)
    legacy = claims.concentration_claims(tmp_path, folder="concentration_legacy")  # no runs there: all open
    assert {k["verdict"] for k in legacy["claims"]} == {"open"} and "first harness" in legacy["title"]


def test_concentration_causes_say_what_each_model_keeps_with_its_memory_emptied(tmp_path):
    from gcmlite.experiments import CONCENTRATION

    (tmp_path / "floors").mkdir(parents=True)
    (tmp_path / "floors" / "concentration.json").write_text(json.dumps(
        {f"n{n}": {"players": {"memoryless": {"mean": 0.2}, "perfect": {"mean": 1.0}}} for n in (8, 10, 12)}))
    for m in CONCENTRATION["book"]["models"]:
        for s in (0, 1, 2):
            fake_run(tmp_path / "concentration" / "n8", m, s, [0.5 + 0.01 * s] * 12)
    assert "emptied" not in claims.concentration_claims(tmp_path)["claims"][0]["cause"]  # not played yet
    played = {"concentration/n8/gcm_identity_seed0": (0.8, 0.2), "concentration/n8/gcm_temporal_seed0": (0.5, 0.25),
              "concentration/n8/lstm_seed0": (0.5, 0.4), "concentration/n8/lstm_seed1": (0.0, 0.0),  # collapsed
              "concentration/n8/mlp_seed0": (0.25, 0.25),
              "concentration_legacy/n8/gtrxl_seed0": (0.5, 0.1)}  # another folder's agent
    (tmp_path / "behaviour").mkdir()
    (tmp_path / "behaviour" / "concentration.json").write_text(json.dumps({"agents": {
        k: {"memory": {"return": a}, "forget": {"return": b}} for k, (a, b) in played.items()}}))
    cause = claims.concentration_claims(tmp_path)["claims"][0]["cause"]
    assert cause.endswith("; with their memory emptied before every step, GCMs keep 25% to 50% of their return, "
                          "LSTMs 80% to 80%"), cause
