"""The training loop's optimizer: FusedAdam is torch's fused Adam, bit for bit."""

import torch

from icwm_mj.models.ensemble import GroupedMLP, member_generators
from icwm_mj.models.train import FusedAdam


def _pair():
    torch.manual_seed(0)
    a = GroupedMLP(member_generators(3, 2), 1, [7, 16, 16, 4])
    b = GroupedMLP(member_generators(3, 2), 1, [7, 16, 16, 4])
    return a, b


def test_fused_adam_equals_torch_fused_adam_bit_for_bit():
    """30 steps on the same batches: every parameter and moment equal exactly (torch.equal), also
    on a step where one parameter has no gradient (Adam leaves it and its step count alone)."""
    ref_net, net = _pair()
    ref = torch.optim.Adam(ref_net.parameters(), lr=3e-3, fused=True)
    ours = FusedAdam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(1)
    for step in range(30):
        x, y = torch.randn(2, 32, 7, generator=gen), torch.randn(2, 32, 4, generator=gen)
        for model, opt in ((ref_net, ref), (net, ours)):
            opt.zero_grad()
            ((model(x) - y) ** 2).mean().backward()
            if step == 10:
                model.layers[0].bias.grad = None
            opt.step()
        for p, q in zip(ref_net.parameters(), net.parameters()):
            assert torch.equal(p, q), step
    for i, p in enumerate(ref_net.parameters()):
        st = ref.state[p]
        assert torch.equal(st["exp_avg"], ours.exp_avg[i]) and torch.equal(st["exp_avg_sq"], ours.exp_avg_sq[i])
        assert torch.equal(st["step"], ours.steps[i])
    assert float(ours.steps[1]) == 29.0 and float(ours.steps[0]) == 30.0   # layers[0].bias skipped once
    assert not torch.equal(next(iter(ref_net.parameters())), next(iter(_pair()[0].parameters())))  # it trained
