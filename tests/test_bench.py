"""The benchmark script runs and reports every ratio (timings are not asserted: see README)."""
import json

from gcmlite import bench


def test_bench_runs_and_writes_its_results(tmp_path):
    out = tmp_path / "bench.json"
    result = bench.main(["--quick", "--out", str(out), "--lengths", "20", "60"])
    saved = json.loads(out.read_text())
    assert saved["config"]["git"] and saved["config"]["threads"] == 1
    for key in ("cached_ratio_1000_over_10", "recompute_ratio_1000_over_10"):
        assert result["step_latency"][key] > 0
    assert result["gcm_vs_lstm"]["gcm_over_lstm"] > 0
    assert [r["T"] for r in saved["dense_vs_sparse"]["rows"]] == [20, 60]
