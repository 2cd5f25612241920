"""torch.compile(gcm, fullgraph=True) takes a call on whole episodes from an empty memory:
the same beliefs and gradients as the eager call, and a non-finite observation still stops
it with the message that names it."""
import pytest
import torch

import gcmlite as g


@pytest.mark.parametrize("aggregation", ["sum", "mean"])
def test_a_compiled_gcm_is_the_eager_one(aggregation):
    torch.manual_seed(0)
    gcm = g.GCM(4, 8, g.TemporalPrior((1, 2)), aggregation=aggregation)
    x = torch.randn(3, 12, 4)
    compiled = torch.compile(gcm, fullgraph=True)  # raises if the graph breaks anywhere
    results = []
    for model in (gcm, compiled):
        gcm.zero_grad()
        y, state = model(x)
        y.square().sum().backward()
        results.append((y.detach(), state.length, [p.grad.clone() for p in gcm.parameters()]))
    (y1, l1, g1), (y2, l2, g2) = results
    torch.testing.assert_close(y1, y2, atol=1e-6, rtol=1e-6)
    assert torch.equal(l1, l2)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    bad = x.clone()
    bad[1, 5, 2] = float("nan")
    with pytest.raises(RuntimeError, match="GCM got a non-finite observation"):
        compiled(bad)
    torch._dynamo.reset()
