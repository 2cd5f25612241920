"""Benchmarks of the core, printed as ratios measured side by side in one run.

    python -m gcmlite.bench                 # all three, writes data/bench_core.json
    python -m gcmlite.bench --quick         # fewer repeats (a smoke run)
    python -m gcmlite.bench --ppo           # PPO training throughput of every memory model
    python -m gcmlite.bench --update        # one PPO update: truncated segments against whole episodes

1. Step latency of GCM (temporal prior {t-1, t-2}, |z| = 32) with t = 1000 stored vertices
   divided by t = 10, against the same ratio for a memory that recomputes the whole graph
   each step (as a GNN without cached embeddings must).
2. Forward + backward over B = 32 episodes of T = 200, |z| = 32: GCM (temporal {t-1, t-2})
   time divided by ``torch.nn.LSTM`` of the same hidden size.
3. Dense against sparse (and shifted) GCM over T in {50, 200, 1000, 5000} (one episode,
   temporal prior): where the crossover lies, which sets ``gcmlite.gcm.SPARSE_FROM`` for
   ``form="auto"``.

The machine is shared and noisy: every comparison interleaves its contenders, repeats, and
reports medians. Timings are wall-clock, on one thread unless ``--threads`` says otherwise.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import time
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path

import torch
import torch.utils._pytree as pytree
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from .gcm import GCM, SPARSE_FROM
from .priors import TemporalPrior

HIDDEN = 32
FEATURES = 4


# -- counting work: exact and the same on every machine ------------------------------------------

@dataclass(frozen=True)
class Work:
    """What one call did, counted rather than timed.

    Attributes:
        flops: floating-point operations of its matrix products (2 per multiply-add), as
            ``torch.utils.flop_counter`` counts them. Element-wise work (activations,
            gathers, sums over a neighbourhood) is not included.
        ops: how many aten operators it called: each is at least one kernel launch, so this
            is the fixed per-call overhead, and, for a loop, its sequential depth.
        written: how many tensor elements those operators wrote (the outputs of every
            operator that is not a view): a step that copies its memory writes as many
            elements as the memory holds.
    """

    flops: int
    ops: int
    written: int = 0


class _OpCounter(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.calls = self.written = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.calls += 1
        out = func(*args, **(kwargs or {}))
        if not func.is_view:
            for t in pytree.tree_leaves(out):
                if isinstance(t, torch.Tensor):
                    self.written += t.numel()
        return out


def _inplace_addmm_flops(self_shape, a_shape, b_shape, *args, out_shape=None, **kwargs) -> int:
    return 2 * a_shape[0] * a_shape[1] * b_shape[1]  # GraphConv adds W_2 agg in place


def work(fn, *args, **kwargs) -> Work:
    """Count the matrix-product flops and operator calls of ``fn(*args, **kwargs)`` (no grad)."""
    counter = _OpCounter()
    flops = FlopCounterMode(display=False, custom_mapping={torch.ops.aten.addmm_: _inplace_addmm_flops})
    with torch.no_grad(), flops, counter:
        fn(*args, **kwargs)
    return Work(int(flops.get_total_flops()), counter.calls, counter.written)


def state_bytes(state) -> int:
    """Bytes held by a memory state (a GCM's :class:`GraphState` or a baseline's state)."""
    if not is_dataclass(state) or isinstance(state, type):  # GraphState and the baselines' states are dataclasses
        raise TypeError(f"state_bytes needs a memory state (GraphState or a baseline's state); "
                        f"got {type(state).__name__}")

    def size(value) -> int:
        if isinstance(value, torch.Tensor):
            return value.numel() * value.element_size()
        if isinstance(value, (tuple, list)):
            return sum(size(v) for v in value)
        raise TypeError(f"state field of type {type(value).__name__} is not a tensor")

    return sum(size(getattr(state, f.name)) for f in fields(state))


def median_times(fns: dict, repeats: int, inner: int = 1) -> dict:
    """Run each function ``inner`` times per round, rounds interleaved; median seconds per call."""
    for fn in fns.values():  # warm up
        fn()
    samples = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(inner):
                fn()
            samples[name].append((time.perf_counter() - t0) / inner)
    return {name: statistics.median(s) for name, s in samples.items()}


def step_latency(repeats: int) -> dict:
    torch.manual_seed(0)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    x1 = torch.randn(1, 1, FEATURES)
    fns = {}
    with torch.inference_mode():
        for t in (10, 1000):
            history = torch.randn(1, t, FEATURES)
            _, state = gcm(history)
            fns[f"cached t={t}"] = lambda s=state: gcm(x1, s)
            whole = torch.cat([history, x1], dim=1)
            fns[f"recompute t={t}"] = lambda w=whole: gcm(w)
        times = median_times(fns, repeats, inner=20)
    return {
        "seconds": times,
        "cached_ratio_1000_over_10": times["cached t=1000"] / times["cached t=10"],
        "recompute_ratio_1000_over_10": times["recompute t=1000"] / times["recompute t=10"],
    }


def gcm_vs_lstm(repeats: int) -> dict:
    torch.manual_seed(0)
    B, T = 32, 200
    x = torch.randn(B, T, FEATURES)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    lstm = torch.nn.LSTM(FEATURES, HIDDEN, batch_first=True)

    def run_gcm():
        y, _ = gcm(x)
        y.square().mean().backward()

    def run_lstm():
        y, _ = lstm(x)
        y.square().mean().backward()

    times = median_times({"gcm": run_gcm, "lstm": run_lstm}, repeats)
    return {"seconds": times, "gcm_over_lstm": times["gcm"] / times["lstm"]}


def dense_vs_sparse(repeats: int, lengths=(50, 200, 1000, 5000)) -> dict:
    """GCM forward over one episode of length T in each neighbourhood form (same weights)."""
    torch.manual_seed(0)
    rows = []
    for T in lengths:
        models = {form: GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)), form=form) for form in ("dense", "sparse", "shifted")}
        for m in models.values():
            m.load_state_dict(models["dense"].state_dict())
        x = torch.randn(1, T, FEATURES)
        with torch.inference_mode():
            times = median_times({form: (lambda m=m: m(x)) for form, m in models.items()},
                                 max(3, repeats // (1 + T // 1000)))
        rows.append({"T": T, "entries": T * T, **times, "dense_over_sparse": times["dense"] / times["sparse"]})
    return {"rows": rows, "sparse_from": SPARSE_FROM}


def ppo_throughput(repeats: int, steps: int = 10_240, models=("mlp", "lstm", "gru", "gtrxl", "dnc", "gcm", "gcml"),
                   harnesses=("defaults", "legacy")) -> dict:
    """Environment steps per second of the whole PPO loop on stateless CartPole, |z| = 32,
    for each memory model and each harness of ``gcmlite.experiments.HARNESS_VARIANTS`` (today's
    defaults, and the legacy harness the first book-scale runs used); rounds interleave all of
    them; medians over rounds."""
    from .experiments import HARNESS_VARIANTS  # needs gymnasium: imported only for this benchmark
    from .ppo import PPOConfig, train

    samples = {(h, m): [] for h in harnesses for m in models}
    for r in range(repeats):
        for h, m in samples:
            config = PPOConfig(memory=m, total_steps=steps, seed=r, progress=False, threads=torch.get_num_threads(),
                               **HARNESS_VARIANTS[h])
            rows = train(config)["metrics"]
            # the first iteration pays for start-up; time the rest
            samples[h, m].append((rows[-1]["env_steps"] - rows[0]["env_steps"]) / (rows[-1]["seconds"] - rows[0]["seconds"]))
    out = {"steps": steps, "harnesses": {}}
    for h in harnesses:
        sps = {m: statistics.median(samples[h, m]) for m in models}
        out["harnesses"][h] = {"steps_per_second": sps, "ratio_to_mlp": {m: v / sps["mlp"] for m, v in sps.items()}}
    out.update(out["harnesses"][harnesses[0]])  # the defaults' numbers at the top level, as before
    return out


def update_cost(repeats: int, models=("gcm", "lstm"), segment: int = 32, episode: int = 200,
                num_envs: int = 8, epochs: int = 20) -> dict:
    """Wall-clock of one PPO update (``epochs`` gradient steps on ``num_envs`` replayed rows,
    as ``gcmlite.ppo.train`` does with one minibatch) for each model, replaying a truncated
    ``segment`` from a stored mid-episode state against a whole ``episode`` from its first step,
    on stateless CartPole's inputs (F = 2), |z| = 32. Rounds interleave the four contenders."""
    import gymnasium

    from .ppo import PPOConfig, make_agent

    env = gymnasium.make("gcmlite/StatelessCartPole-v0")
    fns = {}
    for m in models:
        torch.manual_seed(0)
        agent = make_agent(PPOConfig(memory=m, hidden_size=HIDDEN), env)
        optimizer = torch.optim.Adam(agent.parameters(), lr=1e-4, eps=1e-5)
        with torch.no_grad():
            _, _, stored = agent.heads(torch.randn(num_envs, episode - segment, 2))  # the state mid-episode
        for name, length, state in (("segment", segment, stored), ("episode", episode, None)):
            x = torch.randn(num_envs, length, 2)

            def update(agent=agent, optimizer=optimizer, x=x, state=state):
                for _ in range(epochs):
                    logits, value, _ = agent.heads(x, state)
                    loss = logits[:, -segment:].logsumexp(-1).mean() + value[:, -segment:].square().mean()
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()

            fns[f"{m} {name}"] = update
    times = median_times(fns, repeats)
    return {"seconds": times, "segment": segment, "episode": episode, "num_envs": num_envs, "epochs": epochs,
            "episode_over_segment": {m: times[f"{m} episode"] / times[f"{m} segment"] for m in models},
            "lstm_over_gcm": {k: times[f"lstm {k}"] / times[f"gcm {k}"] for k in ("segment", "episode")}}


