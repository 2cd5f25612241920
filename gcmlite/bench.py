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
    """Bytes held by a memory state: a GCM's :class:`GraphState`, a baseline's state, or a
    tensor or tuple of tensors (``torch.nn.LSTM``'s ``(h, c)``)."""
    def size(value) -> int:
        if isinstance(value, torch.Tensor):
            return value.numel() * value.element_size()
        if isinstance(value, (tuple, list)):
            return sum(size(v) for v in value)
        raise TypeError(f"state field of type {type(value).__name__} is not a tensor")

    if isinstance(state, (torch.Tensor, tuple, list)):
        return size(state)
    if not is_dataclass(state) or isinstance(state, type):  # GraphState and the baselines' states are dataclasses
        raise TypeError(f"state_bytes needs a memory state (GraphState, a baseline's state, or tensors); "
                        f"got {type(state).__name__}")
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


def gcm_vs_lstm(repeats: int, T: int = 200, B: int = 32) -> dict:
    """Forward + backward over B episodes of T steps: GCM (temporal {t-1, t-2}, its fused
    training pass) against ``torch.nn.LSTM`` of the same size, and against GCM with the
    layers unfused (what autograd builds from the parts; same numbers)."""
    torch.manual_seed(0)
    x = torch.randn(B, T, FEATURES)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    unfused = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    unfused.load_state_dict(gcm.state_dict())
    for layer in unfused.graph_layers:
        layer.activation = _plain_tanh
    lstm = torch.nn.LSTM(FEATURES, HIDDEN, batch_first=True)

    def run(model):
        def fn():
            y, _ = model(x)
            y.square().mean().backward()
        return fn

    times = median_times({"gcm": run(gcm), "lstm": run(lstm), "gcm unfused": run(unfused)}, repeats)
    return {"seconds": times, "B": B, "T": T, "gcm_over_lstm": times["gcm"] / times["lstm"],
            "unfused_over_lstm": times["gcm unfused"] / times["lstm"]}


def _plain_tanh(x):  # not torch.tanh itself, so GraphConv takes its unfused path
    return torch.tanh(x)


class ReferenceDenseGCM(torch.nn.Module):
    """The paper's released DenseGCM, rewritten in plain torch for timing: a fixed graph of
    ``graph_size`` vertex slots (B, N, F) with a dense adjacency (B, N, N); each step clones
    both, writes the observation into the next slot and its temporal edges into the
    adjacency, and runs every graph layer (PyG's DenseGraphConv: W_1 z + W_2 (A z) + b, then
    tanh) over all N slots, reading the belief at the new one. Built from a gcmlite GCM with
    the temporal prior, whose weights it copies, so both give the same beliefs."""

    def __init__(self, gcm: GCM, graph_size: int = 128):
        super().__init__()
        self.layers, self.offsets, self.graph_size = gcm.graph_layers, gcm.prior.offsets, graph_size

    def initial_state(self, B: int):
        N, F = self.graph_size, self.layers[0].root.in_features
        return torch.zeros(B, N, F), torch.zeros(B, N, N), torch.zeros(B, dtype=torch.long)

    def forward(self, x, state):  # x (B, F)
        nodes, adj, count = state
        rows = torch.arange(x.shape[0])
        nodes = nodes.clone()
        nodes[rows, count] = x
        adj = adj.clone()
        for c in self.offsets:
            ok = count >= c
            adj[rows[ok], count[ok], count[ok] - c] = 1.0
        h = nodes
        for layer in self.layers:
            h = torch.tanh(layer.root(h) + layer.neighbour(adj @ h))
        return h[rows, count], (nodes, adj, count + 1)


