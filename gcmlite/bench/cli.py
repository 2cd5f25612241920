"""The benchmarks' command line (``python -m gcmlite.bench``), and the report of a results file."""
from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import torch

from ..provenance import cpu_name, git_revision
from . import __doc__ as DOC
from .training import learned_update_parts, ppo_parts, ppo_throughput, update_cost
from .core import FEATURES, HIDDEN, acting, compile_check, dense_vs_sparse, gcm_vs_lstm, step_latency


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=DOC, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats: a smoke run, noisier")
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: least noisy)")
    parser.add_argument("--ppo", action="store_true",
                        help="instead: PPO training throughput of every memory model on stateless CartPole")
    parser.add_argument("--models", default="mlp,lstm,gru,gtrxl,dnc,gcm,gcml",
                        help="with --ppo: the memory models to time (comma-separated; mlp is the reference)")
    parser.add_argument("--steps", type=int, default=10_240, help="with --ppo: environment steps per timed run")
    parser.add_argument("--update", action="store_true",
                        help="instead: one PPO update of GCM and the LSTM, truncated segments against whole episodes")
    parser.add_argument("--learned", action="store_true",
                        help="instead: where GCML's update goes (the learned prior alone against the rest)")
    parser.add_argument("--lengths", type=int, nargs="+", default=[25, 50, 100, 200, 1000, 5000],
                        help="episode lengths T for the dense/sparse sweep")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.ppo:
        return _main_ppo(args)
    if args.update:
        return _main_update(args)
    if args.learned:
        return _main_learned(args)
    repeats = 5 if args.quick else 25
    result = {
        "step_latency": step_latency(repeats),
        "gcm_vs_lstm": gcm_vs_lstm(repeats),
        "gcm_vs_lstm_long": gcm_vs_lstm(max(3, repeats // 5), T=1000),
        "acting": acting(3 if args.quick else 15, lengths=(16, 4096) if args.quick else (16, 4096, 100_000)),
        "compile": compile_check(repeats=3 if args.quick else 15),
        "dense_vs_sparse": dense_vs_sparse(repeats, tuple(args.lengths)),
        "config": {"hidden": HIDDEN, "features": FEATURES, "repeats": repeats, "threads": args.threads,
                   "torch": torch.__version__, "python": platform.python_version(),
                   "machine": platform.machine(), "cpu": cpu_name(), "git": git_revision()},
    }
    report(result)
    return _write(result, args.out)


def report(result: dict) -> None:
    """Print the core benchmark's results (a dict from ``main``, or its JSON file, read back)."""
    cfg = result["config"]
    s, c, a = result["step_latency"], result["gcm_vs_lstm"], result["acting"]
    print(f"GCM with the temporal prior {{t-1, t-2}}, |z| = {cfg['hidden']}, on {cfg['cpu']}, {cfg['threads']} thread(s)")
    print("1. step latency, one row (median seconds per step)")
    for name, sec in s["seconds"].items():
        print(f"   {name:<18} {sec * 1e6:9.1f} us")
    print(f"   cached    t=1000 / t=10: {s['cached_ratio_1000_over_10']:.2f}   (target <= 1.5)")
    print(f"   recompute t=1000 / t=10: {s['recompute_ratio_1000_over_10']:.2f}")
    print("2. forward + backward from a given output gradient (GCM's fused training pass;")
    print("   unfused: the same layers through autograd; with loss: a mean-square loss on top)")
    for r, target in ((c, 0.4), (result["gcm_vs_lstm_long"], 0.25)):
        t = r["seconds"]
        print(f"   B={r['B']}, T={r['T']:>4}: GCM {t['gcm'] * 1e3:7.2f} ms, unfused {t['gcm unfused'] * 1e3:7.2f} ms, "
              f"LSTM {t['lstm'] * 1e3:7.2f} ms;  GCM / LSTM = {r['gcm_over_lstm']:.2f} (target <= {target}), "
              f"unfused / LSTM = {r['unfused_over_lstm']:.2f}")
        if "with_loss" in r:  # files written before the loss-free timing have only the loss's
            w = r["with_loss"]
            print(f"   {'':14}with loss: GCM {t['gcm with loss'] * 1e3:7.2f} ms, LSTM {t['lstm with loss'] * 1e3:7.2f} ms;"
                  f"  GCM / LSTM = {w['gcm_over_lstm']:.2f}, unfused / LSTM = {w['unfused_over_lstm']:.2f}")
        if "parts" in r:
            print(f"   {'':14}as shares of GCM's pass: " + ", ".join(f"{k} {v:.2f}" for k, v in r["parts"].items()))
        if "units_over_lstm" in r:
            print(f"   {'':14}the layers' products and activations alone / LSTM = {r['units_over_lstm']:.2f}"
                  " (the floor of this design)")
    print(f"3. acting, batch {a['batch']}, autograd off (median per step over {a['steps']} steps)")
    for name, sec in a["seconds"].items():
        print(f"   {name:<18} {sec * 1e6:9.1f} us")
    for k, v in a["growth"].items():
        print(f"   GCM {k}: {v:.2f}   (target <= 1.2)")
    print(f"   reference DenseGCM (graph of {a['graph_size']}) / GCM at t={a['lengths'][0]}: "
          f"{a['reference_over_gcm']:.2f}   (target >= 1.5; beliefs agree to {a['reference_max_difference']:.1e})")
    print(f"   operators per step: {a['ops_per_step']}; elements written per step: {a['written_per_step']}")
    print(f"   state bytes: {a['state_bytes']}")
    k = result["compile"]
    print(f"4. torch.compile(gcm, fullgraph=True), whole episodes from an empty memory: {k['fullgraph']}")
    if "compiled_over_eager" in k:
        t = k["seconds"]
        print(f"   fwd+bwd B=32, T=200: compiled {t['compiled'] * 1e3:.2f} ms, eager {t['eager'] * 1e3:.2f} ms;"
              f"  compiled / eager = {k['compiled_over_eager']:.2f}")
    print(f"   with an episode start inside the segment, torch._dynamo.explain: {k['graphs']} graphs, "
          f"{k['graph_breaks']} breaks")
    for b in k["breaks"]:
        print(f"     {b['where']}: {b['reason']}")
    print("5. GCM forward over one episode, temporal {t-1, t-2}, in each neighbourhood form")
    for r in result["dense_vs_sparse"]["rows"]:
        print(f"   T={r['T']:>5}  B*T*M={r['entries']:>9}  dense {r['dense'] * 1e3:8.2f} ms  "
              f"sparse {r['sparse'] * 1e3:8.2f} ms  shifted {r['shifted'] * 1e3:8.2f} ms  "
              f"dense/sparse {r['dense_over_sparse']:6.2f}")
    print(f"   form='auto': shifted for temporal priors; for other bounded priors sparse from "
          f"B*T*M >= {result['dense_vs_sparse']['sparse_from']}, dense below")


def _provenance(args) -> dict:
    return {"hidden": HIDDEN, "threads": args.threads, "torch": torch.__version__, "machine": platform.machine(),
            "cpu": cpu_name(), "git": git_revision()}


def _write(result: dict, out: str | None) -> dict:
    """Write ``result`` as JSON to ``out`` (if given) and return it."""
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {out}")
    return result


def _main_ppo(args) -> dict:
    models = tuple(args.models.split(","))
    if "mlp" not in models:
        raise SystemExit("--models must include mlp, the reference of every ratio")
    result = ppo_throughput(1 if args.quick else 3, 2_560 if args.quick else args.steps, models)
    result["config"] = _provenance(args)
    print("PPO training throughput, stateless CartPole, |z| = 32 (median env steps per second)")
    harnesses = result["harnesses"]
    print("   " + " " * 6 + "".join(f"{h:>26}" for h in harnesses))
    for m in result["steps_per_second"]:
        cells = "".join(f"{r['steps_per_second'][m]:12.0f} steps/s {r['ratio_to_mlp'][m]:5.2f} x" for r in harnesses.values())
        print(f"   {m:<6}{cells}")
    for h, r in harnesses.items():
        q = r["ratio_to_mlp"]
        if {"gcm", "lstm"} <= set(q):  # the targets' two ratios, when both models were timed
            print(f"   {h}: GCM / MLP = {q['gcm']:.2f} (target >= 0.8); GCM / LSTM = {q['gcm'] / q['lstm']:.2f} (target > 1)")
        if "gcml" in q:
            print(f"   {h}: GCML / MLP = {q['gcml']:.2f} (target >= 0.5)")
    return _write(result, args.out)


def _main_update(args) -> dict:
    result = update_cost(3 if args.quick else 15)
    result["config"] = _provenance(args)
    n, e, s = result["num_envs"], result["epochs"], result["segment"]
    print(f"4. one PPO update ({e} gradient steps, {n} rows), stateless CartPole, |z| = 32 (median seconds)")
    print(f"   {'':6} {'segment of ' + str(s):>16} {'episode of ' + str(result['episode']):>16}   episode / segment")
    for m, ratio in result["episode_over_segment"].items():
        t = result["seconds"]
        print(f"   {m:<6} {t[m + ' segment'] * 1e3:13.1f} ms {t[m + ' episode'] * 1e3:13.1f} ms   {ratio:6.2f}")
    r = result["lstm_over_gcm"]
    print(f"   LSTM / GCM: {r['segment']:.2f} on segments, {r['episode']:.2f} on whole episodes")
    parts = ppo_parts(3 if args.quick else 15)
    result["ppo_parts"] = parts
    print("   a PPO iteration taken apart (median ms): rollout of 8 x 32 steps + update = iteration")
    for m, it in parts["iteration"].items():
        t = parts["seconds"]
        print(f"   {m:<6} {t[m + ' rollout'] * 1e3:7.1f} + {t[m + ' update'] * 1e3:7.1f} = {it * 1e3:7.1f} ms"
              f"   MLP / it = {parts['ratio_to_mlp'][m]:.2f}")
    return _write(result, args.out)


def _main_learned(args) -> dict:
    result = learned_update_parts(3 if args.quick else 15, share_iterations=5 if args.quick else 20)
    result["config"] = _provenance(args)
    t = result["seconds"]
    print(f"5. one PPO update ({result['epochs']} gradient steps, {result['num_envs']} rows, a segment of "
          f"{result['segment']} after {result['stored']} stored steps), |z| = 32 (median seconds)")
    for name, sec in t.items():
        print(f"   {name:<20} {sec * 1e3:9.1f} ms")
    print(f"   the learned prior alone: {result['prior_share_of_gcml']:.2f} of GCML's update; GCML / GCM = "
          f"{result['gcml_over_gcm']:.2f}, and {result['gcml_without_prior_over_gcm']:.2f} without the prior's part")
    print(f"   here every pair is a candidate; in PPO's replays on CartPole "
          f"{result['candidate_share_in_ppo']:.2f} are, and the prior scores those alone")
    return _write(result, args.out)
