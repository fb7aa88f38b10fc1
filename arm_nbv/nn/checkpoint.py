"""Saving and loading checkpoints: the weights together with the :class:`ModelConfig`.

A checkpoint is a ``torch.save`` of a plain dict (loaded with ``weights_only=True``)::

    {"format": "arm-nbv-renderer", "version": 1,
     "config": {...ModelConfig fields...}, "state_dict": {...},
     "meta": {...free-form: command, seed, data, steps, wall time...},
     "optimizer": {...} (training checkpoints only), "step": int}
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import torch

from .. import config as config_io
from ..errors import CheckpointError, ConfigError
from .config import ModelConfig
from .network import UncertaintyNetwork

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_CHECKPOINT", "FORMAT", "save_checkpoint", "read_checkpoint", "load_model"]

FORMAT = "arm-nbv-renderer"
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "models" / "default.pt"
"""The model shipped inside the package (see ``arm_nbv/models/MODEL_CARD.md``)."""

_cache: dict[tuple[str, float, str], UncertaintyNetwork] = {}


def save_checkpoint(path: str | os.PathLike, model: UncertaintyNetwork, meta: dict[str, Any] | None = None,
                    optimizer: dict | None = None, step: int = 0) -> None:
    """Write ``model`` (weights + config) to ``path`` atomically (temp file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "version": 1,
        "config": config_io.to_dict(model.config),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
        "step": int(step),
    }
    if optimizer is not None:
        blob["optimizer"] = optimizer
    write_atomically(blob, path)


def write_atomically(blob: dict[str, Any], path: Path) -> None:
    """``torch.save`` through a temporary file and ``os.replace``: a checkpoint on disk is
    always whole, even when training is interrupted while saving."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob, tmp)
    os.replace(tmp, path)


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The raw checkpoint dict; a missing or foreign file is a :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint; train one with `arm-nbv train --out DIR` "
                              f"or pass the path of an existing .pt file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means "not our checkpoint"
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an arm-nbv renderer checkpoint (missing format '{FORMAT}')")
    return blob


def model_from_checkpoint(blob: dict[str, Any], source: str = "<checkpoint>") -> UncertaintyNetwork:
    try:
        cfg = config_io.from_dict(ModelConfig, blob["config"], source=source + ":config")
    except ConfigError as exc:
        raise CheckpointError(f"{source}: its model config does not fit this version of arm-nbv: {exc}") from None
    model = UncertaintyNetwork(cfg)
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"{source}: weights do not match its config: {exc}") from None
    return model


def load_model(path: str | os.PathLike | None = None, device: str | torch.device = "cpu") -> UncertaintyNetwork:
    """The network of checkpoint ``path`` (None: the shipped default), in eval mode on ``device``.

    Loaded models are cached per (file, modification time, device): treat the result as
    read-only.
    """
    path = Path(path) if path is not None else DEFAULT_CHECKPOINT
    if not path.is_file():
        hint = " (the package ships none: reinstall arm-nbv)" if path == DEFAULT_CHECKPOINT else ""
        raise CheckpointError(f"{path}: no such checkpoint{hint}; train one with `arm-nbv train` "
                              f"or pass the path of an existing .pt file")
    key = (str(path.resolve()), path.stat().st_mtime, str(device))
    if key not in _cache:
        model = model_from_checkpoint(read_checkpoint(path), str(path)).to(device).eval()
        for p in model.parameters():
            p.requires_grad_(False)
        _cache[key] = model
        log.info("loaded renderer %s (%d parameters)", path, sum(p.numel() for p in model.parameters()))
    return _cache[key]
