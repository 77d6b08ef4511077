"""The exp-form ELU (thick_agents.nn.activations) against torch's own."""
import torch
import torch.nn.functional as F

from thick_agents.nn import activations
from thick_agents.nn.activations import ELU, elu


def _big(*shape):
    torch.manual_seed(0)
    return torch.randn(*shape) * 4


def test_values_match_torch_elu_within_one_rounding():
    x = _big(300, 128)                                            # above MIN_ELEMENTS: the exp form
    assert x.numel() >= activations.MIN_ELEMENTS
    assert (elu(x) - F.elu(x)).abs().max() <= 1.2e-7
    special = torch.tensor([0.0, -0.0, 1e-30, -1e-30, 50.0, -50.0, float("inf"), float("-inf")])
    y = elu(special.repeat(activations.MIN_ELEMENTS // 8))[:8]
    assert torch.allclose(y, F.elu(special), atol=1e-7, rtol=0)   # -1e-30: 0 here (e^x rounds to 1)
    assert y[[0, 2, 4, 5, 6, 7]].tolist() == [0.0, torch.tensor(1e-30).item(), 50.0, -1.0, float("inf"), -1.0]
    assert torch.isnan(elu(torch.full((activations.MIN_ELEMENTS,), float("nan")))).all()


def test_gradient_is_torch_elus_from_the_saved_output():
    x = _big(300, 128).requires_grad_()
    g = torch.randn(300, 128)
    elu(x).backward(g)
    ours = x.grad.clone()
    x.grad = None
    F.elu(x).backward(g)
    assert torch.allclose(ours, x.grad, atol=3e-7, rtol=0)
    # by hand: 1 where x > 0, e^x elsewhere
    assert torch.allclose(ours, g * torch.where(x > 0, torch.ones_like(x), x.exp()), atol=3e-7, rtol=0)


def test_small_tensors_and_memory_format_kept():
    small = torch.randn(16, 128)                                  # a scan step: torch's kernel
    assert torch.equal(elu(small), F.elu(small))
    img = _big(64, 16, 15, 15).contiguous(memory_format=torch.channels_last)
    out = ELU()(img)
    assert out.is_contiguous(memory_format=torch.channels_last)   # the conv layers stay channels-last
    assert (out - F.elu(img)).abs().max() <= 1.2e-7
    with torch.no_grad():                                         # no autograd node when not needed
        assert ELU()(img.requires_grad_()).grad_fn is None
