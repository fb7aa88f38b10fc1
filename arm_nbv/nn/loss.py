"""The logistic-normal colour model (paper Sec. III-B, Eq. 1–2).

Each RGB channel c ∈ (0, 1) is modelled as ``sigmoid(z)`` with ``z ~ N(μ, σ²)``. Training
minimises the negative log-likelihood of the ground truth ``y`` (clamped to
[0.001, 0.999]); inference draws samples of ``z`` through a sigmoid, whose mean is the
colour and whose variance (mean over channels) is the pixel's uncertainty in [0, 0.25].
"""

from __future__ import annotations

import torch

__all__ = ["CLAMP", "logistic_normal_nll", "sample_colour", "view_calibration_loss", "view_log_means",
           "view_log_ratio", "view_pair_ranking_loss", "view_ranking_loss"]

CLAMP = (0.001, 0.999)
"""Ground-truth channel values are clamped to this range before the logit."""


def logistic_normal_nll(mu: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor, beta: float = 0.0) -> torch.Tensor:
    """Per-pixel loss of Eq. 2, summed over the 3 channels.

    ``L = Σ_i ½ log σ_i² + log(y_i (1 − y_i)) + (logit(y_i) − μ_i)² / (2 σ_i²)``

    With ``beta`` > 0 each channel's term is weighted by ``sg(σ_i²)^beta`` (β-NLL,
    Seitzer et al., ICLR 2022; ``sg``: no gradient): the plain NLL lets a network give up
    on the mean where it predicts a large variance (the gradient on μ is divided by σ²);
    β = 0.5 divides it by σ only. The optimum of σ² for a given μ is unchanged.

    Args:
        mu: logit means μ ``(..., 3)``.
        logvar: logit log-variances log σ² ``(..., 3)``.
        target: ground-truth colour y ``(..., 3)`` in [0, 1].
        beta: the β-NLL exponent (0: Eq. 2 as it is).

    Returns:
        the loss of every pixel ``(...)``; average it for a batch.
    """
    y = target.clamp(*CLAMP)
    logit_y = torch.log(y) - torch.log1p(-y)
    per_channel = 0.5 * logvar + torch.log(y * (1.0 - y)) + (logit_y - mu) ** 2 / (2.0 * torch.exp(logvar))
    if beta:
        per_channel = per_channel * torch.exp(beta * logvar.detach())
    return per_channel.sum(-1)