def acting(repeats: int, batch: int = 8, lengths=(16, 4096, 100_000), steps: int = 50, graph_size: int = 128) -> dict:
    """One acting step (a batch of ``batch`` environments, autograd off) of GCM with the
    temporal prior {t-1, t-2} after t stored vertices, for each t in ``lengths``; of
    ``torch.nn.LSTM``; and of the reference DenseGCM (:class:`ReferenceDenseGCM`) at the
    first t. Each round starts every contender from its state at t (built untimed) and times
    ``steps`` steps, as an acting loop takes them; rounds interleave the contenders."""
    torch.manual_seed(0)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    lstm = torch.nn.LSTM(FEATURES, HIDDEN, batch_first=True)
    reference = ReferenceDenseGCM(gcm, graph_size)
    xs = torch.randn(steps, batch, 1, FEATURES)
    out = {"batch": batch, "steps": steps, "graph_size": graph_size, "lengths": list(lengths)}
    with torch.inference_mode():
        # the reference and gcmlite give the same beliefs
        history = torch.randn(batch, lengths[0], FEATURES)
        want, _ = gcm(history)
        ref_state = reference.initial_state(batch)
        for t in range(lengths[0]):
            got, ref_state = reference(history[:, t], ref_state)
        out["reference_max_difference"] = float((got - want[:, -1]).abs().max())
        bases = {t: gcm(torch.randn(batch, t, FEATURES))[1] for t in lengths}

        def gcm_from(t):
            def setup():
                return gcm(xs[0], bases[t])[1]  # a first step opens the state's room (untimed)

            def run(state):
                for x in xs:
                    _, state = gcm(x, state)
                return state
            return setup, run

        def lstm_setup():
            return lstm(xs[0])[1]

        def lstm_run(state):
            for x in xs:
                _, state = lstm(x, state)
            return state

        def ref_run(state):
            for x in xs:
                _, state = reference(x[:, 0], state)
            return state

        contenders = {f"gcm t={t}": gcm_from(t) for t in lengths}
        contenders["lstm"] = (lstm_setup, lstm_run)
        contenders[f"reference t={lengths[0]}"] = (lambda: ref_state, ref_run)
        samples = {name: [] for name in contenders}
        for _ in range(repeats + 1):  # the first round warms up
            for name, (setup, run) in contenders.items():
                state = setup()
                t0 = time.perf_counter()
                run(state)
                samples[name].append((time.perf_counter() - t0) / steps)
        seconds = {name: statistics.median(v[1:]) for name, v in samples.items()}
        state = gcm_from(lengths[0])[0]()
        step_work = {"gcm": work(gcm, xs[1], state), "lstm": work(lstm, xs[1], lstm_setup()),
                     "reference": work(reference, xs[1][:, 0], ref_state)}
        grown = gcm(xs[1], state)[1]
        per_vertex = sum(z[:, -1:].numel() * z.element_size() for z in grown.z) // batch
        memory = {f"gcm t={t}": state_bytes(bases[t]) for t in lengths}
        memory.update({"lstm": state_bytes(lstm_setup()), "reference": state_bytes(ref_state),
                       "gcm per step per row": per_vertex})
    first = lengths[0]
    out.update({"seconds": seconds, "state_bytes": memory,
                "ops_per_step": {k: w.ops for k, w in step_work.items()},
                "written_per_step": {k: w.written for k, w in step_work.items()},
                "growth": {f"t={t} / t={first}": seconds[f"gcm t={t}"] / seconds[f"gcm t={first}"] for t in lengths[1:]},
                "reference_over_gcm": seconds[f"reference t={first}"] / seconds[f"gcm t={first}"],
                "gcm_over_lstm": seconds[f"gcm t={first}"] / seconds["lstm"]})
    return out


def compile_check(T: int = 200, B: int = 32) -> dict:
    """Whether ``torch.compile(gcm, fullgraph=True)`` accepts GCM's forward, and if not, where
    it breaks: the graphs and graph breaks ``torch._dynamo.explain`` finds, with the reason
    and line of each break."""
    import torch._dynamo

    torch.manual_seed(0)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    x = torch.randn(B, T, FEATURES)
    torch._dynamo.reset()
    try:
        torch.compile(gcm, fullgraph=True)(x)
        fullgraph = "accepted"
    except Exception as e:  # noqa: BLE001 - the reason is the result
        fullgraph = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
    torch._dynamo.reset()
    explained = torch._dynamo.explain(gcm)(x)
    breaks = []
    for r in explained.break_reasons:
        frame = r.user_stack[-1] if r.user_stack else None
        where = f"{Path(frame.filename).name}:{frame.lineno} {frame.line.strip() if frame.line else ''}" if frame else "?"
        breaks.append({"reason": r.reason.splitlines()[0][:160], "where": where})
    torch._dynamo.reset()
    return {"fullgraph": fullgraph, "graphs": explained.graph_count, "graph_breaks": explained.graph_break_count,
            "breaks": breaks}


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
        "gcm_vs_lstm_long": gcm_vs_lstm(max(3, repeats // 5), T=1000),
        "acting": acting(3 if args.quick else 15, lengths=(16, 4096) if args.quick else (16, 4096, 100_000)),
        "compile": compile_check(),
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
    print("2. forward + backward (GCM's fused training pass; unfused: the same layers through autograd)")
    for r, target in ((c, 0.4), (result["gcm_vs_lstm_long"], 0.25)):
        t = r["seconds"]
        print(f"   B={r['B']}, T={r['T']:>4}: GCM {t['gcm'] * 1e3:7.2f} ms, unfused {t['gcm unfused'] * 1e3:7.2f} ms, "
              f"LSTM {t['lstm'] * 1e3:7.2f} ms;  GCM / LSTM = {r['gcm_over_lstm']:.2f} (target <= {target}), "
              f"unfused / LSTM = {r['unfused_over_lstm']:.2f}")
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
    print(f"4. torch.compile(gcm, fullgraph=True): {k['fullgraph']}")
    print(f"   torch._dynamo.explain: {k['graphs']} graphs, {k['graph_breaks']} breaks")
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
