"""The image-based uncertainty renderer (paper Sec. III-A, Fig. 3).

A shared CNN :class:`Encoder` maps every reference image to a feature volume. For a point
on a target ray, :meth:`UncertaintyNetwork.aggregate` projects it into every reference,
samples that reference's feature (and raw colour) bilinearly at the projection, appends
the positional-encoded point and the ray direction *in that reference's camera frame*, and
runs MLP_feat to get a feature f'_n and a weight w_n ∈ [0, 1] per reference; the weighted
mean and variance over references are the aggregated feature, so the result does not
depend on the order or the number of references. An LSTM reads the aggregated feature and
predicts the jump Δt to the next point along the ray, ``steps`` times from the near bound;
MLP_out turns the aggregated feature at the final point into the logit mean μ and
log-variance log σ² of the colour (the depth is the final t). With
``ModelConfig.out_reads_marcher`` (the shipped model) MLP_out also reads the LSTM's final
hidden state, which has seen the whole march; with ``out_reads_angles`` it reads how
closely the references saw the final point (:meth:`UncertaintyNetwork.view_angles`); with
``out_reads_colours``, whether the references agree in raw colour there; with
``out_reads_place``, where in the scene that point lies (:meth:`UncertaintyNetwork.place`).
:func:`initialise_from` grows a model trained without these inputs.

All geometry is in the normalised scene frame (see :mod:`arm_nbv.nn.config`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig

__all__ = ["GROWN_INPUTS", "Encoder", "References", "UncertaintyNetwork", "initialise_from", "positional_encoding",
           "project_points"]


class Encoder(nn.Module):
    """Shared CNN: images ``(B, 3, H, W)`` in [0, 1] → features ``(B, L, H/2, W/2)``.

    Each stage halves the resolution; every stage's output is upsampled to the first
    stage's resolution and concatenated (as PixelNeRF's multi-scale features), then fused
    by a 1×1 convolution to ``feature_dim`` channels.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        stages = []
        cin = 3
        for c in config.encoder_channels:
            stages.append(
                nn.Sequential(
                    nn.Conv2d(cin, c, 3, stride=2, padding=1), nn.ReLU(inplace=True),
                    nn.Conv2d(c, c, 3, padding=1), nn.ReLU(inplace=True),
                )
            )
            cin = c
        self.stages = nn.ModuleList(stages)
        self.fuse = nn.Conv2d(sum(config.encoder_channels), config.feature_dim, 1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images * 2.0 - 1.0
        outs = []
        for stage in self.stages:
            x = stage(x)
            outs.append(x)
        size = outs[0].shape[-2:]
        ups = [outs[0]] + [F.interpolate(o, size=size, mode="bilinear", align_corners=False) for o in outs[1:]]
        return self.fuse(torch.cat(ups, 1))


@dataclass(frozen=True)
class References:
    """The references of a batch of ``V`` target views, ``K`` per view (padded with ``mask``).

    Attributes:
        maps: per distinct reference image, its sampling map ``(N, C, Hf, Wf)``
            (:meth:`UncertaintyNetwork.sampling_map`).
        rgb: the reference images ``(N, 3, H, W)`` in [0, 1] (None when the model does
            not use the raw colour).
        rotation: world → camera rotations ``(V, K, 3, 3)`` (normalised frame).
        translation: world → camera translations ``(V, K, 3)`` (normalised units).
        intrinsics: ``(V, K, 4)``: fx, fy, cx, cy in pixels of the ``(H, W)`` images.
        mask: ``(V, K)`` bool, False for padding.
        index: ``(V, K)`` long, the map of each (view, reference) pair; None means pair
            ``v·K + k`` uses map ``v·K + k`` (training: every pair has its own image).
        hidden: ``(N, H, W)`` bool per distinct reference image, True at the pixels that do
            not show the scene (the arm); a point that projects onto one counts as unseen
            by that reference, as a point outside its image does. None: every pixel shows it.
    """

    maps: torch.Tensor
    rgb: torch.Tensor | None
    rotation: torch.Tensor
    translation: torch.Tensor
    intrinsics: torch.Tensor
    mask: torch.Tensor
    index: torch.Tensor | None = None
    hidden: torch.Tensor | None = None
    image_size: tuple[int, int] | None = None
    """``(H, W)`` of the images the intrinsics refer to (default: ``rgb``'s size)."""
    gather_limit: int = 4_000_000
    """With ``index``: gather a copy of each pair's map when all copies hold at most this
    many values, else sample map by map (many pairs sharing few maps)."""

    def size(self) -> tuple[int, int]:
        if self.image_size is not None:
            return self.image_size
        if self.rgb is None:
            raise ValueError("References needs image_size when it holds no rgb")
        return int(self.rgb.shape[-2]), int(self.rgb.shape[-1])

    def groups(self) -> list[tuple[int, torch.Tensor]]:
        """(map, flat pair indices) for every map in use (cached per instance)."""
        cached = self.__dict__.get("_groups")
        if cached is None:
            flat = self.index.reshape(-1)
            cached = [(int(n), torch.nonzero(flat == n)[:, 0]) for n in torch.unique(flat)]
            object.__setattr__(self, "_groups", cached)
        return cached

    def sample(self, grid: torch.Tensor) -> torch.Tensor:
        """Bilinear samples ``(V*K, R, C [+ 3])`` of each pair's map (and colour) at ``grid (V*K, R, 2)``."""
        sources = [self.maps] if self.rgb is None else [self.maps, self.rgb]
        if self.index is None:
            outs = [F.grid_sample(src, grid[:, :, None, :], mode="bilinear", padding_mode="zeros",
                                  align_corners=False)[..., 0].transpose(1, 2) for src in sources]
            return torch.cat(outs, -1)
        P, R, _ = grid.shape
        flat = self.index.reshape(-1)
        if P * sum(src[0].numel() for src in sources) <= self.gather_limit:
            # few pairs: gather each pair's map once and sample them all in one call
            outs = [F.grid_sample(src[flat], grid[:, :, None, :], mode="bilinear", padding_mode="zeros",
                                  align_corners=False)[..., 0].transpose(1, 2) for src in sources]
            return torch.cat(outs, -1)
        C = sum(src.shape[1] for src in sources)
        out = grid.new_zeros((P, R, C))
        for n, pairs in self.groups():
            g = grid[pairs].reshape(1, -1, 1, 2)
            s = torch.cat([F.grid_sample(src[n : n + 1], g, mode="bilinear", padding_mode="zeros",
                                         align_corners=False)[0, :, :, 0] for src in sources], 0)
            out[pairs] = s.T.reshape(len(pairs), R, C)
        return out


def positional_encoding(x: torch.Tensor, frequencies: int) -> torch.Tensor:
    """γ(x) = (x, sin(2^k π x)…, cos(2^k π x)…) for k < ``frequencies``: ``(..., 3)`` → ``(..., 3 + 6F)``."""
    if frequencies == 0:
        return x
    # sin/cos of the lowest octave, then the double-angle formulas (cheaper than sin/cos)
    s, c = torch.sin(math.pi * x), torch.cos(math.pi * x)
    sins, coss = [s], [c]
    for _ in range(frequencies - 1):
        s, c = 2.0 * s * c, 1.0 - 2.0 * s * s
        sins.append(s)
        coss.append(c)
    return torch.cat([x] + sins + coss, -1)


def project_points(points_camera: torch.Tensor, intrinsics: torch.Tensor, image_size: tuple[int, int]):
    """Pinhole projection of camera-frame points ``(..., 3)`` with ``intrinsics (..., 4)``.

    Returns:
        pixel coordinates ``(..., 2)`` (continuous, pixel centres at +0.5), the
        ``grid_sample`` coordinates ``(..., 2)`` in [-1, 1] (``align_corners=False``)
        and a validity mask ``(...)``: in front of the camera and inside the image.
    """
    h, w = image_size
    z = points_camera[..., 2]
    zc = z.clamp(min=1e-4)
    u = intrinsics[..., 0] * points_camera[..., 0] / zc + intrinsics[..., 2]
    v = intrinsics[..., 1] * points_camera[..., 1] / zc + intrinsics[..., 3]
    uv = torch.stack([u, v], -1)
    grid = torch.stack([u / w * 2.0 - 1.0, v / h * 2.0 - 1.0], -1)
    valid = (z > 1e-4) & (grid.abs() <= 1.0).all(-1)
    return uv, grid, valid


def hidden_at(hidden: torch.Tensor, block: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Whether pixel coordinates ``u, v`` (any shape; pixel ``i`` spans ``[i, i + 1)``) of
    the images ``block`` (same shape, long) fall on a hidden pixel of ``hidden (N, H, W)``
    bool. Coordinates outside the image are clamped to its border (such points are invalid
    already)."""
    _, H, W = hidden.shape
    px = u.floor().clamp(0, W - 1).long()
    py = v.floor().clamp(0, H - 1).long()
    return hidden.reshape(-1)[(block * H + py) * W + px]


def _visible(valid: torch.Tensor, uv: torch.Tensor, refs: "References") -> torch.Tensor:
    """``valid (V, K, R)`` and not on a hidden pixel of its reference (``refs.hidden``; pixel
    coordinates ``uv (V, K, R, 2)`` of the images the intrinsics describe, which the masks
    have the size of)."""
    if refs.hidden is None:
        return valid
    V, K, R = valid.shape
    index = refs.index if refs.index is not None else torch.arange(V * K, device=valid.device).reshape(V, K)
    return valid & ~hidden_at(refs.hidden, index[:, :, None].expand(V, K, R), uv[..., 0], uv[..., 1])


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


GROWN_INPUTS = ("out_reads_marcher", "out_reads_angles", "out_reads_colours", "out_reads_place")
"""Switches that only add inputs to MLP_out: :func:`initialise_from` can turn them on."""


def _out_columns(model: "UncertaintyNetwork") -> dict[str, tuple[int, int]]:
    """Where each group of MLP_out's inputs lies in its first layer: name → (start, stop)."""
    cfg = model.config
    spans, at = {}, 0
    for name, size, on in (("pooled", model.pooled_dim, True),
                           ("out_reads_marcher", cfg.lstm_hidden, cfg.out_reads_marcher),
                           ("out_reads_angles", UncertaintyNetwork.ANGLE_FEATURES, cfg.out_reads_angles),
                           ("out_reads_colours", UncertaintyNetwork.COLOUR_FEATURES, cfg.out_reads_colours),
                           ("out_reads_place", UncertaintyNetwork.PLACE_FEATURES, cfg.out_reads_place)):
        if on:
            spans[name] = (at, at + size)
            at += size
    return spans


def initialise_from(model: "UncertaintyNetwork", start: "UncertaintyNetwork") -> None:
    """Copy the weights of ``start`` into ``model``.

    The two architectures must be equal, or ``model`` may switch on some of
    :data:`GROWN_INPUTS` that ``start`` has off: MLP_out's weights on the inputs it gains
    are then zero, so ``model`` computes exactly what ``start`` did and training learns how
    much to read them. ``model`` may also add an uncertainty head
    (``ModelConfig.uncertainty_hidden``), which starts as MLP_out's log-variance.
    """
    from dataclasses import replace

    a, b = start.config, model.config
    if a == b:
        model.load_state_dict(start.state_dict())
        return
    gained = [n for n in GROWN_INPUTS if getattr(b, n) and not getattr(a, n)]
    grows_var = bool(b.uncertainty_hidden) and not a.uncertainty_hidden
    same_otherwise = replace(a, **{n: True for n in gained}, uncertainty_hidden=b.uncertainty_hidden) == b
    if not (gained or grows_var) or not same_otherwise or (a.uncertainty_hidden and not b.uncertainty_hidden):
        raise ValueError("the architectures differ by more than switching on "
                         + " / ".join(GROWN_INPUTS) + " or adding uncertainty_hidden")
    state = dict(start.state_dict())
    old, new = _out_columns(start), _out_columns(model)
    heads = ("mlp_out", "mlp_var") if a.uncertainty_hidden else ("mlp_out",)
    for head in heads:  # the first layer of each head gains zero columns for the new inputs
        w = state[f"{head}.0.weight"]
        grown = torch.zeros_like(getattr(model, head)[0].weight)
        for name, (i, j) in old.items():
            k, m = new[name]
            grown[:, k:m] = w[:, i:j]
        state[f"{head}.0.weight"] = grown
    if grows_var:
        state.update(_var_head_from_mlp_out(model, state))
    model.load_state_dict(state)


def _var_head_from_mlp_out(model: "UncertaintyNetwork", state: dict) -> dict:
    """MLP_var's weights such that it computes MLP_out's log-variance rows exactly: the
    first ``out_hidden`` units of each layer copy MLP_out's, the units beyond keep their
    random initialisation on the way in and get zero weight on the way out, so they start
    silent and can learn."""
    oh = model.config.out_hidden
    var = {k: v.clone() for k, v in model.mlp_var.state_dict().items()}
    var["0.weight"][:oh] = state["mlp_out.0.weight"]
    var["0.bias"][:oh] = state["mlp_out.0.bias"]
    var["2.weight"][:oh, :oh] = state["mlp_out.2.weight"]
    var["2.weight"][:oh, oh:] = 0.0
    var["2.bias"][:oh] = state["mlp_out.2.bias"]
    var["4.weight"][:, :oh] = state["mlp_out.4.weight"][3:]
    var["4.weight"][:, oh:] = 0.0
    var["4.bias"][:] = state["mlp_out.4.bias"][3:]
    return {f"mlp_var.{k}": v for k, v in var.items()}


class UncertaintyNetwork(nn.Module):
    """Encoder + MLP_feat + pooling + LSTM marcher + MLP_out (see the module docstring).

    MLP_feat's first layer is split by its inputs. The part that acts on the image
    feature is linear, so it is applied once per feature-map *pixel* (:meth:`sampling_map`,
    a 1×1 convolution) and bilinear-sampled afterwards, which is the same as sampling
    first and multiplying after; the parts acting on the sampled raw colour and on the
    pose feature (γ(x_n), d_n) are applied per point.
    """

    ANGLE_FEATURES = 3
    """Inputs :meth:`view_angles` adds to MLP_out with ``out_reads_angles``."""
    COLOUR_FEATURES = 6
    """Inputs (mean and standard deviation of the references' colours) ``out_reads_colours`` adds."""
    PLACE_FEATURES = 4
    """Inputs :meth:`place` adds to MLP_out with ``out_reads_place``."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config = config or ModelConfig()
        self.encoder = Encoder(config)
        pe_dim = 3 * (1 + 2 * config.pe_frequencies)
        h = config.feat_hidden
        self.feat_in_image = nn.Conv2d(config.feature_dim, h, 1)
        self.feat_in_point = nn.Linear(pe_dim + 3 + (3 if config.use_reference_rgb else 0), h, bias=False)
        self.mlp_feat = _mlp([h] * config.feat_layers + [config.agg_dim + 1])
        self.lstm = nn.LSTMCell(self.pooled_dim, config.lstm_hidden)
        self.step_head = nn.Linear(config.lstm_hidden, 1)
        if (config.photo_consistency or config.out_reads_colours) and not config.use_reference_rgb:
            raise ValueError("photo_consistency and out_reads_colours read the raw reference colours: "
                             "they need use_reference_rgb")
        out_in = (self.pooled_dim + (config.lstm_hidden if config.out_reads_marcher else 0)
                  + (self.ANGLE_FEATURES if config.out_reads_angles else 0)
                  + (self.COLOUR_FEATURES if config.out_reads_colours else 0)
                  + (self.PLACE_FEATURES if config.out_reads_place else 0))
        self.mlp_out = _mlp([out_in, config.out_hidden, config.out_hidden, 6])
        if config.uncertainty_hidden:
            self.mlp_var = _mlp([out_in, config.uncertainty_hidden, config.uncertainty_hidden, 3])
        # Δt = step_head(h) · step_scale; initialised so that `steps` equal jumps end at the
        # hemisphere centre (distance 1), the prior guess for where the object is.
        self.step_scale = (config.far - config.near) / config.steps
        with torch.no_grad():
            self.step_head.weight.mul_(0.1)
            self.step_head.bias.fill_((1.0 - config.near) / config.steps / self.step_scale)

    @property
    def pooled_dim(self) -> int:
        """Size of the pooled feature :meth:`aggregate_at` returns."""
        return 2 * self.config.agg_dim + (7 if self.config.photo_consistency else 0)

    def sampling_map(self, images: torch.Tensor) -> torch.Tensor:
        """MLP_feat's first layer on the encoder features ``(B, feat_hidden, H/2, W/2)`` of
        images ``(B, 3, H, W)`` in [0, 1]."""
        return self.feat_in_image(self.encoder(images))

    def ray_frames(self, origins: torch.Tensor, directions: torch.Tensor, refs: References):
        """Rays ``(V, R, 3)`` expressed in every reference's camera frame, computed once per
        march: origins and directions ``(V, K, R, 3)`` and the direction's share of
        MLP_feat's first layer ``(V, K, R, feat_hidden)``."""
        rot_t = refs.rotation.transpose(-1, -2)
        o_ref = torch.matmul(origins[:, None], rot_t) + refs.translation[:, :, None, :]
        d_ref = torch.matmul(directions[:, None], rot_t)
        pe_dim = 3 * (1 + 2 * self.config.pe_frequencies)
        d_term = F.linear(d_ref, self.feat_in_point.weight[:, pe_dim : pe_dim + 3])
        return o_ref, d_ref, d_term

    def aggregate_at(self, t: torch.Tensor, frames, refs: References) -> torch.Tensor:
        """Pooled feature ``(V, R, pooled_dim)`` (weighted mean ‖ variance of f'_n, then with
        ``photo_consistency`` the weighted mean ‖ variance of the raw colours and the
        fraction of references that see the point) at distance ``t (V, R, 1)`` along rays
        given by :meth:`ray_frames`."""
        return self._pool(t, frames, refs)[0]

    def _pool(self, t: torch.Tensor, frames, refs: References, colours: bool = False):
        """:meth:`aggregate_at`'s pooled feature and, with ``colours``, the weighted mean ‖
        standard deviation ``(V, R, 6)`` of the references' raw colours at the points."""
        cfg = self.config
        o_ref, d_ref, d_term = frames
        V, K, R, _ = o_ref.shape
        x_ref = o_ref + t[:, None] * d_ref  # (V, K, R, 3)
        uv, grid, valid = project_points(x_ref, refs.intrinsics[:, :, None, :], refs.size())
        valid = _visible(valid & refs.mask[:, :, None], uv, refs)
        sampled = refs.sample(grid.clamp(-2.0, 2.0).reshape(V * K, R, 2))
        C = cfg.feat_hidden
        pe_dim = 3 * (1 + 2 * cfg.pe_frequencies)
        weight = self.feat_in_point.weight
        pre = sampled[..., :C].reshape(V, K, R, C) + d_term
        pre = pre + F.linear(positional_encoding(x_ref, cfg.pe_frequencies), weight[:, :pe_dim])
        if cfg.use_reference_rgb:
            colour = sampled[..., C:].reshape(V, K, R, 3)
            pre = pre + F.linear(colour, weight[:, pe_dim + 3 :])
        h = self.mlp_feat(torch.relu(pre))
        feat = h[..., : cfg.agg_dim]
        w = torch.sigmoid(h[..., cfg.agg_dim]) * valid.to(h.dtype)  # (V, K, R)
        w = w / (w.sum(1, keepdim=True) + 1e-6)
        mean = (w[..., None] * feat).sum(1)
        var = (w[..., None] * (feat - mean[:, None]) ** 2).sum(1)
        stats = None
        if cfg.photo_consistency or colours:
            c_mean = (w[..., None] * colour).sum(1)
            c_var = (w[..., None] * (colour - c_mean[:, None]) ** 2).sum(1)
            if colours:
                stats = torch.cat([c_mean, torch.sqrt(c_var + 1e-6)], -1)
        if not cfg.photo_consistency:
            return torch.cat([mean, var], -1), stats
        seen = valid.to(h.dtype).sum(1) / refs.mask.to(h.dtype).sum(1, keepdim=True).clamp(min=1.0)
        return torch.cat([mean, var, c_mean, c_var, seen[..., None]], -1), stats

    def view_angles(self, t: torch.Tensor, frames, refs: References) -> torch.Tensor:
        """How closely the references saw the points at ``t (V, R, 1)`` along the rays of
        :meth:`ray_frames` ``(V, R, 3)``: over the references the point projects into, the
        largest and the mean cosine between the target ray and the reference camera's ray to
        the point (0 when it projects into none), and the fraction it projects into."""
        o_ref, d_ref, _ = frames
        x_ref = o_ref + t[:, None] * d_ref  # (V, K, R, 3); the reference camera is at the origin
        uv, _, valid = project_points(x_ref, refs.intrinsics[:, :, None, :], refs.size())
        valid = _visible(valid & refs.mask[:, :, None], uv, refs)
        return view_angle_features(x_ref, d_ref, valid, refs.mask)

    @staticmethod
    def place(origins: torch.Tensor, directions: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Where the points at ``t (V, R, 1)`` along rays ``(V, R, 3)`` (normalised frame)
        lie: their height z, their horizontal distance from the scene centre, the ray's
        vertical direction d_z and ``t`` itself, ``(V, R, 4)``."""
        x = origins + t * directions
        return torch.cat([x[..., 2:], x[..., :2].norm(dim=-1, keepdim=True), directions[..., 2:], t], -1)

    def aggregate(self, points: torch.Tensor, directions: torch.Tensor, refs: References) -> torch.Tensor:
        """Pooled feature ``(V, R, pooled_dim)`` at ``points (V, R, 3)`` seen along ``directions``."""
        t = torch.zeros(points.shape[:-1] + (1,), dtype=points.dtype, device=points.device)
        return self.aggregate_at(t, self.ray_frames(points, directions, refs), refs)

    def forward(self, origins: torch.Tensor, directions: torch.Tensor, refs: References, steps: int | None = None):
        """March rays ``(V, R, 3)`` (normalised frame, unit directions).

        In training mode on the CPU this runs :func:`arm_nbv.nn.march.march_references`, the
        same function restructured for speed; in eval mode it is the reference implementation
        below (the ``eager`` backend).

        Returns:
            mu ``(V, R, 3)``, logvar ``(V, R, 3)`` (logit space) and t ``(V, R)`` the final
            distance along each ray (normalised units).
        """
        cfg = self.config
        if self.training and type(self) is UncertaintyNetwork and origins.device.type == "cpu":
            from .march import march_references  # the same function, restructured (arm_nbv/nn/march.py)

            mu, logvar, t = march_references(self, origins, directions, refs, steps)
            return mu, logvar, t
        steps = cfg.steps if steps is None else int(steps)
        V, R, _ = origins.shape
        frames = self.ray_frames(origins, directions, refs)
        t = torch.full((V, R, 1), cfg.near, dtype=origins.dtype, device=origins.device)
        h = torch.zeros(V * R, cfg.lstm_hidden, dtype=origins.dtype, device=origins.device)
        c = torch.zeros_like(h)
        for _ in range(steps):
            agg = self.aggregate_at(t, frames, refs)
            h, c = self.lstm(agg.reshape(V * R, -1), (h, c))
            dt = self.step_head(h).reshape(V, R, 1) * self.step_scale
            t = (t + dt).clamp(cfg.near, cfg.far)
        agg, colours = self._pool(t, frames, refs, colours=cfg.out_reads_colours)
        if cfg.out_reads_marcher:
            agg = torch.cat([agg, h.reshape(V, R, -1)], -1)
        if cfg.out_reads_angles:
            agg = torch.cat([agg, self.view_angles(t, frames, refs)], -1)
        if cfg.out_reads_colours:
            agg = torch.cat([agg, colours], -1)
        if cfg.out_reads_place:
            agg = torch.cat([agg, self.place(origins, directions, t)], -1)
        out = self.mlp_out(agg)
        mu = out[..., :3]
        raw = self.mlp_var(agg) if cfg.uncertainty_hidden else out[..., 3:]
        logvar = cfg.logvar_min + F.softplus(raw - cfg.logvar_min)
        logvar = cfg.logvar_max - F.softplus(cfg.logvar_max - logvar)
        return mu, logvar, t[..., 0]


def view_angle_features(x_ref: torch.Tensor, d_ref: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(V, R, 3)``: per target ray, the largest and the mean cosine between it and each
    reference camera's ray to the final point ``x_ref (V, K, R, 3)`` (0 when the point
    projects into none), and the fraction of the references ``mask (V, K)`` it projects into
    (``valid (V, K, R)``)."""
    cos = (F.normalize(x_ref, dim=-1) * d_ref).sum(-1)  # (V, K, R)
    seen = valid.to(cos.dtype)
    count = seen.sum(1)
    best = torch.where(valid, cos, torch.full_like(cos, -1.0)).amax(1)
    best = torch.where(count > 0, best, torch.zeros_like(best))
    mean = (cos * seen).sum(1) / count.clamp(min=1.0)
    frac = count / mask.to(cos.dtype).sum(1, keepdim=True).clamp(min=1.0)
    return torch.stack([best, mean, frac], -1)
