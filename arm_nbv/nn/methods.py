"""The three uncertainty methods compared in the paper's Table I, behind one interface.

- ``ours``: :class:`~arm_nbv.nn.network.UncertaintyNetwork` trained with the
  logistic-normal NLL (Eq. 2); uncertainty = variance of the sampled colour.
- ``entropy`` (Lee et al.): :class:`~arm_nbv.nn.volume.VolumeNetwork` (same encoder and
  MLP_feat, volume rendering) trained with PixelNeRF's colour MSE; uncertainty = entropy
  of the ray weights.
- ``confidence`` (Rosu et al.): the same network as ours trained with the confidence loss
  (:mod:`arm_nbv.nn.confidence`); uncertainty = 1 − confidence.

Training (``arm-nbv train --method``) and evaluation (``arm-nbv eval calibration
--methods``) go through :func:`build_model`, :func:`training_loss`,
:func:`save_method_checkpoint` / :func:`load_method_renderer`, so that the three differ
only where the methods differ.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from ..errors import ArmNbvError
from .config import ModelConfig
from .network import References, UncertaintyNetwork

__all__ = ["METHODS", "build_model", "training_loss", "save_method_checkpoint", "load_method_model",
           "load_method_renderer", "method_of_checkpoint", "check_method"]

METHODS = ("ours", "entropy", "confidence")


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ArmNbvError(f"unknown uncertainty method '{method}'; known: {', '.join(METHODS)}")
    return method


def build_model(method: str, config: ModelConfig) -> torch.nn.Module:
    """A freshly initialised network for ``method`` (seed torch first for a repeatable
    start; the shared encoder and MLP_feat are built first, in the same order, so the
    same seed gives every method the same initial encoder)."""
    check_method(method)
    if method == "entropy":
        from .volume import VolumeNetwork

        return VolumeNetwork(config)
    return UncertaintyNetwork(config)


def training_loss(method: str, model: torch.nn.Module, origins: torch.Tensor, directions: torch.Tensor,
                  refs: References, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(loss, mse, depth)`` of one batch of rays ``(V, R, 3)`` with colours ``target (V, R, 3)``:
    the method's training loss (mean over rays), the squared error of its colour, and its
    distance along each ray ``(V, R)`` (normalised units; for a depth term the trainer adds
    alike to every method)."""
    check_method(method)
    if method == "entropy":
        from .volume import volume_loss

        out = model(origins, directions, refs)
        return volume_loss(out, target), ((out.rgb - target) ** 2).mean(), out.depth
    mu, logvar, t = model(origins, directions, refs)
    rgb = torch.sigmoid(mu)
    if method == "confidence":
        from .confidence import confidence_from_head, confidence_loss

        loss = confidence_loss(rgb, confidence_from_head(logvar), target).mean()
    else:
        from .loss import logistic_normal_nll

        loss = logistic_normal_nll(mu, logvar, target).mean()
    return loss, ((rgb - target) ** 2).mean(), t


def save_method_checkpoint(method: str, path: str | os.PathLike, model: torch.nn.Module, meta: dict | None = None,
                           optimizer: dict | None = None, step: int = 0) -> None:
    """Write ``model`` of ``method``; ``meta["method"]`` records the method."""
    check_method(method)
    meta = {**(meta or {}), "method": method}
    if method == "entropy":
        from .volume import save_volume_checkpoint

        save_volume_checkpoint(path, model, meta, optimizer=optimizer, step=step)
    else:
        from .checkpoint import save_checkpoint

        save_checkpoint(path, model, meta, optimizer=optimizer, step=step)


def read_method_checkpoint(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict of any method (renderer or volume format)."""
    from .checkpoint import read_checkpoint
    from .volume import VOLUME_FORMAT, read_volume_checkpoint

    path = Path(path)
    if path.is_file():
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001 - read_checkpoint gives the error message
            blob = None
        if isinstance(blob, dict) and blob.get("format") == VOLUME_FORMAT:
            return read_volume_checkpoint(path)
    return read_checkpoint(path)


def method_of_checkpoint(path: str | os.PathLike) -> str:
    """The method a checkpoint was trained with (``ours`` when it does not say)."""
    blob = read_method_checkpoint(path)
    from .volume import VOLUME_FORMAT

    if blob.get("format") == VOLUME_FORMAT:
        return "entropy"
    return str(blob.get("meta", {}).get("method", "ours"))


def load_method_model(method: str, path: str | os.PathLike | None, device: str | torch.device = "cpu"):
    """The network of ``method`` from ``path`` (None: the shipped model, ``ours`` only)."""
    check_method(method)
    if method == "entropy":
        from .volume import load_volume_model

        if path is None:
            raise ArmNbvError("no entropy (volume-rendering) model ships with arm-nbv: train one with "
                              "`arm-nbv train --method entropy` and pass its model.pt")
        return load_volume_model(path, device)
    from .checkpoint import load_model

    if path is None and method == "confidence":
        raise ArmNbvError("no confidence model ships with arm-nbv: train one with `arm-nbv train --method confidence`")
    if path is not None:
        found = method_of_checkpoint(path)
        if found != method:
            raise ArmNbvError(f"{path} was trained with --method {found}, not {method}")
    return load_model(path, device)


def load_method_renderer(method: str, path: str | os.PathLike | None = None, device: str | torch.device = "cpu"):
    """A renderer (``encode`` / ``render`` / ``utility`` of :class:`~arm_nbv.nn.render.Renderer`)
    whose ``uncertainty`` is the method's."""
    model = load_method_model(method, path, device)
    if method == "entropy":
        from .volume import VolumeRenderer

        return VolumeRenderer(model, device=device)
    if method == "confidence":
        from .confidence import ConfidenceRenderer

        return ConfidenceRenderer(model, device=device)
    from .render import Renderer

    return Renderer(model, device=device)
