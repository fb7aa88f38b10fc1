"""The three uncertainty methods compared in the paper's Table I, behind one interface.

- ``ours``: :class:`~arm_nbv.nn.network.UncertaintyNetwork` trained with the
  logistic-normal NLL (Eq. 2); uncertainty = variance of the sampled colour.
- ``entropy`` (Lee et al.): :class:`~arm_nbv.nn.volume.VolumeNetwork` (same encoder and
  MLP_feat, volume rendering) trained with PixelNeRF's colour MSE; uncertainty = entropy
  of the ray weights.
- ``confidence`` (Rosu et al.): the same network as ours trained with the confidence loss
  (:mod:`arm_nbv.nn.confidence`); uncertainty = 1 − confidence.

Each is a :class:`Method` in one registry (:data:`REGISTRY`, names in :data:`METHODS`;
:func:`get_method` finds one by name): it knows its network and what that outputs for a
batch of rays, its training loss (:class:`LossTerms`), its checkpoints and the renderer
whose uncertainty is its own. Training (``arm-nbv train --method``) and evaluation
(``arm-nbv eval calibration --methods``) go through it, so that the three differ only
where the methods differ.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import torch

from ..errors import ArmNbvError
from .checkpoint import FORMAT, read_checkpoint, save_checkpoint
from .checkpoint import load_model as load_renderer_model
from .confidence import ConfidenceRenderer, confidence_from_head, confidence_loss
from .config import ModelConfig
from .loss import logistic_normal_nll, view_log_means, view_pair_ranking_loss, view_ranking_loss
from .network import References, UncertaintyNetwork
from .render import Renderer
from .volume import (VOLUME_FORMAT, VolumeNetwork, VolumeRenderer, load_volume_model, read_volume_checkpoint,
                     save_volume_checkpoint, volume_loss)

__all__ = ["METHODS", "REGISTRY", "Method", "LossTerms", "LossSettings", "get_method", "build_model",
           "training_loss", "save_method_checkpoint", "load_method_model", "load_method_renderer",
           "method_of_checkpoint", "check_method"]


@dataclass(frozen=True)
class LossTerms:
    """A method's loss on one batch of rays ``(V, R)``, and what the training log reads of it."""

    loss: torch.Tensor
    """The training loss (scalar, mean over the rays): what is minimised."""
    mse: torch.Tensor
    """Mean squared error of the method's colour against the target (scalar)."""
    depth: torch.Tensor
    """Distance along each ray ``(V, R)`` (normalised units), for the depth term the trainer
    adds alike to every method."""


@dataclass(frozen=True)
class LossSettings:
    """The settings of a training run that shape a method's loss (the fields of
    :class:`arm_nbv.train.TrainConfig` of the same names; :meth:`of` reads them there)."""

    nll_beta: float = 0.0
    view_weight: float = 0.0
    view_samples: int = 64
    views_per_object: int = 1
    rank_weight: float = 0.0
    rank_loss: str = "spread"
    rank_scale: float = 0.1

    @classmethod
    def of(cls, config: Any) -> "LossSettings":
        """The settings of ``config``, any object with attributes of these names."""
        return cls(**{f.name: getattr(config, f.name) for f in fields(cls)})


