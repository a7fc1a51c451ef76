"""Information measures over discrete distributions given as log-probabilities (torch, nats).

Paper: KL divergence of eq:preju / eq:obj_clar / eq:sc pride, mutual information of
eq:sc info-inqui, entropy of eq:stereo / eq:anxiety (appendix A).

Symbols (code -> paper):
    log_p, log_q   log P(x), log Q(x) along `dim`             (natural log)
    kl(p || q)     D_KL[P || Q] = sum_x P(x) (log P(x) - log Q(x))     [nats]
    entropy(p)     H(P) = -sum_x P(x) log P(x)                          [nats]
    mi             I(X; Y) = sum_x P(x) D_KL[P(Y | x) || P(Y)]          [nats]

Zero mass is explicit, never smoothed with an eps: a term with P(x) = 0 (log P(x) = -inf)
contributes exactly 0 (the convention 0 log 0 = 0), also in the gradient; a term with P(x) > 0
and Q(x) = 0 makes the KL +inf. All functions are differentiable with torch autograd and free of
NaN gradients at zero-mass entries.
"""
from __future__ import annotations

import torch

NEG_INF = float('-inf')


def log_normalize(log_w: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Normalise unnormalised log-weights along `dim`: log_w - logsumexp(log_w)."""
    return log_w - torch.logsumexp(log_w, dim=dim, keepdim=True)


def _masked_log_ratio(log_p: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """log_p - log_q where P > 0, and 0 where P = 0 (so -inf - -inf never reaches a product)."""
    support = log_p > NEG_INF
    diff = torch.where(support, log_p - log_q, torch.zeros((), dtype=log_p.dtype))
    return diff


def kl(log_p: torch.Tensor, log_q: torch.Tensor, dim: int = -1,
       p: torch.Tensor | None = None) -> torch.Tensor:
    """D_KL[P || Q] along `dim` from log-probabilities (broadcasting), in nats.

    Terms with P(x) = 0 are 0; P(x) > 0 with Q(x) = 0 gives +inf. Result >= 0 up to rounding
    (clamped at 0 so that rounding never yields a tiny negative divergence). p: exp(log_p)
    when the caller has it already (of log_p's own shape), else computed here.
    """
    log_p, log_q = torch.broadcast_tensors(log_p, log_q)
    terms = (torch.exp(log_p) if p is None else p) * _masked_log_ratio(log_p, log_q)
    return terms.sum(dim=dim).clamp(min=0.0)


def entropy(log_p: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """H(P) along `dim` from log-probabilities, in nats (0 log 0 = 0)."""
    support = log_p > NEG_INF
    safe = torch.where(support, log_p, torch.zeros((), dtype=log_p.dtype))
    return -(torch.exp(log_p) * safe).sum(dim=dim)


def mutual_information(log_p_y_given_x: torch.Tensor, log_p_x: torch.Tensor) -> torch.Tensor:
    """I(X; Y) = sum_x P(x) D_KL[P(Y | x) || P(Y)], P(Y) = sum_x P(x) P(Y | x)  (eq:sc info-inqui).

    log_p_y_given_x: (..., nX, nY) log P(y | x); log_p_x: (nX,) or broadcastable to (..., nX).
    Returns (...,) in nats, 0 <= I <= H(X).
    """
    log_px = log_p_x.unsqueeze(-1)
    log_py = torch.logsumexp(log_px + log_p_y_given_x, dim=-2, keepdim=True)     # (..., 1, nY)
    kls = kl(log_p_y_given_x, log_py, dim=-1)                                       # (..., nX)
    px = torch.exp(log_p_x)
    return (px * kls).sum(dim=-1)
