"""A small, randomly initialised renderer checkpoint for tests whose plumbing does not
depend on what the network learned (and that must stay quick)."""

from __future__ import annotations

from pathlib import Path


def save_tiny_model(path: Path, steps: int) -> str:
    """Write a seeded tiny :class:`~arm_nbv.nn.UncertaintyNetwork` with ``steps`` LSTM
    steps to ``path``; returns the path as a string."""
    import torch

    from arm_nbv.nn import ModelConfig, UncertaintyNetwork, save_checkpoint

    torch.manual_seed(0)
    cfg = ModelConfig(input_height=32, input_width=32, encoder_channels=(8, 16), feature_dim=8, pe_frequencies=2,
                      feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=steps)
    save_checkpoint(path, UncertaintyNetwork(cfg))
    return str(path)
