"""The inference march of :class:`~arm_nbv.nn.network.UncertaintyNetwork`, restructured for speed.

:meth:`UncertaintyNetwork.forward` is the reference: it is what training differentiates
and what every faster path is checked against. :class:`Marcher` computes the same
function with the same weights, reorganised in three exact ways:

1. **Bilinear sampling as a gather.** Each reference's sampling map is stored once,
   channels last, padded with a one-pixel border of zeros, in one table
   :class:`FeatureTable` ``(N·(Hf+2)·(Wf+2), C)``. The bilinear sample of a point is the
   weighted sum of four table rows (``torch.nn.functional.embedding_bag``), which is
   ``grid_sample(..., padding_mode="zeros", align_corners=False)`` for every point inside
   the image, arrives in the (points, channels) layout the MLP wants, and needs no copy of
   the maps per (view, reference) pair.
2. **Only the points a reference sees.** A point outside a reference's image (or behind
   it) gets weight 0 in the pooling (``w · valid``), so MLP_feat's output there is never
   used: the march evaluates MLP_feat only at the valid (point, reference) pairs and
   scatters the results back. Early in the march most points lie in front of every
   reference's field of view (the share of valid pairs: ``docs/renderer_speed.md``).
3. **One matrix product for MLP_feat's first layer.** The positional encoding, the ray
   direction and the raw colour of a point go through one ``addmm`` whose bias is the
   sampled feature, instead of three products and three additions.

The float32 results agree with the reference to rounding (~1e-6).

:meth:`Marcher.forward` takes and returns plain tensors, so that the same code can be
traced for other runtimes (:mod:`arm_nbv.nn.backends`): with ``dense=True`` it evaluates
every pair (no data-dependent shapes) and samples with gathers instead of
``embedding_bag``, the form ONNX and OpenVINO take.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .network import UncertaintyNetwork, hidden_at, positional_encoding, view_angle_features

__all__ = ["FeatureTable", "MarchInputs", "Marcher", "feature_table", "joined_hidden"]


@dataclass(frozen=True)
class FeatureTable:
    """Every reference's sampling map and image, channels last, zero-padded by one pixel.

    Attributes:
        features: ``(N·(Hf+2)·(Wf+2), C)`` rows of the sampling maps.
        rgb: ``(N·(H+2)·(W+2), 3)`` rows of the images (None when the model reads no colour).
        feature_size: ``(Hf, Wf)`` of a sampling map [px].
        image_size: ``(H, W)`` of an image [px]; the intrinsics refer to it.
        hidden: ``(N, H, W)`` bool, the pixels that do not show the scene (the arm): no point
            that projects onto one is pooled (:class:`~arm_nbv.nn.network.References`); None
            when every pixel shows it.
    """

    features: torch.Tensor
    rgb: torch.Tensor | None
    feature_size: tuple[int, int]
    image_size: tuple[int, int]
    hidden: torch.Tensor | None = None

    def __len__(self) -> int:
        hf, wf = self.feature_size
        return int(self.features.shape[0]) // ((hf + 2) * (wf + 2))

    def extended(self, other: "FeatureTable") -> "FeatureTable":
        """This table followed by ``other``'s references (same sizes)."""
        if other.feature_size != self.feature_size or other.image_size != self.image_size:
            raise ValueError(f"cannot join tables of {self.feature_size}/{self.image_size} and "
                             f"{other.feature_size}/{other.image_size} px")
        rgb = None if self.rgb is None else torch.cat([self.rgb, other.rgb])
        hidden = joined_hidden([(self.hidden, len(self)), (other.hidden, len(other))], self.image_size,
                               self.features.device)
        return FeatureTable(torch.cat([self.features, other.features]), rgb, self.feature_size, self.image_size,
                            hidden)


def joined_hidden(parts, size: tuple[int, int], device) -> torch.Tensor | None:
    """The hidden pixels of references joined in order: ``parts`` are ``(hidden or None,
    count)``, each None standing for ``count`` images with none hidden; None when no part
    has any."""
    if all(h is None for h, _ in parts):
        return None
    return torch.cat([torch.zeros((n, *size), dtype=torch.bool, device=device) if h is None else h for h, n in parts])


def _padded_rows(maps: torch.Tensor) -> torch.Tensor:
    """``(N, C, H, W)`` → ``(N·(H+2)·(W+2), C)``: channels last, one-pixel zero border."""
    return F.pad(maps, (1, 1, 1, 1)).permute(0, 2, 3, 1).reshape(-1, maps.shape[1]).contiguous()


