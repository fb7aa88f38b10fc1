"""The settings of an offline field fit (:class:`FieldConfig`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FieldConfig:
    """How a voxel-grid radiance field is fitted to a set of posed images."""

    iterations: int = 850
    """Optimisation steps, each on one batch of random rays."""
    minutes: float | None = None
    """Wall-clock budget [min]; the fit ends at whichever of ``iterations`` and ``minutes``
    comes first, and the schedules (learning rate, grid growth) follow that progress."""
    rays_per_batch: int = 2048
    """Training rays per step, drawn uniformly from every non-arm pixel of every image."""
    inner_samples: int = 96
    """Samples per ray, evenly spaced from the near plane to beyond the unit cube."""
    outer_samples: int = 32
    """Samples per ray, evenly spaced in inverse distance from there to the far plane."""
    resolutions: tuple[int, ...] = (64, 96, 128)
    """Grid vertices per axis over the contracted cube [-2, 2]³, coarse to fine."""
    grow_at: tuple[float, ...] = (0.15, 0.35)
    """Fraction of the fit at which the grid grows to the next of ``resolutions``."""
    inner_scale: float = 1.5
    """Half-size of the unit cube in object radii: the region held at full resolution."""
    learning_rate: float = 0.1
    """Adam step size on the grids at the start of the fit."""
    final_learning_rate: float = 0.01
    """... and at its end (exponential decay between the two)."""
    alpha_init: float = 1e-4
    """Opacity of one fine voxel step in the initial field, where a camera sees it (the
    rest starts empty)."""
    mean_colour_init: bool = True
    """Start every vertex's colour and the background at the mean colour of the pixels fitted
    (the best constant under the squared error) instead of grey; what no training ray
    reaches keeps it."""
    min_views: int = 2
    """Vertices fewer training cameras see than this start, and stay, empty (what a single
    view sees can hold floaters that fit that view alone)."""
    skip_threshold: float = 1e-3
    """Voxels whose (dilated) opacity over one step is below this are skipped."""
    skip_after: float = 0.15
    """Fraction of the fit after which empty space is skipped (refreshed every 50 steps), and samples a ray no longer sees."""
    tv_weight: float = 1e-5
    """Weight of the total variation of the density over random voxels (floaters)."""
    opacity_weight: float = 0.01
    """Weight of the mean optical depth of the rays (``Σ σ_i δ_i`` over what they see): an L1
    prior that clears the fog a few views leave in free space."""
    depth_weight: float = 0.0
    """Weight of the L1 loss between rendered and simulator depth [unit-cube lengths];
    0 fits the colour alone."""
    seed: int = 0
    """Seeds the ray batches and the sample jitter."""

    def __post_init__(self):
        if self.iterations < 1 or self.rays_per_batch < 1 or self.inner_samples < 2 or self.outer_samples < 1:
            raise ValueError("iterations, rays_per_batch and outer_samples must be at least 1, inner_samples at least 2")
        if self.minutes is not None and not self.minutes > 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")
        if not self.resolutions or any(r < 8 for r in self.resolutions):
            raise ValueError(f"resolutions must be at least 8 vertices per axis, got {self.resolutions}")
        if len(self.grow_at) != len(self.resolutions) - 1 or list(self.grow_at) != sorted(self.grow_at):
            raise ValueError(f"grow_at needs one increasing fraction per grid growth, got {self.grow_at} "
                             f"for resolutions {self.resolutions}")
        if not self.inner_scale > 0:
            raise ValueError(f"inner_scale must be positive, got {self.inner_scale}")
