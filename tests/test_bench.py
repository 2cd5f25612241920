"""The benchmark script runs and reports every ratio (timings are not asserted: see README)."""
import json

from gcmlite import bench
from gcmlite.provenance import cpu_name


def test_bench_runs_and_writes_its_results(tmp_path):
    out = tmp_path / "bench.json"
    result = bench.main(["--quick", "--out", str(out), "--lengths", "20", "60"])
    saved = json.loads(out.read_text())
    assert saved["config"]["git"] and saved["config"]["threads"] == 1 and saved["config"]["cpu"] == cpu_name()
    for key in ("cached_ratio_1000_over_10", "recompute_ratio_1000_over_10"):
        assert result["step_latency"][key] > 0
    assert result["gcm_vs_lstm"]["gcm_over_lstm"] > 0
    assert [r["T"] for r in saved["dense_vs_sparse"]["rows"]] == [20, 60]
    assert set(result["gcm_vs_lstm"]["parts"]) == set(bench.core._PARTS) and result["gcm_vs_lstm"]["units_over_lstm"] > 0


def test_a_ppo_iteration_is_taken_apart_for_every_model_asked():
    from gcmlite.bench.training import ppo_parts
    result = ppo_parts(1, models=("mlp", "gcm"), stored=8)
    assert set(result["seconds"]) == {"mlp rollout", "mlp update", "gcm rollout", "gcm update"}
    assert result["iteration"]["gcm"] == result["seconds"]["gcm rollout"] + result["seconds"]["gcm update"]
    assert result["ratio_to_mlp"]["mlp"] == 1.0


def test_the_learned_prior_is_timed_alone_on_the_vertices_of_the_update(tmp_path):
    out = tmp_path / "learned.json"
    result = bench.main(["--learned", "--quick", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert set(saved["seconds"]) == {"gcml update", "learned prior alone", "gcm update"}
    assert result["prior_share_of_gcml"] == result["seconds"]["learned prior alone"] / result["seconds"]["gcml update"]
    assert 0 < saved["candidate_share_in_ppo"] < 0.5  # the prior's sparse case (LearnedPrior.gather_below)


# -- counting work: deterministic, so these are asserted exactly --------------------------------

import pytest
import torch

from gcmlite.memories import LSTM, GTrXL
from gcmlite.core.gcm import GCM
from gcmlite.core.learned import LearnedPrior
from gcmlite.core.priors import DensePrior, TemporalPrior


def _stored(model, t, features=4):
    torch.manual_seed(0)
    _, state = model(torch.randn(1, t, features))
    return state


def test_matmul_flops_of_a_linear_layer_is_two_per_multiply_add():
    layer = torch.nn.Linear(5, 7)
    assert bench.work(layer, torch.randn(3, 5)).flops == 2 * 3 * 5 * 7


def test_a_gcm_step_costs_both_weight_matrices_of_every_layer():
    # Eq. 3 per layer: W_1 z (root) and W_2 agg (neighbourhood), 2 * in * out flops each.
    gcm = GCM(4, 32, TemporalPrior((1, 2)))
    expected = 2 * (2 * 4 * 32) + 2 * (2 * 32 * 32)
    assert bench.work(gcm, torch.randn(1, 1, 4), _stored(gcm, 10)).flops == expected


def test_lstm_cell_step_flops_match_the_textbook_count():
    F, H = 4, 32
    assert bench.work(torch.nn.LSTMCell(F, H), torch.randn(1, F)).flops == 2 * 4 * H * (F + H)


@pytest.mark.parametrize("form", ["shifted", "sparse"])
def test_a_cached_gcm_step_does_the_same_work_whatever_the_past(form):
    gcm = GCM(4, 32, TemporalPrior((1, 2)), form=form)
    x = torch.randn(1, 1, 4)
    flops = {t: bench.work(gcm, x, _stored(gcm, t)).flops for t in (10, 100, 1000)}
    assert len(set(flops.values())) == 1, flops


def test_the_dense_form_and_recomputation_grow_with_the_past():
    gcm = GCM(4, 32, TemporalPrior((1, 2)), form="dense")
    x = torch.randn(1, 1, 4)
    step = [bench.work(gcm, x, _stored(gcm, t)).flops for t in (10, 100, 1000)]
    assert step[0] < step[1] < step[2]
    whole = [bench.work(gcm, torch.randn(1, t + 1, 4)).flops for t in (10, 100)]
    assert whole[1] > 9 * whole[0]


def test_the_learned_prior_scores_every_earlier_vertex():
    gcml = GCM(4, 32, LearnedPrior(32))
    x = torch.randn(1, 1, 4)
    small, large = (bench.work(gcml, x, _stored(gcml, t)).flops for t in (10, 1000))
    assert large > 50 * small


def test_a_parallel_gcm_pass_calls_as_many_operators_for_any_length():
    gcm = GCM(4, 32, TemporalPrior((1, 2)))
    ops = {T: bench.work(gcm, torch.randn(2, T, 4)).ops for T in (10, 100, 1000)}
    # The shortest pass has fewer outputs than gcmlite.core.fused.SMALL and takes torch.tanh,
    # one operator where the longer ones take three; beyond that the count does not change.
    assert ops[100] == ops[1000] and ops[10] < ops[100], ops


def test_a_loop_over_steps_calls_operators_in_proportion_to_its_length():
    cell = torch.nn.LSTMCell(4, 32)

    def loop(x):
        h = c = torch.zeros(x.shape[0], 32)
        for t in range(x.shape[1]):
            h, c = cell(x[:, t], (h, c))
        return h

    ops10, ops100 = (bench.work(loop, torch.randn(2, T, 4)).ops for T in (10, 100))
    assert ops100 > 9 * ops10


def test_state_bytes_counts_every_tensor_of_a_state():
    lstm = LSTM(4, 32)
    state = _stored(lstm, 10)
    assert bench.state_bytes(state) == 2 * 32 * 4  # h and c, float32
    gcm = GCM(4, 32, TemporalPrior((1, 2)))
    grown = bench.state_bytes(_stored(gcm, 100)) - bench.state_bytes(_stored(gcm, 10))
    assert grown == 90 * (4 + 32) * 4  # each vertex keeps o_i and z_i^1
    _, hc = torch.nn.LSTM(4, 32, batch_first=True)(torch.randn(3, 5, 4))
    assert bench.state_bytes(hc) == 2 * 3 * 32 * 4  # torch's (h, c) tuple


def test_state_bytes_of_a_bounded_memory_stops_growing():
    gtrxl = GTrXL(4, 32, memory_length=50)
    assert bench.state_bytes(_stored(gtrxl, 60)) == bench.state_bytes(_stored(gtrxl, 600))


def test_state_bytes_refuses_what_is_not_a_state():
    with pytest.raises(TypeError, match="state"):
        bench.state_bytes("not a state")
    with pytest.raises(TypeError, match="state"):
        bench.state_bytes(DensePrior())