def feature_table(maps: torch.Tensor, rgb: torch.Tensor | None, hidden: torch.Tensor | None = None) -> FeatureTable:
    """The :class:`FeatureTable` of sampling maps ``(N, C, Hf, Wf)``, images ``(N, 3, H, W)``
    and their hidden pixels ``(N, H, W)`` (None: none)."""
    size = ((int(rgb.shape[-2]), int(rgb.shape[-1])) if rgb is not None
            else (2 * int(maps.shape[-2]), 2 * int(maps.shape[-1])))
    if hidden is not None and tuple(hidden.shape) != (int(maps.shape[0]), *size):
        raise ValueError(f"hidden pixels must be (N, H, W) = {(int(maps.shape[0]), *size)}, got {tuple(hidden.shape)}")
    return FeatureTable(_padded_rows(maps), None if rgb is None else _padded_rows(rgb),
                        (int(maps.shape[-2]), int(maps.shape[-1])), size, hidden)


@dataclass(frozen=True)
class MarchInputs:
    """The target rays of ``V`` views and their ``K`` references each.

    Attributes:
        origins: ``(V, R, 3)`` ray origins (normalised scene frame).
        directions: ``(V, R, 3)`` unit directions.
        rotation: ``(V, K, 3, 3)`` world → reference camera rotations.
        translation: ``(V, K, 3)`` world → reference camera translations.
        intrinsics: ``(V, K, 4)`` fx, fy, cx, cy [px of the table's images].
        mask: ``(V, K)`` bool, False for padding.
        index: ``(V, K)`` long, the reference (table block) of each pair.
    """

    origins: torch.Tensor
    directions: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor
    intrinsics: torch.Tensor
    mask: torch.Tensor
    index: torch.Tensor

    def as_tuple(self) -> tuple[torch.Tensor, ...]:
        return (self.origins, self.directions, self.rotation, self.translation, self.intrinsics, self.mask,
                self.index)


