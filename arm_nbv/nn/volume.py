"""The volume-rendering variant of the renderer (PixelNeRF-style) and the *Entropy*
uncertainty of Lee et al. (RA-L 2022), the paper's first calibration baseline.

Same encoder, same MLP_feat and same weighted mean/variance pooling as
:class:`~arm_nbv.nn.network.UncertaintyNetwork` (inherited, not copied); instead of the
LSTM marcher, a density + colour head reads the pooled feature at points sampled along
each ray, and the colour is alpha-composited (Mildenhall et al. 2020):

- coarse: ``coarse_samples`` (64) stratified samples in ``[near, far]`` (normalised
  frame, see :mod:`arm_nbv.nn.config`); jittered in training, bin centres at inference;
- fine: ``fine_samples`` (32) more, importance-sampled from the coarse weights by
  inverse-CDF sampling; the head is evaluated on all 96 points. One head serves both
  passes (the brief's "density and colour from the same encoder and feature MLP"), so the
  coarse points' pooled features are reused instead of recomputed — the cheaper, fairer
  side of the speed comparison;
- ``w_i = T_i (1 − exp(−σ_i δ_i))``, ``T_i = Π_{j<i} exp(−σ_j δ_j)``; colour ``Σ w_i c_i``;
  depth ``Σ w_i t_i / Σ w_i``; the last interval extends to infinity (NeRF's 1e10).

Training (PixelNeRF): mean squared colour error of the coarse plus the fine rendering.
Uncertainty (*Entropy*): the entropy of the normalised weights along the ray,
``H = −Σ p_i log p_i``, ``p_i = w_i / Σ_j w_j`` over the 96 samples: 0 when one sample
holds all the weight, ``log n`` when n samples share it evenly. It measures how unsure the
density is about *where* the surface is, not how wrong the colour will be (the paper's
point in Sec. IV-B).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .. import config as config_io
from ..errors import CheckpointError, ConfigError
from .checkpoint import write_atomically
from .config import ModelConfig
from .network import References, UncertaintyNetwork
from .render import EncodedReferences, Renderer

log = logging.getLogger(__name__)

__all__ = ["VolumeConfig", "VolumeNetwork", "VolumeOutput", "VolumeRenderer", "ray_entropy", "composite",
           "sample_pdf", "volume_loss", "training_loss", "save_volume_checkpoint", "read_volume_checkpoint",
           "load_volume_model", "volume_twin", "compare_with_volume", "VOLUME_FORMAT"]

VOLUME_FORMAT = "arm-nbv-volume-renderer"


@dataclass(frozen=True)
class VolumeConfig:
    """Sampling and head of the volume-rendering variant."""

    coarse_samples: int = 64
    """Stratified samples per ray of the coarse pass (PixelNeRF's 64)."""
    fine_samples: int = 32
    """Importance samples per ray of the fine pass (PixelNeRF's 32)."""
    head_hidden: int = 64
    """Width of the two hidden layers of the density + colour head."""
    entropy_eps: float = 1e-10
    """Guards the logarithm of the entropy and the weight normalisation."""

    def __post_init__(self):
        if self.coarse_samples < 2:
            raise ValueError(f"coarse_samples must be ≥ 2, got {self.coarse_samples}")
        if self.fine_samples < 0:
            raise ValueError(f"fine_samples must be ≥ 0, got {self.fine_samples}")

    @property
    def total_samples(self) -> int:
        return self.coarse_samples + self.fine_samples


def ray_entropy(weights: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Entropy [nats] of the weights along the last axis, normalised to sum to 1.

    ``weights (..., S)`` ≥ 0 → ``(...)``; a ray with no weight at all has entropy 0.
    """
    w = weights.clamp(min=0.0)
    p = w / (w.sum(-1, keepdim=True) + eps)
    return -(p * torch.log(p + eps)).sum(-1)


def composite(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Alpha compositing of samples sorted along each ray.

    Args:
        sigma: densities ``(..., S)`` ≥ 0 [1 / normalised unit].
        rgb: colours ``(..., S, 3)`` in [0, 1].
        t: sample distances ``(..., S)``, increasing.

    Returns:
        colour ``(..., 3)``, depth ``(...)`` (weight-averaged t) and weights ``(..., S)``.
    """
    delta = torch.cat([t[..., 1:] - t[..., :-1], torch.full_like(t[..., :1], 1e10)], -1)
    alpha = 1.0 - torch.exp(-sigma * delta)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha[..., :-1] + 1e-10], -1), -1)
    weights = alpha * trans
    colour = (weights[..., None] * rgb).sum(-2)
    depth = (weights * t).sum(-1) / (weights.sum(-1) + 1e-10)
    return colour, depth, weights