def cpu_name() -> str:
    """The processor, e.g. "AMD EPYC (x86_64, AVX2)": its model name, and the vector
    instructions torch's kernels use on it, on which the last bits of float results depend."""
    model = platform.processor() or "unknown processor"  # replaced by the model name on Linux
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model} ({platform.machine()}, {torch.backends.cpu.get_cpu_capability()})"


def git_revision() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    parser.add_argument("--lengths", type=int, nargs="+", default=[25, 50, 100, 200, 1000, 5000],
                        help="episode lengths T for the dense/sparse sweep")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.ppo:
        return _main_ppo(args)
    if args.update:
        return _main_update(args)
    repeats = 5 if args.quick else 25
    result = {
        "step_latency": step_latency(repeats),
        "gcm_vs_lstm": gcm_vs_lstm(repeats),
        "dense_vs_sparse": dense_vs_sparse(repeats, tuple(args.lengths)),
        "config": {"hidden": HIDDEN, "features": FEATURES, "repeats": repeats, "threads": args.threads,
                   "torch": torch.__version__, "python": platform.python_version(),
                   "machine": platform.machine(), "cpu": cpu_name(), "git": git_revision()},
    }
    s, c = result["step_latency"], result["gcm_vs_lstm"]
    print("1. step latency, temporal {t-1, t-2}, |z| = 32 (median seconds per step)")
    for name, sec in s["seconds"].items():
        print(f"   {name:<18} {sec * 1e6:9.1f} us")
    print(f"   cached    t=1000 / t=10: {s['cached_ratio_1000_over_10']:.2f}   (target <= 1.5)")
    print(f"   recompute t=1000 / t=10: {s['recompute_ratio_1000_over_10']:.2f}")
    print("2. forward + backward, B=32, T=200, |z|=32 (GCM in its default form)")
    print(f"   GCM {c['seconds']['gcm'] * 1e3:.2f} ms, LSTM {c['seconds']['lstm'] * 1e3:.2f} ms, "
          f"GCM / LSTM = {c['gcm_over_lstm']:.2f}   (target <= 0.5)")
    print("3. GCM forward over one episode, temporal {t-1, t-2}, in each neighbourhood form")
    for r in result["dense_vs_sparse"]["rows"]:
        print(f"   T={r['T']:>5}  B*T*M={r['entries']:>9}  dense {r['dense'] * 1e3:8.2f} ms  "
              f"sparse {r['sparse'] * 1e3:8.2f} ms  shifted {r['shifted'] * 1e3:8.2f} ms  "
              f"dense/sparse {r['dense_over_sparse']:6.2f}")
    print(f"   form='auto': shifted for temporal priors; for other bounded priors sparse from "
          f"B*T*M >= {SPARSE_FROM}, dense below")
    return _write(result, args.out)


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
            print(f"   {h}: GCM / MLP = {q['gcm']:.2f} (target >= 0.5); GCM / LSTM = {q['gcm'] / q['lstm']:.2f} (target > 1)")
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
    return _write(result, args.out)


if __name__ == "__main__":
    main()