class Marcher(nn.Module):
    """:meth:`UncertaintyNetwork.forward` at inference, restructured (see the module docstring).

    Args:
        model: the network whose weights are used (shared, not copied).
        steps: LSTM steps (None: the model's).
        dense: evaluate every (point, reference) pair and sample with plain gathers (the
            traceable form); False skips the pairs a reference does not see.
    """

    def __init__(self, model: UncertaintyNetwork, steps: int | None = None, dense: bool = False,
                 bag: bool = True):
        super().__init__()
        if type(model) is not UncertaintyNetwork:
            raise TypeError(f"Marcher runs an UncertaintyNetwork, got {type(model).__name__}")
        self.model = model
        cfg = model.config
        self.steps = cfg.steps if steps is None else int(steps)
        self.dense = bool(dense)
        self.bag = bool(bag) and not dense
        self.pe_dim = 3 * (1 + 2 * cfg.pe_frequencies)
        self.feat_layers = sum(isinstance(m, nn.Linear) for m in model.mlp_feat)

    def _weights(self) -> dict[str, torch.Tensor]:
        """The model's weights as the march multiplies them, from its parameters (so that
        gradients flow when training). Products take their weights stored (in, out): MKL's
        product is up to twice as fast on them as on nn.Linear's transposed view of (out, in)
        on this kind of CPU. The LSTM cell is one product over [x, h], its gate rows reordered
        from torch's (i, f, g, o) to (i, f, o, g), so that one sigmoid covers three gates."""
        model = self.model
        lstm, H = model.lstm, model.config.lstm_hidden
        order = torch.cat([torch.arange(0, 2 * H), torch.arange(3 * H, 4 * H), torch.arange(2 * H, 3 * H)])
        w = {"point": model.feat_in_point.weight.T.contiguous(),  # rows: γ(x) | d | rgb
             "cell": torch.cat([lstm.weight_ih, lstm.weight_hh], 1)[order].T.contiguous(),
             "cell_bias": (lstm.bias_ih + lstm.bias_hh)[order]}
        layers = [m for m in model.mlp_feat if isinstance(m, nn.Linear)]
        for i, layer in enumerate(layers):
            w[f"feat{i}"], w[f"feat_bias{i}"] = layer.weight.T.contiguous(), layer.bias
        return w

    # ----------------------------------------------------------------- sampling
    @staticmethod
    def _corners(u: torch.Tensor, v: torch.Tensor, block: torch.Tensor, size: tuple[int, int],
                 image_size: tuple[int, int]):
        """Rows ``(Q, 4)`` of the padded table and bilinear weights ``(Q, 4)`` of the points at
        pixel ``(u, v)`` of the ``image_size`` image, in a map of ``size`` (``align_corners=False``)."""
        hs, ws = size
        x = u * (ws / image_size[1]) - 0.5
        y = v * (hs / image_size[0]) - 0.5
        x = x.clamp(-1.0, ws - 1e-3)  # valid points lie in [-0.5, ws - 0.5]; others only need a finite row
        y = y.clamp(-1.0, hs - 1e-3)
        x0, y0 = torch.floor(x), torch.floor(y)
        fx, fy = x - x0, y - y0
        pitch = ws + 2
        base = block * ((hs + 2) * pitch) + (y0.long() + 1) * pitch + (x0.long() + 1)
        rows = torch.stack([base, base + 1, base + pitch, base + pitch + 1], -1)
        gx, gy = 1.0 - fx, 1.0 - fy
        weights = torch.stack([gx * gy, fx * gy, gx * fy, fx * fy], -1)
        return rows, weights

    def _sample(self, table: torch.Tensor, rows: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        if not self.bag:
            return (table[rows] * weights[..., None]).sum(-2)
        return F.embedding_bag(rows, table, per_sample_weights=weights, mode="sum")

    # ------------------------------------------------------------------- march
    def _evaluate(self, W, t, frames, intr, mask, index, ray_ids, features, rgb_table, image_size, feature_size,
                  hidden=None, colours: bool = False):
        """Pooled feature ``(V, R, pooled)`` at ``t (V, R)``; with ``colours`` also the
        references' colour mean ‖ std ``(V, R, 6)``, and always the points' validity and
        reference-frame positions (for :meth:`UncertaintyNetwork.view_angles`)."""
        model, cfg = self.model, self.model.config
        o_ref, d_ref = frames  # (V, K, R, 3)
        V, K, R, _ = o_ref.shape
        x_ref = o_ref + t[:, None, :, None] * d_ref
        h_img, w_img = image_size
        z = x_ref[..., 2]
        zc = z.clamp(min=1e-4)
        u = intr[..., 0] * x_ref[..., 0] / zc + intr[..., 2]
        v = intr[..., 1] * x_ref[..., 1] / zc + intr[..., 3]
        gx, gy = u / w_img * 2.0 - 1.0, v / h_img * 2.0 - 1.0
        valid = (z > 1e-4) & (gx.abs() <= 1.0) & (gy.abs() <= 1.0) & mask[:, :, None]  # (V, K, R)
        block = index[:, :, None].expand(V, K, R)
        if hidden is not None:
            valid = valid & ~hidden_at(hidden, block, u, v)
        if self.dense:
            sel = None
            xq, dq, uq, vq, bq = x_ref, d_ref, u, v, block
        else:
            sel = valid.reshape(-1).nonzero()[:, 0]
            xq, dq = x_ref.reshape(-1, 3)[sel], d_ref.reshape(-1, 3)[sel]
            uq, vq, bq = u.reshape(-1)[sel], v.reshape(-1)[sel], block.reshape(-1)[sel]
        rows, wts = self._corners(uq, vq, bq, feature_size, image_size)
        pre = self._sample(features, rows, wts)
        parts = [positional_encoding(xq, cfg.pe_frequencies), dq]
        colour = None
        if cfg.use_reference_rgb:
            rows_c, wts_c = self._corners(uq, vq, bq, image_size, image_size)
            colour = self._sample(rgb_table, rows_c, wts_c)
            parts.append(colour)
        inp = torch.cat(parts, -1)
        C = pre.shape[-1]
        pre = torch.addmm(pre.reshape(-1, C), inp.reshape(-1, inp.shape[-1]), W["point"])
        h = torch.relu_(pre)
        for i in range(self.feat_layers):  # MLP_feat: (Q or V·K·R, agg + 1)
            h = torch.addmm(W[f"feat_bias{i}"], h, W[f"feat{i}"])
            if i < self.feat_layers - 1:
                h = torch.relu_(h)
        want_colours = colour is not None and (cfg.photo_consistency or colours)
        if sel is None:
            pooled, stats = self._pool_dense(h.reshape(V, K, R, -1), valid,
                                             colour.reshape(V, K, R, 3) if want_colours else None, colours)
        else:
            pooled, stats = self._pool_compact(h, ray_ids.reshape(-1)[sel], V * R, colour if want_colours else None,
                                               colours, sel, valid)
            pooled = pooled.reshape(V, R, -1)
            stats = stats.reshape(V, R, -1) if stats is not None else None
        if cfg.photo_consistency:
            seen = valid.to(h.dtype).sum(1) / mask.to(h.dtype).sum(1, keepdim=True).clamp(min=1.0)
            pooled = torch.cat([pooled, seen[..., None]], -1)
        return pooled, stats, valid, x_ref

    def _pool_dense(self, h, valid, colour, colours: bool):
        """The reference pooling on ``(V, K, R, agg + 1)`` outputs of every pair."""
        A = self.model.config.agg_dim
        w = torch.sigmoid(h[..., A]) * valid.to(h.dtype)
        feat = h[..., :A]
        w = w / (w.sum(1, keepdim=True) + 1e-6)
        mean = (w[..., None] * feat).sum(1)
        var = (w[..., None] * (feat - mean[:, None]) ** 2).sum(1)
        pooled, stats = [mean, var], None
        if colour is not None:
            c_mean = (w[..., None] * colour).sum(1)
            c_var = (w[..., None] * (colour - c_mean[:, None]) ** 2).sum(1)
            if colours:
                stats = torch.cat([c_mean, torch.sqrt(c_var + 1e-6)], -1)
            if self.model.config.photo_consistency:
                pooled += [c_mean, c_var]
        return torch.cat(pooled, -1), stats

    def _pool_compact(self, h, rays_q, n_rays: int, colour, colours: bool, sel=None, pairs=None):
        """The pooling from the outputs ``(Q, agg + 1)`` of the valid pairs only, ``rays_q (Q,)``
        their rays: weighted sums by ``index_add``, the variance as E[f²] − mean²·(2 − Σw)
        (Σw = S / (S + 1e-6) with the reference's normalisation)."""
        A = self.model.config.agg_dim
        w = torch.sigmoid(h[:, A])[:, None]
        cols = [h[:, :A]] if colour is None else [h[:, :A], colour]
        width = sum(c.shape[1] for c in cols)
        if self.bag and not torch.is_grad_enabled():  # inference in torch: write the products in place
            vals = h.new_empty(h.shape[0], 1 + 2 * width)
            vals[:, :1] = w
            at = 1
            for c in cols:
                k = c.shape[1]
                wc = torch.mul(w, c, out=vals[:, at : at + k])
                torch.mul(wc, c, out=vals[:, at + width : at + width + k])
                at += k
            acc = h.new_zeros(n_rays, 1 + 2 * width).index_add_(0, rays_q, vals)
        else:  # training, or traced for another runtime: functional ops only
            wc = [w * c for c in cols]
            vals = torch.cat([w] + wc + [a * c for a, c in zip(wc, cols)], 1)
            # a scatter to each pair's own slot (unique indices: ONNX ScatterND), then the sum over K
            slots = torch.zeros(pairs.shape[0] * pairs.shape[1] * pairs.shape[2], vals.shape[1], dtype=h.dtype,
                                device=h.device).index_put((sel,), vals)
            acc = slots.reshape(pairs.shape[0], pairs.shape[1], pairs.shape[2], -1).sum(1).reshape(n_rays, -1)
        total = acc[:, :1]
        norm = 1.0 / (total + 1e-6)
        share = 2.0 - total * norm
        mean = acc[:, 1 : 1 + width] * norm
        var = (acc[:, 1 + width :] * norm - mean * mean * share).clamp(min=0.0)
        pooled, stats = [mean[:, :A], var[:, :A]], None
        if colour is not None:
            c_mean, c_var = mean[:, A:], var[:, A:]
            if colours:
                stats = torch.cat([c_mean, torch.sqrt(c_var + 1e-6)], -1)
            if self.model.config.photo_consistency:
                pooled += [c_mean, c_var]
        return torch.cat(pooled, -1), stats

    @staticmethod
    def _cell(W, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        """One step of the marcher's ``nn.LSTMCell`` on inputs ``x (B, in)``."""
        H = h.shape[1]
        gates = torch.addmm(W["cell_bias"], torch.cat([x, h], 1), W["cell"])
        gates[:, 3 * H :] *= 2.0  # tanh(x) = 2 σ(2x) − 1: torch's sigmoid is the faster kernel on CPU
        sig = torch.sigmoid_(gates)
        g = sig[:, 3 * H :] * 2.0 - 1.0
        c = sig[:, H : 2 * H] * c + sig[:, :H] * g
        h = sig[:, 2 * H : 3 * H] * (torch.sigmoid(2.0 * c) * 2.0 - 1.0)
        return h, c

    def forward(self, origins: torch.Tensor, directions: torch.Tensor, rotation: torch.Tensor,
                translation: torch.Tensor, intrinsics: torch.Tensor, mask: torch.Tensor, index: torch.Tensor,
                features: torch.Tensor, rgb: torch.Tensor | None, image_size: tuple[int, int],
                feature_size: tuple[int, int], hidden: torch.Tensor | None = None):
        """March the rays of :class:`MarchInputs` against a :class:`FeatureTable`'s rows
        (``hidden``: its hidden pixels, or None).

        Returns:
            mu ``(V, R, 3)``, logvar ``(V, R, 3)`` (logit space) and the final distance
            t ``(V, R)`` (normalised units), as :meth:`UncertaintyNetwork.forward`.
        """
        model, cfg = self.model, self.model.config
        V, R, _ = origins.shape
        rot_t = rotation.transpose(-1, -2)
        o_ref = torch.matmul(origins[:, None], rot_t) + translation[:, :, None, :]
        d_ref = torch.matmul(directions[:, None], rot_t)
        frames = (o_ref, d_ref)
        intr = intrinsics[:, :, None, :]
        ray_ids = (torch.arange(V, device=origins.device)[:, None, None] * R
                   + torch.arange(R, device=origins.device)[None, None, :]).expand(V, mask.shape[1], R)
        args = (frames, intr, mask, index, ray_ids, features, rgb, image_size, feature_size, hidden)
        W = self._weights()
        t = torch.full((V, R), cfg.near, dtype=origins.dtype, device=origins.device)
        h = torch.zeros(V * R, cfg.lstm_hidden, dtype=origins.dtype, device=origins.device)
        c = torch.zeros_like(h)
        for _ in range(self.steps):
            agg = self._evaluate(W, t, *args)[0]
            h, c = self._cell(W, agg.reshape(V * R, -1), h, c)
            dt = model.step_head(h).reshape(V, R) * model.step_scale
            t = (t + dt).clamp(cfg.near, cfg.far)
        agg, colours, valid, x_ref = self._evaluate(W, t, *args, colours=cfg.out_reads_colours)
        parts = [agg]
        if cfg.out_reads_marcher:
            parts.append(h.reshape(V, R, -1))
        if cfg.out_reads_angles:
            parts.append(view_angle_features(x_ref, d_ref, valid, mask))
        if cfg.out_reads_colours:
            parts.append(colours)
        if cfg.out_reads_place:
            parts.append(model.place(origins, directions, t[..., None]))
        agg = torch.cat(parts, -1) if len(parts) > 1 else agg
        out = model.mlp_out(agg)
        mu = out[..., :3]
        raw = model.mlp_var(agg) if cfg.uncertainty_hidden else out[..., 3:]
        logvar = cfg.logvar_min + F.softplus(raw - cfg.logvar_min)
        logvar = cfg.logvar_max - F.softplus(cfg.logvar_max - logvar)
        return mu, logvar, t


def march_references(model: UncertaintyNetwork, origins: torch.Tensor, directions: torch.Tensor, refs,
                     steps: int | None = None):
    """:class:`Marcher` on :class:`~arm_nbv.nn.network.References` (what training builds):
    differentiable in the weights, the features and the colours, as the reference is."""
    V, K = refs.mask.shape
    index = refs.index if refs.index is not None else torch.arange(V * K, device=origins.device).reshape(V, K)
    rgb = refs.rgb if refs.rgb is not None else refs.maps.new_zeros(refs.maps.shape[0], 3, *refs.size())
    table = feature_table(refs.maps, rgb)
    image_size = refs.size()
    if table.image_size != image_size:
        table = FeatureTable(table.features, table.rgb, table.feature_size, image_size)
    if refs.hidden is not None and tuple(refs.hidden.shape[-2:]) != image_size:
        raise ValueError(f"hidden pixels are {tuple(refs.hidden.shape[-2:])}, the references' images {image_size}")
    return Marcher(model, steps)(origins, directions, refs.rotation, refs.translation, refs.intrinsics, refs.mask,
                                 index, table.features, table.rgb, image_size, table.feature_size, refs.hidden)