def sample_pdf(bins: torch.Tensor, weights: torch.Tensor, n: int, generator: torch.Generator | None = None,
               deterministic: bool = True) -> torch.Tensor:
    """Inverse-CDF sampling of ``n`` distances per ray from a piecewise-constant density.

    Args:
        bins: bin edges ``(..., B + 1)``, increasing.
        weights: mass of each bin ``(..., B)`` ≥ 0 (need not sum to 1).
        n: samples per ray.
        deterministic: evenly spaced quantiles (inference); else uniform random ones.

    Returns:
        sorted distances ``(..., n)`` inside ``[bins[0], bins[-1]]``.
    """
    w = weights.clamp(min=0.0) + 1e-5  # never an empty pdf
    pdf = w / w.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, -1)], -1).clamp(max=1.0)
    shape = (*cdf.shape[:-1], n)
    if deterministic:
        u = torch.linspace(0.5 / n, 1.0 - 0.5 / n, n, dtype=cdf.dtype, device=cdf.device).expand(shape)
    else:
        u = torch.rand(shape, generator=generator, dtype=cdf.dtype, device=cdf.device)
    u = u.contiguous()
    idx = torch.searchsorted(cdf, u, right=True)
    below = (idx - 1).clamp(min=0, max=cdf.shape[-1] - 1)
    above = idx.clamp(max=cdf.shape[-1] - 1)
    cdf_lo, cdf_hi = torch.gather(cdf, -1, below), torch.gather(cdf, -1, above)
    bin_lo, bin_hi = torch.gather(bins, -1, below), torch.gather(bins, -1, above)
    denom = torch.where(cdf_hi - cdf_lo < 1e-5, torch.ones_like(cdf_hi), cdf_hi - cdf_lo)
    samples = bin_lo + (u - cdf_lo) / denom * (bin_hi - bin_lo)
    return torch.sort(samples, -1).values


@dataclass(frozen=True)
class VolumeOutput:
    """What :meth:`VolumeNetwork.forward` returns for rays ``(V, R)``."""

    rgb: torch.Tensor
    """fine colour ``(V, R, 3)``."""
    rgb_coarse: torch.Tensor
    """coarse colour ``(V, R, 3)``."""
    depth: torch.Tensor
    """weight-averaged distance along the ray ``(V, R)`` (normalised units)."""
    weights: torch.Tensor
    """compositing weights of the coarse + fine samples ``(V, R, S)``, sorted by distance."""
    entropy: torch.Tensor
    """entropy of the normalised weights ``(V, R)`` [nats], in [0, log S]."""


