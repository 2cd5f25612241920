"""The memory's own benchmarks: step latency, the training pass against nn.LSTM, acting at any
episode length against the paper's DenseGCM, torch.compile, and dense against sparse."""
from __future__ import annotations

import statistics
import time
from pathlib import Path

import torch

from ..core.gcm import GCM, SPARSE_FROM
from ..core.priors import TemporalPrior
from .measure import median_times, state_bytes, work

HIDDEN = 32
FEATURES = 4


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
    layers unfused (what autograd builds from the parts; same numbers).

    The timed call is the memory's forward and its backward from a fixed gradient of its
    output, which is what a memory adds to a training step. The same pass with a mean-square
    loss on top (``with_loss``, as this benchmark measured before) is timed beside it: that
    loss's backward costs both models alike and dilutes their ratio towards 1."""
    torch.manual_seed(0)
    x = torch.randn(B, T, FEATURES)
    dy = torch.randn(B, T, HIDDEN)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    unfused = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    unfused.load_state_dict(gcm.state_dict())
    for layer in unfused.graph_layers:
        layer.activation = _plain_tanh
    lstm = torch.nn.LSTM(FEATURES, HIDDEN, batch_first=True)
    models = {"gcm": gcm, "lstm": lstm, "gcm unfused": unfused}

    def run(model, loss: bool):
        def fn():
            y, _ = model(x)
            if loss:
                y.square().mean().backward()
            else:
                y.backward(dy)
        return fn

    fns = {name: run(m, False) for name, m in models.items()}
    fns.update({f"{name} with loss": run(m, True) for name, m in models.items()})
    fns.update(_parts(gcm, x, dy))
    times = median_times(fns, repeats)
    return {"seconds": times, "B": B, "T": T, "gcm_over_lstm": times["gcm"] / times["lstm"],
            "unfused_over_lstm": times["gcm unfused"] / times["lstm"],
            "with_loss": {"gcm_over_lstm": times["gcm with loss"] / times["lstm with loss"],
                          "unfused_over_lstm": times["gcm unfused with loss"] / times["lstm with loss"]},
            "parts": {name: times[name] / times["gcm"] for name in _PARTS},
            "units_over_lstm": times[_PARTS[3]] / times["lstm"]}


_PARTS = ("graph layers alone", "one matmul (B*T, |z|) x (|z|, |z|)", "one sigmoid of (B, T, |z|)",
          "products and activations alone")


def _parts(gcm: GCM, x: torch.Tensor, dy: torch.Tensor) -> dict:
    """Where GCM's training pass goes: its two fused graph layers called directly (their
    forward and backward, without the call's checks, layout and state), and two of the units
    they are made of: one of the matrix products a layer runs up to six of (two forward, four
    backward), and the sigmoid its tanh is made from; and all of the layers' products and
    activations run back to back as plain tensor calls, the arithmetic no implementation of
    these two layers can skip (without the look-back sums, the checks and the Python around
    them)."""
    from ..core.fused import shifted_graph_conv
    B, T, F = x.shape
    H = dy.shape[-1]
    layers = gcm.graph_layers
    weight = gcm.neighbourhoods(_vertices(gcm, x)).weights(layers[0].aggregation, x.dtype)
    offsets = gcm.prior.offsets
    a, w, pre = torch.randn(B * T, H), torch.randn(H, H), torch.randn(B, T, H)

    def layers_alone():
        h = x
        for layer in layers:
            h = shifted_graph_conv(h, h.new_zeros(B, 0, h.shape[-1]), layer.root.weight, layer.root.bias,
                                   layer.neighbour.weight, weight, offsets)
        h.backward(dy)

    sizes = [F] + [H] * len(layers)
    inputs = [(torch.randn(B * T, f), torch.randn(B * T, f)) for f in sizes[:-1]]  # (new, a) of each layer
    g_out = dy.reshape(B * T, H)

    def units():
        # What the layers cannot do without: per layer two products and the sigmoid forward;
        # backward tanh's derivative, the weights' two products and the bias sum, and two
        # more products for the input's gradient on every layer but the first.
        for k, (layer, (new, agg)) in enumerate(zip(layers, inputs)):
            y = torch.addmm(layer.root.bias, new, layer.root.weight.t(), beta=2, alpha=2)
            y.addmm_(agg, layer.neighbour.weight.t(), alpha=2)
            y = y.sigmoid_().mul_(2).sub_(1)
            g = torch.ops.aten.tanh_backward(g_out, y)
            new.t() @ g, agg.t() @ g, g.sum(0)
            if k:
                g @ layer.root.weight, g @ layer.neighbour.weight

    return {_PARTS[0]: layers_alone, _PARTS[1]: lambda: a @ w, _PARTS[2]: lambda: torch.sigmoid(pre),
            _PARTS[3]: units}


def _vertices(gcm: GCM, x: torch.Tensor):
    """The vertices of ``gcm(x)``: whole episodes from an empty memory, as the timed call."""
    from ..core.graph import build_vertices
    return build_vertices(gcm.initial_state(x.shape[0]), x, None, obs=x)[0]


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


def compile_check(T: int = 200, B: int = 32, repeats: int = 15) -> dict:
    """Whether ``torch.compile(gcm, fullgraph=True)`` accepts GCM's forward over whole episodes
    from an empty memory (``gcm(x)``), and if so its forward and backward against the eager
    call's (medians of interleaved repeats); and where ``torch._dynamo.explain`` finds graph
    breaks in a call with episode starts inside the segment (as PPO replays), with the
    reason and line of each."""
    import torch._dynamo

    torch.manual_seed(0)
    gcm = GCM(FEATURES, HIDDEN, TemporalPrior((1, 2)))
    x, dy = torch.randn(B, T, FEATURES), torch.randn(B, T, HIDDEN)
    torch._dynamo.reset()
    out = {}
    try:
        compiled = torch.compile(gcm, fullgraph=True)
        compiled(x)
        out["fullgraph"] = "accepted"

        def fwd_bwd(model):
            def fn():
                y, _ = model(x)
                y.backward(dy)
            return fn

        times = median_times({"eager": fwd_bwd(gcm), "compiled": fwd_bwd(compiled)}, repeats)
        out.update(seconds=times, compiled_over_eager=times["compiled"] / times["eager"])
    except Exception as e:  # noqa: BLE001 - the reason is the result
        out["fullgraph"] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
    torch._dynamo.reset()
    start = torch.zeros(B, T, dtype=torch.bool)
    start[:, T // 4] = True  # an episode begins a quarter of the way in
    explained = torch._dynamo.explain(gcm)(x, None, start)
    breaks = []
    for r in explained.break_reasons:
        frame = r.user_stack[-1] if r.user_stack else None
        where = f"{Path(frame.filename).name}:{frame.lineno} {frame.line.strip() if frame.line else ''}" if frame else "?"
        breaks.append({"reason": r.reason.splitlines()[0][:160], "where": where})
    torch._dynamo.reset()
    return {**out, "graphs": explained.graph_count, "graph_breaks": explained.graph_break_count, "breaks": breaks}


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