class Method:
    """One uncertainty method: its network, outputs, loss, checkpoints and renderer.

    A method is defined by :meth:`build_model`, :meth:`outputs` (the network's outputs
    for a batch of rays, in training), :meth:`loss`, :meth:`colour` and :meth:`distance`
    (read from those outputs), and :meth:`renderer` (whose ``uncertainty`` is the
    method's); :meth:`loss_terms` puts the training side together.
    """

    name: str = ""
    uncertainty: str = ""
    """What the method's per-pixel uncertainty is."""
    view_terms: bool = False
    """Whether the view-level calibration and ranking terms (``view_weight``,
    ``rank_weight``) apply: they calibrate the logit-normal uncertainty of ``ours``."""
    shipped: bool = False
    """Whether a model of this method ships with the package (``path=None`` loads it)."""
    checkpoint_format: str = ""
    """The ``format`` of the checkpoints :meth:`save` writes."""

    def build_model(self, config: ModelConfig) -> torch.nn.Module:
        """A freshly initialised network (seed torch first for a repeatable start)."""
        return UncertaintyNetwork(config)

    def outputs(self, model: torch.nn.Module, origins: torch.Tensor, directions: torch.Tensor,
                refs: References) -> Any:
        """The network's outputs for rays ``(V, R, 3)`` (``mu, logvar, t`` of the LSTM network)."""
        return model(origins, directions, refs)

    def loss(self, outputs: Any, target: torch.Tensor, settings: LossSettings) -> torch.Tensor:
        """The training loss (scalar) of ``outputs`` against the colours ``target (V, R, 3)``."""
        raise NotImplementedError

    def colour(self, outputs: Any) -> torch.Tensor:
        """The colour ``(V, R, 3)`` in [0, 1] the method predicts from ``outputs``."""
        return torch.sigmoid(outputs[0])

    def distance(self, outputs: Any) -> torch.Tensor:
        """The distance along each ray ``(V, R)`` (normalised units)."""
        return outputs[2]

    def check_settings(self, settings: LossSettings) -> None:
        """Refuse settings that do not apply to this method."""
        if (settings.view_weight > 0 or settings.rank_weight > 0) and not self.view_terms:
            raise ArmNbvError(f"--view-weight calibrates the logit-normal uncertainty of --method ours; "
                              f"{self.name} has its own loss (use --view-weight 0)")

    def loss_terms(self, model: torch.nn.Module, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                   target: torch.Tensor, settings: LossSettings | None = None) -> LossTerms:
        """:class:`LossTerms` of one batch of rays ``(V, R, 3)`` with colours ``target (V, R, 3)``."""
        settings = LossSettings() if settings is None else settings
        out = self.outputs(model, origins, directions, refs)
        loss = self.loss(out, target, settings)
        return LossTerms(loss, ((self.colour(out) - target) ** 2).mean(), self.distance(out))

    def save(self, path: str | os.PathLike, model: torch.nn.Module, meta: dict, optimizer: dict | None,
             step: int) -> None:
        """Write ``model`` (and ``optimizer`` state for a training checkpoint) to ``path``."""
        save_checkpoint(path, model, meta, optimizer=optimizer, step=step)

    def load_model(self, path: str | os.PathLike | None, device: str | torch.device) -> torch.nn.Module:
        """The network of this method from ``path`` (None: the shipped model, if one ships)."""
        if path is None and not self.shipped:
            raise ArmNbvError(f"no {self.name} model ships with arm-nbv: train one with "
                              f"`arm-nbv train --method {self.name}`")
        if path is not None:
            found = method_of_checkpoint(path)
            if found != self.name:
                raise ArmNbvError(f"{path} was trained with --method {found}, not {self.name}")
        return load_renderer_model(path, device)

    def renderer(self, model: torch.nn.Module, device: str | torch.device):
        """A renderer (``encode`` / ``render`` / ``utility``) of ``model`` with this method's uncertainty."""
        return Renderer(model, device=device)

    def __repr__(self) -> str:
        return f"<uncertainty method {self.name}>"


class Ours(Method):
    """The logistic-normal NLL (Eq. 2, β-NLL with ``nll_beta``), plus the view-level
    calibration (``view_weight``) and ranking (``rank_weight``) terms when asked for."""

    name = "ours"
    uncertainty = "variance of the sampled colour (logit-normal), in [0, 0.25]"
    view_terms = True
    shipped = True
    checkpoint_format = FORMAT

    def loss(self, outputs, target: torch.Tensor, settings: LossSettings) -> torch.Tensor:
        mu, logvar, _ = outputs
        loss = logistic_normal_nll(mu, logvar, target, beta=settings.nll_beta).mean()
        if settings.view_weight > 0 or settings.rank_weight > 0:
            log_unc, log_err = view_log_means(mu, logvar, target, settings.view_samples)
            ratio = log_unc - log_err
            loss = loss + settings.view_weight * (ratio ** 2).mean()
            if settings.rank_weight > 0:
                group = settings.views_per_object
                rank = (view_pair_ranking_loss(log_unc, log_err, group, settings.rank_scale)
                        if settings.rank_loss == "pairs" else view_ranking_loss(ratio, group))
                loss = loss + settings.rank_weight * rank
        return loss


class Confidence(Method):
    """The confidence loss of Rosu & Behnke on the network of ours (:mod:`arm_nbv.nn.confidence`)."""

    name = "confidence"
    uncertainty = "1 − the predicted confidence, in (0, 1)"
    checkpoint_format = FORMAT

    def loss(self, outputs, target: torch.Tensor, settings: LossSettings) -> torch.Tensor:
        mu, logvar, _ = outputs
        return confidence_loss(torch.sigmoid(mu), confidence_from_head(logvar), target).mean()

    def renderer(self, model: torch.nn.Module, device: str | torch.device):
        return ConfidenceRenderer(model, device=device)