class VolumeNetwork(UncertaintyNetwork):
    """Encoder + MLP_feat + pooling of :class:`UncertaintyNetwork`, with a density +
    colour head and coarse/fine volume rendering in place of the LSTM marcher."""

    def __init__(self, config: ModelConfig | None = None, volume: VolumeConfig | None = None):
        super().__init__(config)
        del self.lstm, self.step_head, self.mlp_out  # the marcher is what this variant replaces
        self.volume = volume or VolumeConfig()
        h = self.volume.head_hidden
        self.head = nn.Sequential(nn.Linear(self.pooled_dim, h), nn.ReLU(inplace=True),
                                  nn.Linear(h, h), nn.ReLU(inplace=True), nn.Linear(h, 4))

    def _field(self, t: torch.Tensor, origins: torch.Tensor, directions: torch.Tensor,
               refs: References) -> tuple[torch.Tensor, torch.Tensor]:
        """Density ``(V, R, S)`` and colour ``(V, R, S, 3)`` at distances ``t (V, R, S)``."""
        V, R, S = t.shape
        points = origins[:, :, None, :] + t[..., None] * directions[:, :, None, :]
        dirs = directions[:, :, None, :].expand(V, R, S, 3)
        agg = self.aggregate(points.reshape(V, R * S, 3), dirs.reshape(V, R * S, 3), refs)
        out = self.head(agg).reshape(V, R, S, 4)
        return F.softplus(out[..., 0] - 1.0), torch.sigmoid(out[..., 1:])

    def forward(self, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                generator: torch.Generator | None = None, perturb: bool | None = None) -> VolumeOutput:
        """Render rays ``(V, R, 3)`` (normalised frame, unit directions).

        ``perturb`` (default: ``self.training``) jitters the coarse samples inside their
        strata and draws the fine ones at random quantiles.
        """
        cfg, vol = self.config, self.volume
        perturb = self.training if perturb is None else perturb
        V, R, _ = origins.shape
        n = vol.coarse_samples
        edges = torch.linspace(cfg.near, cfg.far, n + 1, dtype=origins.dtype, device=origins.device)
        if perturb:
            u = torch.rand((V, R, n), generator=generator, dtype=origins.dtype, device=origins.device)
        else:
            u = torch.full((V, R, n), 0.5, dtype=origins.dtype, device=origins.device)
        t_c = edges[:-1] + (edges[1:] - edges[:-1]) * u
        sigma_c, rgb_c = self._field(t_c, origins, directions, refs)
        colour_c, depth_c, weights_c = composite(sigma_c, rgb_c, t_c)
        if vol.fine_samples == 0:
            return VolumeOutput(colour_c, colour_c, depth_c, weights_c, ray_entropy(weights_c, vol.entropy_eps))
        mids = 0.5 * (t_c[..., 1:] + t_c[..., :-1])
        t_f = sample_pdf(mids, weights_c[..., 1:-1].detach(), vol.fine_samples, generator, deterministic=not perturb)
        sigma_f, rgb_f = self._field(t_f.detach(), origins, directions, refs)
        t_all, order = torch.sort(torch.cat([t_c, t_f.detach()], -1), -1)
        sigma = torch.gather(torch.cat([sigma_c, sigma_f], -1), -1, order)
        rgb = torch.gather(torch.cat([rgb_c, rgb_f], -2), -2, order[..., None].expand(*order.shape, 3))
        colour, depth, weights = composite(sigma, rgb, t_all)
        return VolumeOutput(colour, colour_c, depth, weights, ray_entropy(weights, vol.entropy_eps))


def volume_loss(output: VolumeOutput, target: torch.Tensor) -> torch.Tensor:
    """PixelNeRF's loss: mean squared error of the coarse and of the fine colour ``(..., 3)``."""
    return F.mse_loss(output.rgb_coarse, target) + F.mse_loss(output.rgb, target)


