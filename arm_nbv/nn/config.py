"""The model's configuration: every size, resolution and step count of the network.

It is stored inside each checkpoint, so that loading a checkpoint needs nothing else.
Distances (``near``, ``far``) are in the *normalised scene frame*: world points minus the
hemisphere centre, divided by the hemisphere radius, so a camera on the hemisphere is one
unit from the centre whatever the object's real size.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ModelConfig"]


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the uncertainty renderer (paper Sec. III-A)."""

    input_height: int = 64
    """Reference images are resized (area interpolation) to this height [px] before encoding."""
    input_width: int = 64
    """... and to this width [px]."""
    encoder_channels: tuple[int, ...] = (32, 48, 64)
    """Channels of the CNN encoder's stages; stage k works at 1/2^(k+1) of the input size."""
    feature_dim: int = 48
    """L: channels of the encoder's feature volume (at half the input resolution)."""
    use_reference_rgb: bool = True
    """Feed the bilinear-sampled raw reference colour to MLP_feat beside the CNN feature."""
    photo_consistency: bool = False
    """Append to the pooled feature the weighted mean and variance of the raw reference
    colours at the point and the fraction of the references that see it (needs
    ``use_reference_rgb``): the LSTM and MLP_out read whether the references agree."""
    out_reads_marcher: bool = False
    """Feed MLP_out the LSTM marcher's final hidden state beside the pooled feature at the
    final point: the state has seen the whole march (how the references agreed along the
    ray, whether the jumps had settled), which bears on how far off the final depth, and so
    the colour, may be."""
    out_reads_angles: bool = False
    """Feed MLP_out how closely the references saw the final point along the target's
    own ray: over the references whose image it projects into, the largest and the mean
    cosine between the target ray and the reference's ray to the point, and the fraction
    of references it projects into. A depth error moves a point's projection the more,
    the wider that angle, so the colour error it causes grows with it. (The shipped model
    reads it, grown on in its fourth stage; see the model card.)"""
    out_reads_colours: bool = False
    """Feed MLP_out whether the references agree in raw colour at the final point: the
    weighted mean and standard deviation (per channel, MLP_feat's weights) of the colours
    the references see there (needs ``use_reference_rgb``). Where the march ends off the
    surface, the references see different things there, and the more so the more the
    surface is textured, which is where a depth error costs colour."""
    out_reads_place: bool = False
    """Feed MLP_out where the final point lies in the scene (normalised frame, world z
    up as everywhere in arm-nbv): its height, its horizontal distance from the scene
    centre, the ray's vertical direction and the final distance along it. They tell the
    table below the object, the room's walls and the object itself apart, whose errors
    differ in scale for the same agreement of the references."""
    uncertainty_hidden: int = 0
    """0: MLP_out predicts the colour's logit mean and log-variance together. Otherwise a
    separate MLP_var of this width (two hidden layers, at least ``out_hidden``) reads
    MLP_out's inputs and predicts the log-variance alone. :func:`initialise_from` grows it
    from a model without one, starting from MLP_out's own log-variance."""
    pe_frequencies: int = 6
    """Octaves of the positional encoding γ of the point in each reference's frame."""
    feat_hidden: int = 64
    """Width of MLP_feat's hidden layers."""
    feat_layers: int = 2
    """Number of hidden layers of MLP_feat."""
    agg_dim: int = 48
    """Size of the per-reference feature f'_n that is pooled (weighted mean and variance)."""
    lstm_hidden: int = 48
    """Hidden size of the LSTM ray marcher."""
    out_hidden: int = 64
    """Width of MLP_out's hidden layer."""
    steps: int = 16
    """LSTM iterations along each ray (the paper's 16)."""
    near: float = 0.2
    """Start of every ray, in normalised units (hemisphere radius = 1)."""
    far: float = 3.5
    """The marcher never goes past this distance (normalised); must reach the table/floor."""
    logvar_min: float = -9.0
    """Lower bound of the predicted logit log-variance (soft-clamped)."""
    logvar_max: float = 5.0
    """Upper bound of the predicted logit log-variance (soft-clamped)."""

    def __post_init__(self):
        if self.input_height < 8 or self.input_width < 8:
            raise ValueError(f"input size must be at least 8×8 px, got {self.input_height}×{self.input_width}")
        if not self.encoder_channels:
            raise ValueError("encoder_channels must name at least one stage")
        if self.uncertainty_hidden and self.uncertainty_hidden < self.out_hidden:
            raise ValueError(f"uncertainty_hidden must be 0 or at least out_hidden ({self.out_hidden}), "
                             f"got {self.uncertainty_hidden}")
        if self.steps < 1:
            raise ValueError(f"steps must be ≥ 1, got {self.steps}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")
        if self.photo_consistency and not self.use_reference_rgb:
            raise ValueError("photo_consistency needs use_reference_rgb")
        if self.logvar_min >= self.logvar_max:
            raise ValueError("logvar_min must be below logvar_max")