def sample_colour(
    mu: torch.Tensor, logvar: torch.Tensor, samples: int = 100, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour and uncertainty from ``samples`` draws of the logit normal.

    Args:
        mu, logvar: ``(..., 3)``.
        samples: number of draws (the paper's 100).
        generator: seeds the draws (same generator state → same result).

    Returns:
        rgb ``(..., 3)`` (mean of the sigmoid samples) and uncertainty ``(...)``, the
        population variance of the samples averaged over channels, in [0, 0.25].
    """
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1, got {samples}")
    eps = torch.randn((samples, *mu.shape), generator=generator, dtype=mu.dtype, device=mu.device)
    c = torch.sigmoid(mu + torch.exp(0.5 * logvar) * eps)
    rgb = c.mean(0)
    var = c.var(0, unbiased=False) if samples > 1 else torch.zeros_like(rgb)
    return rgb, var.mean(-1).clamp(0.0, 0.25)


def view_log_means(mu: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor, samples: int = 64,
                   eps: float = 1e-5, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Each view's log mean uncertainty and log mean squared error, ``(V,)`` each.

    A planner ranks views by their mean uncertainty (:func:`sample_colour`, averaged over
    the view's pixels), so what it needs is that this mean follows the view's error; Eq. 2
    asks it of every pixel on its own, in logit space. For each view (leading index) this
    gives ``log(ū + eps)`` with ``ū`` the mean over its rays of the (unbiased) variance of
    ``samples`` reparameterised logit-normal draws, averaged over channels, and
    ``log(ē + eps)`` with ``ē`` the mean squared error of their mean colour against
    ``target``. Only the variance learns from terms built on them: μ enters detached and
    ``ē`` is a constant, so such a term cannot lower itself by rendering worse. With
    ``samples`` draws the sampled mean colour's own noise adds about ``ū / samples`` to ``ē``.

    Args:
        mu, logvar: ``(V, R, 3)``: V views of R rays each.
        target: ground-truth colour ``(V, R, 3)`` in [0, 1].
        samples: logit-normal draws per channel (≥ 2).
        eps: added to both means before the log (well below a view's typical error).
        generator: seeds the draws.
    """
    if mu.dim() != 3:
        raise ValueError(f"expected (views, rays, 3), got {tuple(mu.shape)}")
    if samples < 2:
        raise ValueError(f"samples must be ≥ 2, got {samples}")
    z = torch.randn((samples, *mu.shape), generator=generator, dtype=mu.dtype, device=mu.device)
    c = torch.sigmoid(mu.detach() + torch.exp(0.5 * logvar) * z)
    unc = c.var(0, unbiased=True).mean((-2, -1))
    err = ((c.mean(0).detach() - target) ** 2).mean((-2, -1))
    return torch.log(unc + eps), torch.log(err + eps)


def view_log_ratio(mu: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor, samples: int = 64,
                   eps: float = 1e-5, generator: torch.Generator | None = None) -> torch.Tensor:
    """Log ratio of each view's mean uncertainty to its mean squared error ``(V,)``:
    ``log(ū + eps) − log(ē + eps)`` of :func:`view_log_means` (same arguments)."""
    log_unc, log_err = view_log_means(mu, logvar, target, samples, eps, generator)
    return log_unc - log_err


def view_calibration_loss(mu: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor, samples: int = 64,
                          eps: float = 1e-5, generator: torch.Generator | None = None) -> torch.Tensor:
    """The square of :func:`view_log_ratio` for every view ``(V,)``; average it for a batch."""
    return view_log_ratio(mu, logvar, target, samples, eps, generator) ** 2


def view_ranking_loss(log_ratio: torch.Tensor, group: int) -> torch.Tensor:
    """How differently the views of one object are calibrated: ``log_ratio (V,)``
    (:func:`view_log_ratio`) in consecutive groups of ``group`` views of the same object,
    each group's spread about its own mean (mean square), averaged over the groups.

    What a planner needs of its utility is the order of an object's candidate views, not
    their scale: this term is zero when every view of an object is off by the same factor,
    and only then.
    """
    if group < 2 or log_ratio.dim() != 1 or len(log_ratio) % group:
        raise ValueError(f"need views in groups of ≥ 2 that divide their number, got {tuple(log_ratio.shape)} "
                         f"in groups of {group}")
    r = log_ratio.reshape(-1, group)
    return ((r - r.mean(1, keepdim=True)) ** 2).mean()


def view_pair_ranking_loss(log_unc: torch.Tensor, log_err: torch.Tensor, group: int,
                           scale: float = 0.1) -> torch.Tensor:
    """A pairwise alternative to :func:`view_ranking_loss` that asks for the order of an
    object's views alone, not that their ratios agree.

    ``log_unc`` and ``log_err`` ``(V,)`` (:func:`view_log_means`) come in consecutive groups
    of ``group`` views of the same object. For every pair of views of a group, the one with
    the larger error should have the larger uncertainty: the pair costs
    ``|Δ log ē| · scale · softplus(−Δ log ū / scale)`` with the differences taken from the
    larger-error view to the other, so a pair whose errors barely differ (and whose order
    the rays measure least surely) counts little, and one ordered by more than a few
    ``scale`` costs almost nothing. Mean over the pairs.
    """
    if group < 2 or log_unc.dim() != 1 or log_unc.shape != log_err.shape or len(log_unc) % group:
        raise ValueError(f"need views in groups of ≥ 2 that divide their number, got {tuple(log_unc.shape)} "
                         f"and {tuple(log_err.shape)} in groups of {group}")
    if scale <= 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    u, e = log_unc.reshape(-1, group), log_err.reshape(-1, group)
    du = u[:, :, None] - u[:, None, :]  # (objects, i, j): view i against view j
    de = e[:, :, None] - e[:, None, :]
    upper = torch.triu(torch.ones(group, group, dtype=torch.bool, device=u.device), 1)
    sign = torch.sign(de)
    cost = de.abs() * scale * torch.nn.functional.softplus(-sign * du / scale)
    return cost[:, upper].mean()