def training_loss(model: VolumeNetwork, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                  target: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """:func:`volume_loss` of rays ``(V, R, 3)`` against their colours ``target (V, R, 3)``
    (samples jittered when the model is in training mode)."""
    return volume_loss(model(origins, directions, refs, generator=generator), target)


class VolumeRenderer(Renderer):
    """:class:`~arm_nbv.nn.render.Renderer` for a :class:`VolumeNetwork`: same ``encode``,
    ``render`` and ``utility``; the uncertainty is the per-pixel ray entropy [nats].
    ``render``'s ``steps``, ``samples`` and ``seed`` are unused (no marcher, no colour draws).

    Args:
        model: the volume network (required: no volume model ships with the package).
        chunk_points: rays × references × samples evaluated together (bounds memory).
    """

    def __init__(self, model: VolumeNetwork, device: str | torch.device = "cpu", chunk_points: int = 600_000):
        if not isinstance(model, VolumeNetwork):
            raise TypeError(f"VolumeRenderer needs a VolumeNetwork, got {type(model).__name__}")
        super().__init__(model, device=device)
        self.chunk_points = int(chunk_points)

    def _rays_per_chunk(self, references: int) -> int:
        return self.chunk_points // (max(1, references) * self.model.volume.total_samples)

    def _evaluate(self, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                  encoded: EncodedReferences, *, steps: int | None, samples: int,
                  generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.model(origins, directions, refs, perturb=False)
        return out.rgb, out.entropy, out.depth


def save_volume_checkpoint(path: str | os.PathLike, model: VolumeNetwork, meta: dict[str, Any] | None = None,
                           optimizer: dict | None = None, step: int = 0) -> None:
    """Write a volume model (weights + both configs; optimizer state for training
    checkpoints) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"format": VOLUME_FORMAT, "version": 1, "config": config_io.to_dict(model.config),
            "volume": config_io.to_dict(model.volume),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "meta": dict(meta or {}), "step": int(step)}
    if optimizer is not None:
        blob["optimizer"] = optimizer
    write_atomically(blob, path)


def read_volume_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The raw dict of a volume checkpoint; anything else is a :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint; train one with `arm-nbv train --method entropy`")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != VOLUME_FORMAT:
        raise CheckpointError(f"{path}: not a volume-rendering checkpoint (format '{VOLUME_FORMAT}'); "
                              f"an LSTM renderer checkpoint loads with arm_nbv.nn.load_model")
    return blob


def load_volume_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> VolumeNetwork:
    """The :class:`VolumeNetwork` of a checkpoint written by :func:`save_volume_checkpoint`."""
    blob = read_volume_checkpoint(path)
    try:
        cfg = config_io.from_dict(ModelConfig, blob["config"], source=f"{path}:config")
        vol = config_io.from_dict(VolumeConfig, blob["volume"], source=f"{path}:volume")
    except ConfigError as exc:
        raise CheckpointError(f"{path}: its config does not fit this version of arm-nbv: {exc}") from None
    model = VolumeNetwork(cfg, vol)
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: weights do not match its config: {exc}") from None
    return model.to(device).eval()


def volume_twin(model: UncertaintyNetwork, volume: VolumeConfig | None = None) -> VolumeNetwork:
    """A :class:`VolumeNetwork` with ``model``'s encoder and MLP_feat weights (and a fresh
    density + colour head): the same encoder on the same inputs, for speed comparisons."""
    twin = VolumeNetwork(model.config, volume)
    missing, _ = twin.load_state_dict(model.state_dict(), strict=False)
    if any(not k.startswith("head.") for k in missing):
        raise CheckpointError(f"cannot share the encoder and MLP_feat: missing {missing}")
    return twin.to(next(model.parameters()).device).eval()


def compare_with_volume(model: UncertaintyNetwork, images: np.ndarray, camera_to_world: np.ndarray, intrinsics,
                        candidate_poses: np.ndarray, scene_center, scene_radius: float, repeats: int = 3,
                        volume: VolumeConfig | None = None, **utility_kwargs) -> dict[str, float]:
    """Time scoring ``candidate_poses`` with the LSTM renderer and with its volume-rendering
    twin (same encoder and MLP_feat weights, :func:`volume_twin`), on the same inputs,
    alternating the two ``repeats`` times; encoding is included in both.

    ``utility_kwargs`` go to :meth:`Renderer.utility` of both (rays per view, references...).
    Returns medians [s] and ``speedup_vs_volume`` = volume / LSTM.
    """
    import time

    lstm = Renderer(model, device=next(model.parameters()).device)
    vol = VolumeRenderer(volume_twin(model, volume), device=lstm.device)

    def run(r: Renderer) -> float:
        t = time.perf_counter()
        enc = r.encode(images, camera_to_world, intrinsics, scene_center=scene_center, scene_radius=scene_radius)
        r.utility(enc, candidate_poses, **utility_kwargs)
        return time.perf_counter() - t

    run(lstm), run(vol)  # warm-up (allocations, lazy initialisation)
    t_lstm, t_vol = [], []
    for _ in range(max(1, int(repeats))):
        t_lstm.append(run(lstm))
        t_vol.append(run(vol))
    m_lstm, m_vol = float(np.median(t_lstm)), float(np.median(t_vol))
    return {"lstm_s": m_lstm, "volume_s": m_vol, "speedup_vs_volume": m_vol / m_lstm,
            "volume_coarse_samples": vol.model.volume.coarse_samples, "volume_fine_samples": vol.model.volume.fine_samples,
            "lstm_steps": int(utility_kwargs.get("steps") or model.config.steps)}
