"""Acting in place: with autograd off, a step writes the new vertex into spare columns after
the stored ones instead of copying the whole memory, and nothing a caller holds changes.

The invariants: the beliefs are those of the parallel pass (and of copying steps); a step
allocates nothing proportional to the episode so far; a state one keeps, branches from, saves
or later trains through is never altered by steps taken after it."""
import io

import pytest
import torch

import gcmlite as g
from gcmlite.bench import work
from conftest import all_priors, episode_batch

CONTEXTS = {"inference_mode": torch.inference_mode, "no_grad": torch.no_grad}


def make(prior_name, F=4, H=6, **kw):
    torch.manual_seed(1)
    return g.GCM(F, H, all_priors(F)[prior_name], **kw)


def step_through(gcm, x, start, state):
    outs = []
    for t in range(x.shape[1]):
        y, state = gcm(x[:, t:t + 1], state, start[:, t:t + 1])
        outs.append(y)
    return torch.cat(outs, 1), state


@pytest.mark.parametrize("context", CONTEXTS)
def test_steps_in_place_equal_the_parallel_pass(prior_name, context):
    gcm = make(prior_name)
    x, start = episode_batch(T=40)
    with torch.no_grad():
        torch.manual_seed(2)
        s0 = gcm.initial_state(3)
    y, final = gcm(x, s0, start)  # autograd on: the copying path
    with CONTEXTS[context]():
        y_steps, state = step_through(gcm, x, start, s0)
    torch.testing.assert_close(y_steps, y.detach(), atol=1e-5, rtol=1e-5)
    assert torch.equal(state.length, final.length)
    for a, b in zip(state.z, final.z):
        torch.testing.assert_close(a, b.detach(), atol=1e-5, rtol=1e-5)


def test_steps_write_into_the_same_storage():
    """Most steps reuse the storage of the step before: capacity grows geometrically, so a
    long episode reallocates only a logarithmic number of times."""
    gcm = make("temporal")
    storages = set()
    with torch.inference_mode():
        state = gcm.initial_state(2)
        for _ in range(500):
            _, state = gcm(torch.randn(2, 1, 4), state)
            storages.add(state.z[0].untyped_storage().data_ptr())
    assert int(state.length.max()) == 500
    assert len(storages) <= 8, len(storages)


@pytest.mark.parametrize("prior_name", ["temporal", "dense", "learned"])
def test_states_kept_along_the_way_never_change(prior_name):
    gcm = make(prior_name)
    x, start = episode_batch(T=30)
    kept = []
    with torch.inference_mode():
        state = gcm.initial_state(3)
        for t in range(x.shape[1]):
            _, state = gcm(x[:, t:t + 1], state, start[:, t:t + 1])
            kept.append((state, [z.clone() for z in state.z], state.length.clone()))
    for state, z, length in kept:
        assert torch.equal(state.length, length)
        for a, b in zip(state.z, z):
            assert torch.equal(a, b)


def test_branching_from_an_older_state_does_not_overwrite_the_newer():
    """Two steps taken from the same state (as a search or a bootstrap does) each see only
    their own history; continuing either one is exact."""
    gcm = make("temporal")
    history, xa, xb, xc = torch.randn(1, 20, 4), torch.randn(1, 1, 4), torch.randn(1, 1, 4), torch.randn(1, 1, 4)
    with torch.inference_mode():
        _, s = gcm(history[:, :1])
        for t in range(1, 20):
            _, s = gcm(history[:, t:t + 1], s)
        _, a = gcm(xa, s)
        _, b = gcm(xb, s)  # from s again: must not write over a's new vertex
        y_ac, _ = gcm(xc, a)
        y_bc, _ = gcm(xc, b)
        want_ac, _ = gcm(torch.cat([history, xa, xc], 1))
        want_bc, _ = gcm(torch.cat([history, xb, xc], 1))
    torch.testing.assert_close(y_ac[:, -1], want_ac[:, -1])
    torch.testing.assert_close(y_bc[:, -1], want_bc[:, -1])
    assert torch.equal(a.z[0][:, -1], xa[:, 0]) and torch.equal(b.z[0][:, -1], xb[:, 0])


def test_a_state_from_inference_mode_steps_under_no_grad_and_trains():
    gcm = make("temporal")
    with torch.inference_mode():
        _, s = gcm(torch.randn(2, 5, 4))
        _, s = gcm(torch.randn(2, 1, 4), s)
    with torch.no_grad():  # inference tensors cannot be written outside inference mode
        y1, s1 = gcm(torch.randn(2, 1, 4), s)
        _, s2 = gcm(torch.randn(2, 1, 4), s1)
    y, _ = gcm(torch.randn(2, 3, 4), s2.apply(torch.Tensor.clone))  # autograd on, from the stepped state
    y.square().sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in gcm.parameters())


def test_training_through_a_state_then_acting_on():
    """A graph built through a state must survive later in-place steps from that state."""
    gcm = make("temporal")
    with torch.no_grad():
        _, s = gcm(torch.randn(2, 6, 4))
        _, s = gcm(torch.randn(2, 1, 4), s)
    x = torch.randn(2, 4, 4)
    y, _ = gcm(x, s)  # autograd reads s's columns
    with torch.no_grad():
        for _ in range(5):
            _, s = gcm(torch.randn(2, 1, 4), s)  # in place after s
    y.square().sum().backward()  # would fail if a saved tensor had been written over
    want, _ = gcm(x, s.__class__(s.z, s.length, s.seed, s.episode))
    assert want.shape == y.shape


def test_a_saved_state_holds_only_its_own_columns():
    gcm = make("temporal")
    with torch.inference_mode():
        state = gcm.initial_state(2)
        for _ in range(300):
            _, state = gcm(torch.randn(2, 1, 4), state)
    logical = sum(z.numel() * z.element_size() for z in state.z)
    f = io.BytesIO()
    torch.save(state, f)
    assert f.tell() < logical + 20_000, (f.tell(), logical)
    f.seek(0)
    loaded = torch.load(f)
    for a, b in zip(loaded.z, state.z):
        assert torch.equal(a, b)
    with torch.inference_mode():
        x = torch.randn(2, 1, 4)
        torch.testing.assert_close(gcm(x, loaded)[0], gcm(x, state)[0])


@pytest.mark.parametrize("prior", [g.TemporalPrior((1, 2)), g.TemporalPrior((3,)), g.EmptyPrior()])
def test_a_step_allocates_nothing_that_grows_with_t(prior):
    """The operators a temporal-prior step calls, and the elements they write, are the same
    at t = 16 and t = 4096: acting cost does not grow with the episode."""
    torch.manual_seed(0)
    gcm = g.GCM(4, 8, prior)
    x = torch.randn(3, 1, 4)
    counts = []
    with torch.inference_mode():
        for t in (16, 4096):
            _, state = gcm(torch.randn(3, t, 4))
            _, state = gcm(x, state)  # one step to open the spare columns
            counts.append(work(gcm, x, state))
    assert counts[0].ops == counts[1].ops
    assert counts[0].written == counts[1].written, counts
