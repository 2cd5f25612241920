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


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_observations(gcm, bad):
    x = torch.randn(2, 3, 4)
    x[1, 2, 0] = bad
    with pytest.raises(ValueError, match="non-finite observation"):
        gcm(x)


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
