"""The uncertainty renderer of NeU-NBV: an image-based neural renderer that predicts
per-pixel colour and uncertainty at novel views from a few posed reference images.

- :class:`ModelConfig` — every size of the network, stored in the checkpoint.
- :class:`UncertaintyNetwork` — encoder, MLP_feat + pooling, LSTM marcher, MLP_out.
- :func:`logistic_normal_nll`, :func:`sample_colour` — the loss (Eq. 2) and inference.
- :func:`load_model`, :func:`save_checkpoint` — checkpoints (None = the shipped default).
- :class:`Renderer` (``encode`` once, ``render`` / ``utility`` many) and :func:`render`;
  :class:`ReferenceCache` encodes a growing collection one new image at a time.
- :mod:`arm_nbv.nn.backends` — the runtimes of the march (``Renderer(backend=...)``).
"""

from .checkpoint import DEFAULT_CHECKPOINT, load_model, read_checkpoint, save_checkpoint
from .config import ModelConfig
from .loss import logistic_normal_nll, sample_colour
from .network import Encoder, References, UncertaintyNetwork, positional_encoding, project_points
from .render import EncodedReferences, ReferenceCache, Renderer, RenderResult, estimate_scene, nearest_references, render

__all__ = [
    "ModelConfig", "UncertaintyNetwork", "Encoder", "References", "positional_encoding", "project_points",
    "logistic_normal_nll", "sample_colour", "load_model", "save_checkpoint", "read_checkpoint",
    "DEFAULT_CHECKPOINT", "Renderer", "RenderResult", "EncodedReferences", "render", "nearest_references",
    "estimate_scene", "ReferenceCache",
]
