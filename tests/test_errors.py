"""Bad input gets a clear error naming what was wrong, never a silent wrong answer."""
import pytest
import torch

import gcmlite as g


@pytest.fixture
def gcm():
    return g.GCM(4, 5, g.TemporalPrior((1, 2)))


def test_wrong_rank(gcm):
    with pytest.raises(ValueError, match=r"shape \(B, T, F\); got \(6, 4\)"):
        gcm(torch.randn(6, 4))


def test_wrong_feature_size(gcm):
    with pytest.raises(ValueError, match="built for 4 features; x has 3"):
        gcm(torch.randn(2, 6, 3))


def test_integer_observations(gcm):
    with pytest.raises(TypeError, match="floating-point observations; got dtype torch.int64"):
        gcm(torch.ones(2, 3, 4, dtype=torch.long))


def test_observations_of_another_dtype(gcm):
    with pytest.raises(TypeError, match="parameters are torch.float32 but x is torch.float64"):
        gcm(torch.randn(2, 3, 4, dtype=torch.float64))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_observations(gcm, bad):
    x = torch.randn(2, 3, 4)
    x[1, 2, 0] = bad
    with pytest.raises(ValueError, match="non-finite observation"):
        gcm(x)


def test_infinities_of_both_signs_are_refused_although_they_cancel_in_a_sum(gcm):
    x = torch.randn(2, 3, 4)
    x[0, 0, 0], x[1, 1, 1] = float("inf"), -float("inf")
    with pytest.raises(ValueError, match="non-finite observation"):
        gcm(x)


def test_finite_observations_whose_sum_overflows_are_accepted():
    from gcmlite.core.checks import check_segment

    x = torch.full((2, 3, 4), 3e38)  # every element finite, their float32 sum is not
    assert not torch.isfinite(x.sum())
    check_segment("GCM", x, 4, None)  # no error


def test_empty_segment(gcm):
    with pytest.raises(ValueError, match="at least one step"):
        gcm(torch.randn(2, 0, 4))


