"""Rays, samples along them, and volume rendering (the emission–absorption model).

Along a ray ``o + t·d`` (unit ``d``, ``t`` in unit-cube lengths) with samples at
``t_1 < … < t_S`` and gaps ``δ_i = t_{i+1} − t_i`` (the last one reaching the far plane),
each sample of density ``σ_i`` and colour ``c_i`` contributes

    α_i = 1 − exp(−σ_i δ_i)                    (opacity of its segment)
    T_i = exp(−Σ_{j<i} σ_j δ_j)                 (transmittance: light reaching it)
    w_i = T_i α_i                               (its weight)

    C = Σ_i w_i c_i + T_{S+1} c_bg              (colour; c_bg beyond the far plane)
    D = Σ_i w_i t_i + T_{S+1} t_far             (expected distance)

``T`` is the exponential of an exclusive cumulative sum, which stays exact where some
``α`` are 1 (a cumulative product of ``1 − α`` does not, in its gradient).

Samples. ``inner`` samples are spread evenly from the near plane to ``|o| + √3``, past the
far side of the unit cube seen from the camera; ``outer`` samples are spread evenly in
``1/t`` from there to the far plane, so that their contracted spacing stays about even.
Training jitters each sample uniformly within its stratum. Samples in voxels the field
marks empty are not evaluated (their density is 0).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..camera import Intrinsics, rays
from .voxel_field import VoxelField, contract

__all__ = ["camera_rays", "sample_distances", "composite", "render_rays"]

SQRT3 = math.sqrt(3.0)
VISIBLE = 1e-3
"""Samples behind this transmittance are not interpolated (early ray termination)."""


def camera_rays(camera_to_world: np.ndarray, intrinsics: Intrinsics, center: np.ndarray,
                half_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays through every pixel centre of each camera, in unit-cube coordinates.

    Args:
        camera_to_world: ``(N, 4, 4)`` poses, OpenCV axes [m].
        center, half_size: the unit cube: ``u = (x − center) / half_size``.

    Returns:
        origins ``(N, H, W, 3)``, unit directions ``(N, H, W, 3)``, and ``(N, H, W)`` the
        length along the ray of one unit of depth along the optical axis (``1 / cos``).
    """
    origins, dirs, cos = [], [], []
    axis_w = np.asarray(camera_to_world)[:, :3, 2]
    for T, z in zip(np.asarray(camera_to_world, float), axis_w):
        o, d = rays(T, intrinsics)
        origins.append((o - center) / half_size)
        dirs.append(d)
        cos.append(d @ z)
    return (np.stack(origins).astype(np.float32), np.stack(dirs).astype(np.float32),
            (1.0 / np.stack(cos)).astype(np.float32))


def sample_distances(origins: torch.Tensor, near: float, far: float, inner: int, outer: int,
                     generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample distances ``(R, S)`` and their gaps ``δ`` ``(R, S)`` for rays from ``origins``
    ``(R, 3)`` (unit-cube lengths); ``generator`` jitters them within their strata."""
    R = origins.shape[0]
    mid = (origins.norm(dim=-1, keepdim=True) + SQRT3).clamp(min=near * 1.01, max=far * 0.99)

    def strata(n: int) -> torch.Tensor:
        k = torch.arange(n, dtype=torch.float32).expand(R, n)
        jitter = 0.5 if generator is None else torch.rand(R, n, generator=generator)
        return (k + jitter) / n

    t_in = near + (mid - near) * strata(inner)
    s = strata(outer)
    t_out = 1.0 / ((1.0 - s) / mid + s / far)
    t = torch.cat([t_in, t_out], 1)
    delta = torch.diff(t, dim=1, append=torch.full((R, 1), far))
    return t, delta.clamp_min(0.0)


def composite(sigma: torch.Tensor, colour: torch.Tensor, t: torch.Tensor, delta: torch.Tensor,
              background: torch.Tensor, far: float) -> dict[str, torch.Tensor]:
    """Volume rendering of ``R`` rays of ``S`` samples (the module docstring's sums).

    Args:
        sigma: ``(R, S)`` densities; colour ``(R, S, 3)``; t, delta ``(R, S)``;
            background ``(3,)`` colour in [0, 1].

    Returns:
        ``colour`` ``(R, 3)``, ``depth`` ``(R,)`` (unit-cube lengths), ``weights`` ``(R, S)``
        and ``opacity`` ``(R,)`` (``Σ w_i``).
    """
    tau = sigma * delta
    transmittance = torch.exp(-(torch.cumsum(tau, 1) - tau))
    weights = transmittance * (1.0 - torch.exp(-tau))
    opacity = weights.sum(1)
    rest = 1.0 - opacity
    rgb = (weights[..., None] * colour).sum(1) + rest[:, None] * background
    depth = (weights * t).sum(1) + rest * far
    return {"colour": rgb, "depth": depth, "weights": weights, "opacity": opacity}


def render_rays(field: VoxelField, origins: torch.Tensor, dirs: torch.Tensor, near: float, far: float,
                inner: int, outer: int, generator: torch.Generator | None = None,
                skip_empty: bool = True) -> dict[str, torch.Tensor]:
    """Render rays ``(R, 3)`` (unit-cube origins, unit directions) through ``field``:
    :func:`composite`'s outputs and ``optical_depth`` ``(R,)``, ``Σ σ_i δ_i`` over the
    samples the ray sees.

    Only samples the ray still sees (transmittance above ``VISIBLE``, estimated from each
    sample's nearest vertex) are interpolated, and with ``skip_empty`` only those in
    occupied voxels; the others count as empty.
    """
    t, delta = sample_distances(origins, near, far, inner, outer, generator)
    R, S = t.shape
    points = contract(origins[:, None, :] + t[..., None] * dirs[:, None, :]).reshape(-1, 3)
    if skip_empty:
        occupied = field.is_occupied(points)
        keep = occupied.nonzero().squeeze(1)
        tau = torch.zeros(R * S).index_put((keep,), field.nearest_density(points[keep])).view(R, S) * delta
    else:
        occupied = None
        tau = field.nearest_density(points).view(R, S) * delta
    seen = torch.exp(-(torch.cumsum(tau, 1) - tau)).view(-1) > VISIBLE
    keep = (seen if occupied is None else occupied & seen).nonzero().squeeze(1)
    sig, col = field.query(points[keep])
    sigma = torch.zeros(R * S).index_put((keep,), sig)
    colour = torch.zeros(R * S, 3).index_put((keep,), col)
    out = composite(sigma.view(R, S), colour.view(R, S, 3), t, delta, torch.sigmoid(field.background), far)
    out["optical_depth"] = (sigma.view(R, S) * delta).sum(1)
    return out
