"""The *Confidence* calibration baseline (Rosu & Behnke, NeuralMVS 2021), adapted as in
the paper (Sec. IV-B): the same network as ours, trained with their confidence loss in
place of Eq. 2, under the same conditions.

The network is :class:`~arm_nbv.nn.network.UncertaintyNetwork` unchanged: of MLP_out's
six outputs, the first three are read as colour logits (``rgb = sigmoid(μ)``) and the
mean of the other three (the head that gives log σ² in ours, soft-clamped to
``[logvar_min, logvar_max]``) as the negated logit of one confidence per pixel,
``q = sigmoid(−mean(s))`` ∈ (0, 1). Loss (their blend of prediction and ground truth)::

    L = mean_c | y_c − (q · rgb_c + (1 − q) · y_c) |  +  λ (1 − q)²,   λ = 0.1

i.e. ``q · mean|rgb − y| + λ (1 − q)²``, minimised by ``q = 1 − mean|rgb − y| / (2λ)``
(clipped to [0, 1]): a confident pixel is one whose colour error is small. The
uncertainty of a pixel is ``1 − q``. Checkpoints are ordinary renderer checkpoints
(:func:`arm_nbv.nn.save_checkpoint`, ``meta["method"] = "confidence"``).
"""

from __future__ import annotations

import numpy as np
import torch

from .network import References, UncertaintyNetwork
from .render import EncodedReferences, Renderer

__all__ = ["CONFIDENCE_WEIGHT", "confidence_from_head", "confidence_loss", "training_loss", "ConfidenceRenderer"]

CONFIDENCE_WEIGHT = 0.1
"""λ of the confidence regulariser (the value of the NeU-NBV authors' re-implementation)."""


def confidence_from_head(logvar: torch.Tensor) -> torch.Tensor:
    """Confidence ``(...)`` in (0, 1) from the second head's outputs ``(..., 3)``."""
    return torch.sigmoid(-logvar.mean(-1))


def confidence_loss(rgb: torch.Tensor, confidence: torch.Tensor, target: torch.Tensor,
                    weight: float = CONFIDENCE_WEIGHT) -> torch.Tensor:
    """Per-pixel confidence loss ``(...)`` of colour ``rgb (..., 3)``, confidence ``(...)``
    and ground truth ``target (..., 3)`` (see the module docstring)."""
    q = confidence[..., None]
    blend = q * rgb + (1.0 - q) * target
    return (target - blend).abs().mean(-1) + weight * (1.0 - confidence) ** 2


def training_loss(model: UncertaintyNetwork, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                  target: torch.Tensor, weight: float = CONFIDENCE_WEIGHT) -> torch.Tensor:
    """Mean confidence loss of rays ``(V, R, 3)`` against their colours ``target (V, R, 3)``."""
    mu, logvar, _ = model(origins, directions, refs)
    return confidence_loss(torch.sigmoid(mu), confidence_from_head(logvar), target, weight).mean()


class ConfidenceRenderer(Renderer):
    """:class:`~arm_nbv.nn.render.Renderer` for a network trained with the confidence
    loss: colour ``sigmoid(μ)``, uncertainty ``1 − q`` ∈ (0, 1); ``render``'s ``samples``
    and ``seed`` are unused (no colour draws)."""

    def __init__(self, model: UncertaintyNetwork, device: str | torch.device = "cpu", chunk_rays: int = 60_000):
        super().__init__(model, device=device, chunk_rays=chunk_rays)

    def _evaluate(self, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                  encoded: EncodedReferences, *, steps: int | None, samples: int,
                  generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, logvar, t = self.model(origins, directions, refs, steps=steps)
        return torch.sigmoid(mu), 1.0 - confidence_from_head(logvar), t