class Entropy(Method):
    """Volume rendering (:class:`~arm_nbv.nn.volume.VolumeNetwork`) trained with PixelNeRF's
    colour MSE; the uncertainty is the entropy of the ray weights."""

    name = "entropy"
    uncertainty = "entropy of the normalised ray weights [nats], in [0, log samples]"
    checkpoint_format = VOLUME_FORMAT

    def build_model(self, config: ModelConfig) -> torch.nn.Module:
        return VolumeNetwork(config)

    def loss(self, outputs, target: torch.Tensor, settings: LossSettings) -> torch.Tensor:
        return volume_loss(outputs, target)

    def colour(self, outputs) -> torch.Tensor:
        return outputs.rgb

    def distance(self, outputs) -> torch.Tensor:
        return outputs.depth

    def save(self, path, model, meta, optimizer, step) -> None:
        save_volume_checkpoint(path, model, meta, optimizer=optimizer, step=step)

    def load_model(self, path, device) -> torch.nn.Module:
        if path is None:
            raise ArmNbvError("no entropy (volume-rendering) model ships with arm-nbv: train one with "
                              "`arm-nbv train --method entropy` and pass its model.pt")
        return load_volume_model(path, device)

    def renderer(self, model, device):
        return VolumeRenderer(model, device=device)


REGISTRY: dict[str, Method] = {m.name: m for m in (Ours(), Entropy(), Confidence())}
"""Every uncertainty method by name."""

METHODS = tuple(REGISTRY)
"""Their names: ``("ours", "entropy", "confidence")``."""


def get_method(method: str | Method) -> Method:
    """The :class:`Method` named ``method`` (a method is returned as it is); an unknown
    name is an :class:`~arm_nbv.errors.ArmNbvError` listing the known ones."""
    if isinstance(method, Method):
        return method
    found = REGISTRY.get(method)
    if found is None:
        raise ArmNbvError(f"unknown uncertainty method '{method}'; known: {', '.join(METHODS)}")
    return found


def check_method(method: str) -> str:
    """``method`` when it names a method (see :func:`get_method`)."""
    return get_method(method).name


def build_model(method: str, config: ModelConfig) -> torch.nn.Module:
    """A freshly initialised network for ``method`` (seed torch first for a repeatable
    start; the shared encoder and MLP_feat are built first, in the same order, so the
    same seed gives every method the same initial encoder)."""
    return get_method(method).build_model(config)


def training_loss(method: str, model: torch.nn.Module, origins: torch.Tensor, directions: torch.Tensor,
                  refs: References, target: torch.Tensor, settings: LossSettings | None = None) -> LossTerms:
    """:meth:`Method.loss_terms` of ``method``: its loss on rays ``(V, R, 3)`` with colours
    ``target (V, R, 3)``, the squared error of its colour, and its distance along each ray."""
    return get_method(method).loss_terms(model, origins, directions, refs, target, settings)


def save_method_checkpoint(method: str, path: str | os.PathLike, model: torch.nn.Module, meta: dict | None = None,
                           optimizer: dict | None = None, step: int = 0) -> None:
    """Write ``model`` of ``method``; ``meta["method"]`` records the method."""
    m = get_method(method)
    m.save(path, model, {**(meta or {}), "method": m.name}, optimizer, step)


def read_method_checkpoint(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict of any method (renderer or volume format)."""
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
    """The method a checkpoint was trained with: the only one that writes its format, else
    the one its ``meta`` names (``ours`` when it does not say)."""
    blob = read_method_checkpoint(path)
    writers = [m.name for m in REGISTRY.values() if m.checkpoint_format == blob.get("format")]
    if len(writers) == 1:
        return writers[0]
    return str(blob.get("meta", {}).get("method", "ours"))


def load_method_model(method: str, path: str | os.PathLike | None, device: str | torch.device = "cpu"):
    """The network of ``method`` from ``path`` (None: the shipped model, ``ours`` only)."""
    return get_method(method).load_model(path, device)


def load_method_renderer(method: str, path: str | os.PathLike | None = None, device: str | torch.device = "cpu"):
    """A renderer (``encode`` / ``render`` / ``utility`` of :class:`~arm_nbv.nn.render.Renderer`)
    whose ``uncertainty`` is the method's."""
    m = get_method(method)
    return m.renderer(m.load_model(path, device), device)
