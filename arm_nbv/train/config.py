"""The settings of one training run (:class:`TrainConfig`, written to ``train_config.json``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..nn.config import ModelConfig

__all__ = ["TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run (written to ``train_config.json``)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """The architecture (stored in every checkpoint)."""
    steps: int = 10_000
    """Optimisation steps; the learning-rate schedule spans them."""
    lr: float = 5e-4
    """Peak learning rate of Adam."""
    lr_min: float = 2e-5
    """Learning rate at the end of the cosine decay."""
    warmup_steps: int = 200
    """Linear warm-up from 0 to ``lr``."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    grad_clip: float = 1.0
    """Gradient norm clip."""
    objects_per_batch: int = 4
    """Objects (each with its own target and references) per step."""
    rays_per_object: int = 256
    """Random target pixels per object per step."""
    min_references: int = 3
    """Fewest references per sample."""
    max_references: int = 5
    """Most references per sample (the number is drawn per step)."""
    depth_weight: float = 1.0
    """Weight of an auxiliary L1 loss between the marcher's final t and the rendered depth
    along the ray (normalised units). Not in the paper (its Eq. 2 alone: set 0); with it
    the LSTM marcher learns where surfaces are within a CPU budget instead of days."""
    nll_beta: float = 0.0
    """β of the β-NLL weighting of Eq. 2 (:func:`arm_nbv.nn.loss.logistic_normal_nll`); 0 is
    the paper's loss."""
    view_weight: float = 0.0
    """Weight of a view-level calibration term (:func:`arm_nbv.nn.loss.view_calibration_loss`):
    each target view's mean uncertainty over its rays against their mean squared error, on
    a log scale, training the variance only. Not in the paper (0: Eq. 2 alone); it asks
    for what a planner reads, a view's mean uncertainty that ranks as its error does."""
    view_samples: int = 64
    """Logit-normal draws per channel for that term."""
    views_per_object: int = 1
    """Target views drawn per object of a step, each with its own references: the step's
    ``objects_per_batch`` entries are ``objects_per_batch / views_per_object`` objects,
    each ``views_per_object`` times."""
    rank_weight: float = 0.0
    """Weight of a term on how an object's views rank (:func:`arm_nbv.nn.loss.view_ranking_loss`:
    the spread of their log ratios of mean uncertainty to error about the object's own
    mean), training the variance only; needs ``views_per_object`` ≥ 2. 0: off."""
    rank_loss: Literal["spread", "pairs"] = "spread"
    """Which ranking term ``rank_weight`` weighs: ``"spread"`` (:func:`arm_nbv.nn.loss.view_ranking_loss`)
    or ``"pairs"`` (:func:`arm_nbv.nn.loss.view_pair_ranking_loss`: only the order of each
    pair of an object's views, by their errors)."""
    rank_scale: float = 0.1
    """The log-uncertainty margin of the ``"pairs"`` term."""
    object_rays: float = 0.0
    """Fraction of each object's rays drawn among the pixels where the target view sees the
    object (its mask), the rest uniformly over the image; 0 draws all uniformly. The object
    is a small part of most views; this gives it more of the gradient without changing the
    per-pixel optimum of Eq. 2."""
    nearest_probability: float = 0.5
    """Probability to draw the references among the target's ``nearest_pool`` nearest views."""
    nearest_pool: int = 10
    """Size of that pool."""
    train_only: tuple[str, ...] = ()
    """Train only these modules of the network (names as in ``UncertaintyNetwork``, e.g.
    ``("mlp_out",)``), the rest frozen; empty trains everything. With ``mlp_out`` alone
    the march, and so the depth, stays as it was: a stage that retunes the colour and the
    uncertainty read at the final point, and costs a forward pass of the march per step."""
    seed: int = 0
    """Seeds the initial weights and every draw."""
    log_every: int = 25
    """Steps between CSV rows (averages since the previous row)."""
    checkpoint_minutes: float = 5.0
    """Minutes between checkpoints."""

    def __post_init__(self):
        if not 1 <= self.min_references <= self.max_references:
            raise ValueError(f"need 1 ≤ min_references ≤ max_references, got {self.min_references}, "
                             f"{self.max_references}")
        if self.steps < 1 or self.objects_per_batch < 1 or self.rays_per_object < 1:
            raise ValueError("steps, objects_per_batch and rays_per_object must be ≥ 1")
        if not 0.0 <= self.nearest_probability <= 1.0:
            raise ValueError(f"nearest_probability is a probability in [0, 1], got {self.nearest_probability}")
        if not 0.0 <= self.object_rays <= 1.0:
            raise ValueError(f"object_rays is a fraction in [0, 1], got {self.object_rays}")
        if any(not isinstance(m, str) or not m for m in self.train_only):
            raise ValueError(f"train_only names modules of the network, got {self.train_only!r}")
        if self.view_weight < 0 or self.view_samples < 2:
            raise ValueError(f"need view_weight ≥ 0 and view_samples ≥ 2, got {self.view_weight}, {self.view_samples}")
        if self.views_per_object < 1 or self.objects_per_batch % self.views_per_object:
            raise ValueError(f"views_per_object must be ≥ 1 and divide objects_per_batch ({self.objects_per_batch}), "
                             f"got {self.views_per_object}")
        if self.rank_weight < 0 or (self.rank_weight > 0 and self.views_per_object < 2):
            raise ValueError(f"rank_weight ≥ 0 ranks the views of one object: it needs views_per_object ≥ 2, "
                             f"got rank_weight {self.rank_weight} with views_per_object {self.views_per_object}")
        if self.rank_loss not in ("spread", "pairs") or self.rank_scale <= 0:
            raise ValueError(f"rank_loss is 'spread' or 'pairs' and rank_scale > 0, got {self.rank_loss!r}, "
                             f"{self.rank_scale}")
        if self.depth_weight < 0 or not 0.0 <= self.nll_beta <= 1.0:
            raise ValueError(f"need depth_weight ≥ 0 and 0 ≤ nll_beta ≤ 1, got {self.depth_weight}, {self.nll_beta}")