def test_start_of_wrong_shape_or_dtype(gcm):
    with pytest.raises(ValueError, match=r"start must be a \(B, T\) = \(2, 3\) bool tensor"):
        gcm(torch.randn(2, 3, 4), None, torch.zeros(2, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool tensor"):
        gcm(torch.randn(2, 3, 4), None, torch.zeros(2, 3))


def test_state_of_another_batch_or_model(gcm):
    _, state = gcm(torch.randn(2, 3, 4))
    with pytest.raises(ValueError, match="state holds 2 rows but x has 3"):
        gcm(torch.randn(3, 1, 4), state)
    other = g.GCM(4, 5, num_layers=3)
    with pytest.raises(ValueError, match="does not belong to this GCM"):
        other(torch.randn(2, 1, 4), state)


def test_episode_longer_than_the_bound():
    gcm = g.GCM(4, 5, max_vertices=6)
    _, state = gcm(torch.randn(1, 6, 4))
    with pytest.raises(ValueError, match="reached 7 vertices, more than max_vertices=6"):
        gcm(torch.randn(1, 1, 4), state)
    # a new episode starts from nothing, so it fits again
    gcm(torch.randn(1, 1, 4), state, torch.ones(1, 1, dtype=torch.bool))


def test_bad_module_options():
    with pytest.raises(ValueError, match="unknown form 'fast'"):
        g.GCM(4, 5, form="fast")
    with pytest.raises(ValueError, match="num_graph_layers must be in"):
        g.GCM(4, 5, num_layers=2, num_graph_layers=3)
    with pytest.raises(ValueError, match="num_layers >= 1"):
        g.GCM(4, 5, num_layers=0)


def test_identity_keys_of_different_sizes():
    gcm = g.GCM(4, 5, g.IdentityPrior(a=slice(0, 2), b=slice(2, 3)))
    with pytest.raises(ValueError, match="keys differ in size: a gives 2, b gives 1"):
        gcm(torch.randn(1, 3, 4))


# -- the traps a new user meets (each was a hang, a crash deep inside, or a silent wrong answer) --

def test_a_state_is_not_a_tuple_of_tensors(gcm):
    """The LSTM idiom ``tuple(s.detach() for s in state)`` must not loop forever on a state."""
    _, state = gcm(torch.randn(3, 4, 4))
    with pytest.raises(TypeError, match=r"not a tuple of tensors.*state\.detach\(\)"):
        list(state)
    with pytest.raises(IndexError, match="row 3 of a state with 3 rows"):
        state[3]
    assert state[-1].batch_size == 1 and state[2].batch_size == 1
    _, lstm_state = g.LSTM(4, 5)(torch.randn(3, 4, 4))
    with pytest.raises(TypeError, match="not a tuple of tensors"):
        tuple(s.detach() for s in lstm_state)
    with pytest.raises(IndexError, match="row -4 of a state with 3 rows"):
        lstm_state[-4]


def test_a_state_saves_and_loads_with_torchs_defaults(gcm, tmp_path):
    _, state = gcm(torch.randn(2, 5, 4))
    torch.save(state, tmp_path / "state.pt")
    loaded = torch.load(tmp_path / "state.pt")  # weights_only=True, torch's default
    assert all(torch.equal(a, b) for a, b in zip(loaded.z, state.z)) and torch.equal(loaded.length, state.length)
    _, lstm_state = g.LSTM(4, 5)(torch.randn(2, 5, 4))
    torch.save(lstm_state, tmp_path / "lstm.pt")
    assert torch.equal(torch.load(tmp_path / "lstm.pt").h, lstm_state.h)


def test_a_gcm_without_noise_leaves_torchs_generator_alone(gcm):
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    gcm(torch.zeros(2, 5, 4))
    gcm.initial_state(4)
    assert torch.equal(torch.rand(3), expected)


def test_an_empty_batch_gives_an_empty_result(gcm):
    y, state = gcm(torch.randn(0, 9, 4))
    assert y.shape == (0, 9, 5) and state.batch_size == 0
    y, _ = gcm(torch.randn(0, 1, 4), state)
    assert y.shape == (0, 1, 5)


def test_a_state_of_another_hidden_size():
    _, state = g.GCM(4, 16)(torch.randn(2, 3, 4))
    with pytest.raises(ValueError, match=r"layer 1 .* 16 features.*expects 8"):
        g.GCM(4, 8)(torch.randn(2, 1, 4), state)


def test_an_lstm_state_passed_to_a_gcm(gcm):
    h = torch.zeros(1, 2, 5)
    with pytest.raises(TypeError, match="GCM's state must be a GraphState.*got tuple"):
        gcm(torch.randn(2, 1, 4), (h, h))


@pytest.mark.parametrize("position", [7, slice(5, 7), [0, 7]])
def test_a_position_beyond_the_observation(position):
    gcm = g.GCM(4, 5, g.SpatialPrior(1.0, position))
    with pytest.raises(ValueError, match="SpatialPrior position .* 4 features"):
        gcm(torch.randn(1, 3, 4))


@pytest.mark.parametrize("position", [None, "xy", 1.5])
def test_a_position_that_is_not_a_selector(position):
    with pytest.raises(TypeError, match="SpatialPrior position must be"):
        g.SpatialPrior(1.0, position)


def test_a_position_function_of_the_wrong_shape():
    gcm = g.GCM(4, 5, g.SpatialPrior(1.0, lambda obs: obs[..., 0]))  # (B, M): the feature axis dropped
    with pytest.raises(ValueError, match=r"SpatialPrior position function returned shape \(1, 3\); expected \(1, 3, P\)"):
        gcm(torch.randn(1, 3, 4))


def test_bad_offsets_and_bounds():
    with pytest.raises(ValueError, match="offsets must be positive integers; got 1.0"):
        g.TemporalPrior(1.0)
    with pytest.raises(ValueError, match="max_vertices must be a positive integer or None; got -1"):
        g.GCM(4, 5, max_vertices=-1)


def test_vertex_prior_refuses_a_where_over_two_dimensions():
    # torch.where over a (t-1, F) mask gives (steps, features): taking its first tensor alone
    # would silently mix features into the steps.
    prior = g.VertexPrior(lambda V: torch.where(V[:-1] > 0))
    gcm = g.GCM(3, 4, prior)
    with pytest.raises(ValueError, match=r"torch.where result with 2 index tensors .*\.any\(dim=1\)"):
        gcm(torch.ones(1, 4, 3))
    one_d = g.GCM(3, 4, g.VertexPrior(lambda V: torch.where(V[:-1, 0] > 0)))
    assert one_d(torch.ones(1, 4, 3))[0].shape == (1, 4, 4)
