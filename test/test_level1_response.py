"""The level-1 response with its hand-written backward (core.game._Level1Response), which
calibration's games use in place of autograd over the (S, E, M, Q, O) tensors.

Its forward must give the numbers of `_response` (the planner's path) and its backward the
gradient autograd takes through `_response`, for every combination of the utilities it
writes out.
"""
from __future__ import annotations

import pytest
import torch

from comm_planner.core import game as G

CONFIGS = {
    'default': G.GameConfig(),
    'benef': G.GameConfig(use_benef=True),
    'no_inquiry': G.GameConfig(use_inquiry=False, use_benef=True),
    'neither': G.GameConfig(use_inquiry=False, use_benef=False),
}


def _inputs(lead: tuple[int, ...], n_o: int, cfg: G.GameConfig, seed: int
            ) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    n_m = cfg._consts['md'].shape[0]
    base = (3.0 * torch.randn(*lead, n_o, generator=g, dtype=torch.float64)).requires_grad_()
    vf = (2.0 * torch.rand(*lead, n_m, n_o, generator=g, dtype=torch.float64)).requires_grad_()
    return base, vf


def _loss(lpm: torch.Tensor, inq: torch.Tensor, ben: torch.Tensor, seed: int) -> torch.Tensor:
    """A scalar that weighs every output with its own random weights (so no gradient term can
    hide behind a symmetric one)."""
    g = torch.Generator().manual_seed(seed + 1)
    return sum((torch.randn(x.shape, generator=g, dtype=torch.float64) * x).sum()
               for x in (lpm, inq, ben))


@pytest.mark.parametrize('name', sorted(CONFIGS))
def test_forward_is_the_response_and_backward_is_autograds(name):
    """Kills: a term of the backward dropped or with the wrong sign (the softmax's, the
    logsumexp's, the KL's path through the marginal, R_benef's direct term), a block boundary
    that skips or repeats rows (70 rows: two full blocks and a partial one)."""
    cfg = CONFIGS[name]
    base, vf = _inputs((2, 35), 9, cfg, 0)
    ref = G._response(base, vf, cfg)
    zero = torch.zeros(vf.shape[:-1], dtype=torch.float64)
    inq_ref = zero if ref.inquiry_md is None else ref.inquiry_md
    ben_ref = zero if ref.benef_md is None else ref.benef_md
    _loss(ref.log_p_obj_md, inq_ref, ben_ref, 0).backward()
    g_ref = (base.grad.clone(), vf.grad.clone())
    base.grad = vf.grad = None
    l1, lpm, inq, ben = G._Level1Response.apply(base, vf, cfg)
    torch.testing.assert_close(l1, ref.log_p_l1.detach(), rtol=0, atol=1e-14)
    torch.testing.assert_close(lpm, ref.log_p_obj_md.detach(), rtol=0, atol=1e-14)
    torch.testing.assert_close(inq, inq_ref.detach(), rtol=0, atol=1e-14)
    torch.testing.assert_close(ben, ben_ref.detach(), rtol=0, atol=1e-13)
    assert not l1.requires_grad
    _loss(lpm, inq, ben, 0).backward()
    for got, want in zip((base.grad, vf.grad), g_ref, strict=True):
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)
    if name != 'neither':
        assert vf.grad.abs().max() > 1e-3          # the check is not vacuous


@pytest.mark.parametrize('name', ['default', 'benef'])
def test_gradcheck(name):
    """The backward against finite differences of the forward (small shapes)."""
    cfg = CONFIGS[name]
    base, vf = _inputs((3,), 4, cfg, 1)

    def f(b: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        _, lpm, inq, ben = G._Level1Response.apply(b, v, cfg)
        return _loss(lpm, inq, ben, 1)
    assert torch.autograd.gradcheck(f, (base, vf))


def test_unused_outputs_need_no_gradient():
    """Only the object's marginal read downstream (inquiry and R_benef outputs unused): the
    backward gets None for them and gives autograd's gradient of the marginal alone."""
    cfg = CONFIGS['benef']
    base, vf = _inputs((40,), 7, cfg, 2)
    G._response(base, vf, cfg).log_p_obj_md.sum().backward()
    want = (base.grad.clone(), vf.grad.clone())
    base.grad = vf.grad = None
    G._Level1Response.apply(base, vf, cfg)[1].sum().backward()
    torch.testing.assert_close(base.grad, want[0], rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(vf.grad, want[1], rtol=1e-10, atol=1e-12)


def test_play_takes_it_only_with_a_gradient_and_the_default_inquiry():
    """The planner's game (no gradient) and the other inquiry modes run `_response` through
    autograd; a game with gradients under 'mi' runs the blocked form: both give the same
    choice distribution."""
    cfg = G.GameConfig(use_benef=True)
    g = torch.Generator().manual_seed(3)
    n_e, n_o, n_t = 5, 6, 8

    def r(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return scale * torch.rand(*shape, generator=g, dtype=torch.float64)
    t = G.SceneTensors(
        f_e0=r(n_e, 9), f_e=r(n_e, n_o, 9), f_o=r(n_e, n_o, 9),
        neg_thw_lead=-r(n_e, n_o, n_t, scale=4.0), neg_thw_delta=r(n_e, n_o, n_t) - 0.5,
        next_front=r(n_e, n_o), next_rear=r(n_e, n_o), next_md=r(n_e, n_o),
        c_ex=r(n_e, n_o), c_li=r(n_e, n_o), inv_scale_thwf=1.0, neg_thw_led=None,
        risk_lead=None, risk_lead_led=None, risk_virt=None, risk_virt_free=None)
    w = G.default_weights()
    with torch.inference_mode():
        ref = G.play(t, w, cfg)
    wg = G.Weights(*(x.clone().requires_grad_(True) for x in (w.theta_e, w.theta_o,
                                                              w.theta_sc)))
    got = G.play(t, wg, cfg)
    assert got.log_p_obj_given_ego_md.grad_fn is not None
    torch.testing.assert_close(got.log_p_ego.detach(), ref.log_p_ego, rtol=0, atol=1e-13)
    torch.testing.assert_close(got.inquiry_md.detach(), ref.inquiry_md, rtol=0, atol=1e-13)
    (got.log_p_ego[0] + got.log_p_obj_given_ego[0, 0]).backward()
    assert torch.isfinite(wg.theta_o.grad).all() and wg.theta_o.grad.abs().max() > 0


@pytest.mark.parametrize('name', ['default', 'neither'])
def test_far_unlikely_responses_keep_the_gradient_finite(name):
    """Object candidates whose reward lies hundreds of nats below the best (log P(o | e, m)
    below -709, where e^-log P overflows): the backward stays finite and equal to autograd's.
    Kills: logsumexp's derivative formed as P / e^lpm (NaN from inf x 0; found on NGSIM pair
    C010)."""
    cfg = CONFIGS[name]
    base, vf = _inputs((6,), 5, cfg, 4)
    with torch.no_grad():
        base[:, 0] -= 900.0
    ref = G._response(base, vf, cfg)
    assert ref.log_p_obj_md.min() < -709
    w = torch.rand(ref.log_p_obj_md.shape, generator=torch.Generator().manual_seed(5),
                   dtype=torch.float64)
    (w * ref.log_p_obj_md).sum().backward()
    want = (base.grad.clone(), vf.grad.clone())
    base.grad = vf.grad = None
    (w * G._Level1Response.apply(base, vf, cfg)[1]).sum().backward()
    for got, exp in zip((base.grad, vf.grad), want, strict=True):
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got, exp, rtol=1e-10, atol=1e-12)
