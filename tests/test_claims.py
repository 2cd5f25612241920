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
