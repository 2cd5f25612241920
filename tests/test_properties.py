"""GCM's invariants on random graphs (Hypothesis): for every prior, aggregation and form, on
random batches with random episode starts and a random split into a stored prefix,

- stepping one vertex at a time gives the parallel pass's beliefs;
- a segment on top of a stored state gives the beliefs of the whole;
- b_t depends on o_1..o_t only (causality);
- the dense, sparse and (temporal prior) shifted forms give the same beliefs;
- an episode start forgets: from a start on, a row's beliefs are those of that episode alone.

Examples are derandomized, so the suite runs the same cases every time."""
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import gcmlite as g
from conftest import all_priors

F, H = 4, 5
PRIORS = sorted(all_priors(F))
NOISELESS = [p for p in PRIORS if not all_priors(F)[p].noisy]
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)
PER_PRIOR = settings(max_examples=15, deadline=None, derandomize=True)


@st.composite
def batches(draw, max_rows=3, max_steps=12):
    """(x (B, T, F), start (B, T) bool, split) with random episode starts."""
    B = draw(st.integers(1, max_rows))
    T = draw(st.integers(1, max_steps))
    seed = draw(st.integers(0, 2**16))
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, F, generator=gen)
    start = torch.rand(B, T, generator=gen) < draw(st.sampled_from([0.0, 0.15, 0.4]))
    start[:, 0] |= draw(st.booleans())
    split = draw(st.integers(0, T))
    return x, start, split


def make(prior_name, aggregation="sum", form="auto"):
    torch.manual_seed(7)
    gcm = g.GCM(F, H, all_priors(F)[prior_name], aggregation=aggregation, form=form).double()
    torch.manual_seed(8)
    return gcm, gcm.initial_state(3, dtype=torch.float64)


def rows(state, B):
    return state[torch.arange(B)]


@pytest.mark.parametrize("prior_name", PRIORS)
@PER_PRIOR
@given(batch=batches(), aggregation=st.sampled_from(["sum", "mean", "max"]), form=st.sampled_from(["dense", "sparse", "auto"]))
def test_stepping_and_stored_segments_equal_the_parallel_pass(batch, prior_name, aggregation, form):
    x, start, split = batch
    x = x.double()
    B, T, _ = x.shape
    gcm, s0 = make(prior_name, aggregation, form)
    s0 = rows(s0, B)
    y, final = gcm(x, s0, start)
    with torch.no_grad():  # acting: steps in place
        state, steps = s0, []
        for t in range(T):
            y_t, state = gcm(x[:, t:t + 1], state, start[:, t:t + 1])
            steps.append(y_t)
    torch.testing.assert_close(torch.cat(steps, 1), y.detach(), atol=1e-10, rtol=1e-10)
    assert torch.equal(state.length, final.length) and torch.equal(state.episode, final.episode)
    if 0 < split < T:
        y1, mid = gcm(x[:, :split], s0, start[:, :split])
        y2, _ = gcm(x[:, split:], mid.detach(), start[:, split:])
        torch.testing.assert_close(torch.cat([y1, y2], 1), y, atol=1e-10, rtol=1e-10)


@SETTINGS
@given(batches(), st.sampled_from(PRIORS), st.sampled_from(["sum", "mean", "max"]), st.data())
def test_beliefs_depend_on_the_past_only(batch, prior_name, aggregation, data):
    x, start, _ = batch
    x = x.double()
    B, T, _ = x.shape
    gcm, s0 = make(prior_name, aggregation)
    s0 = rows(s0, B)
    t = data.draw(st.integers(0, T - 1))
    y, _ = gcm(x, s0, start)
    x2 = x.clone()
    x2[:, t + 1:] += 3 * torch.randn_like(x2[:, t + 1:])
    y2, _ = gcm(x2, s0, start)
    torch.testing.assert_close(y2[:, :t + 1], y[:, :t + 1], atol=1e-12, rtol=1e-12)


@SETTINGS
@given(batches(), st.sampled_from(PRIORS), st.sampled_from(["sum", "mean", "max"]))
def test_every_form_gives_the_same_beliefs(batch, prior_name, aggregation):
    x, start, _ = batch
    x = x.double()
    B = x.shape[0]
    forms = ["dense", "sparse"] + (["shifted"] if hasattr(all_priors(F)[prior_name], "shifts") else [])
    outs = []
    for form in forms:
        gcm, s0 = make(prior_name, aggregation, form)
        outs.append(gcm(x, rows(s0, B), start)[0])
    for y in outs[1:]:
        torch.testing.assert_close(y, outs[0], atol=1e-10, rtol=1e-10)


@SETTINGS
@given(batches(max_rows=2), st.sampled_from(NOISELESS), st.sampled_from(["sum", "mean", "max"]))
def test_an_episode_start_forgets_everything_before_it(batch, prior_name, aggregation):
    x, start, _ = batch
    x = x.double()
    B, T, _ = x.shape
    gcm, s0 = make(prior_name, aggregation)
    y, _ = gcm(x, rows(s0, B), start)
    for b in range(B):
        begun = start[b].nonzero().flatten().tolist()
        if not begun:
            continue
        s = begun[-1]
        alone, _ = gcm(x[b:b + 1, s:])  # the last episode of the row, from an empty memory
        torch.testing.assert_close(y[b:b + 1, s:], alone, atol=1e-10, rtol=1e-10)
