"""The faster numerics compute what the plain forms compute: the exp-form ELU within
float rounding (values and gradients), the binary-search categorical sample and the one-pass
squared error exactly, and every optimiser is torch's fused AdamW."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from thick_agents.nn.activation import MIN_NUMEL, ELU, elu
from thick_agents.nn.distributions import mse_nll, onehot_st
from thick_agents.nn.optim import adam


def test_exp_form_elu_matches_torch_within_rounding():
    torch.manual_seed(0)
    x = (torch.randn(300, 256) * 4).requires_grad_()             # 76,800 elements: the exp form
    assert x.numel() >= MIN_NUMEL
    y, ref = elu(x), F.elu(x)
    assert (y - ref).abs().max() <= 1.2e-7                      # exp(x) - 1 against expm1(x)
    assert torch.equal(y[x > 0], ref[x > 0])                    # the identity side is exact
    g = torch.randn_like(y)
    (gx,), (gref,) = torch.autograd.grad(y, x, g), torch.autograd.grad(ref, x, g)
    assert torch.allclose(gx, gref, rtol=0, atol=1e-6 * g.abs().max().item())


def test_exp_form_elu_edge_values():
    special = torch.tensor([float("nan"), float("inf"), -float("inf"), 0.0, -0.0, 1e-30, -100.0, 88.0, -88.0])
    x = special.repeat(MIN_NUMEL // len(special) + 1)
    y = elu(x)[: len(special)]
    assert torch.isnan(y[0]) and y[1] == float("inf") and y[2] == -1.0 and y[3] == 0.0
    assert y[5] == 1e-30 and y[6] == -1.0 and y[7] == 88.0 and abs(y[8] + 1.0) < 1e-7


def test_small_and_non_float32_tensors_take_torchs_elu_bitwise():
    x = torch.randn(16, 128)                                    # a scan step: below MIN_NUMEL
    assert torch.equal(elu(x), F.elu(x))
    xd = torch.randn(400, 256, dtype=torch.float64)
    assert torch.equal(elu(xd), F.elu(xd))
    assert torch.equal(ELU()(x), F.elu(x))


def test_categorical_sample_is_the_first_class_whose_cdf_reaches_u():
    """The binary search returns the index the comparison count returned, on the same random
    numbers (so the random stream and every sample are unchanged)."""
    logits = torch.randn(500, 16, 16) * 3
    torch.manual_seed(1)
    got = onehot_st(logits, True)
    torch.manual_seed(1)
    probs = logits.softmax(-1)
    cdf = probs.cumsum(-1)
    u = (1.0 - torch.rand(cdf.shape[:-1] + (1,))) * cdf[..., -1:]
    want = torch.zeros_like(probs).scatter_(-1, (cdf < u).sum(-1, keepdim=True), 1.0)
    assert torch.equal(got, want)
    # and it samples the categorical: class frequencies of one fixed distribution
    p = torch.tensor([0.1, 0.2, 0.3, 0.4])
    draws = onehot_st(p.log().expand(40000, 1, 4), True).sum((0, 1)) / 40000
    assert torch.allclose(draws, p, atol=0.01)


def test_squared_error_is_exactly_the_plain_form():
    torch.manual_seed(2)
    mean = torch.randn(4, 5, 8, 8, 3, requires_grad=True)
    target = torch.rand(4, 5, 8, 8, 3) - 0.5
    got = mse_nll(mean, target, 3)
    want = (0.5 * (mean - target) ** 2).sum((-3, -2, -1))
    assert torch.equal(got, want)
    g = torch.randn(4, 5)
    assert torch.equal(torch.autograd.grad(got, mean, g)[0], torch.autograd.grad(want, mean, g)[0])
    assert torch.equal(mse_nll(mean[..., 0, 0, 0], target[..., 0, 0, 0]),
                       0.5 * (mean[..., 0, 0, 0] - target[..., 0, 0, 0]) ** 2)


@pytest.mark.parametrize("decoupled", [True, False])
def test_optimisers_are_fused_adamw_with_the_same_step(decoupled):
    w = torch.nn.Parameter(torch.tensor(np.linspace(-1, 1, 10), dtype=torch.float32))
    opt = adam([w], 1e-3, 1e-5, 1e-6, decoupled, eps_convention="torch")
    assert opt.param_groups[0]["fused"] is True
    ref = torch.nn.Parameter(w.detach().clone())
    plain = torch.optim.AdamW([ref], lr=1e-3, eps=1e-5, weight_decay=opt.param_groups[0]["weight_decay"])
    for _ in range(3):
        for p, o in ((w, opt), (ref, plain)):
            o.zero_grad()
            (p ** 2).sum().backward()
            o.step()
    assert torch.allclose(w, ref, rtol=1e-6, atol=1e-8)
