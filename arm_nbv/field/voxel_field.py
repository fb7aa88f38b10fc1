"""A dense voxel grid of density and colour over a contracted, unbounded scene.

Coordinates. A world point ``x`` [m] is first put in *unit-cube* coordinates
``u = (x - centre) / half_size``, where the object fills the cube ``|u|∞ ≤ 1``; then
contracted (mip-NeRF 360's contraction, with the ∞-norm so that it fills a cube)::

    contract(u) = u                          if |u|∞ ≤ 1
                  (2 - 1/|u|∞) · u / |u|∞    otherwise

which maps all of space into ``[-2, 2]³``: the object keeps a uniform resolution, and the
table, floor and walls farther out share the shell ``1 < |c|∞ < 2`` at a resolution that
falls off as ``1/|u|²`` (a voxel of the shell at contracted radius ``m`` spans
``1/(2 - m)²`` times its contracted size).

The grid holds ``res³`` vertices over that cube, four channels each: raw density and raw
colour. A point's values are the trilinear interpolation of its eight neighbours, written
as a gather so that only the sampled points are touched. Density is
``σ = softplus(raw + b)`` [1 / unit-cube length] with ``b`` chosen so that the empty grid has
opacity ``alpha_init`` over one voxel step; colour is ``sigmoid(raw)`` (Lambertian: no
dependence on the viewing direction).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["VoxelField", "contract", "uncontract"]

EXTENT = 2.0
"""The contracted cube is [-EXTENT, EXTENT]³."""
EMPTY_RAW = -30.0
"""``raw + bias`` of an empty vertex: ``softplus(-30) ≈ 1e-13``."""


def uncontract(c: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`contract` (``|c|∞`` is clamped below 2, which is infinitely far)."""
    m = c.abs().amax(-1, keepdim=True).clamp(1e-9, EXTENT - 1e-4)
    return torch.where(m <= 1.0, c, c / (m * (2.0 - m)))


def contract(u: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` unit-cube coordinates → contracted coordinates in ``[-2, 2]³``."""
    m = u.abs().amax(-1, keepdim=True).clamp_min(1e-9)
    return torch.where(m <= 1.0, u, (2.0 - 1.0 / m) * u / m)


class _WeightedGather(torch.autograd.Function):
    """``out[n] = Σ_k weights[n, k] · grid[index[n, k]]``, whose gradient with respect to the
    grid is one ``index_add_`` of the weighted output gradients (``weights`` and ``index``
    get none)."""

    @staticmethod
    def forward(ctx, grid: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(index, weights)
        ctx.grid_shape = grid.shape
        return F.embedding_bag(index, grid, per_sample_weights=weights, mode="sum")

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        index, weights = ctx.saved_tensors
        grad = torch.zeros(ctx.grid_shape, dtype=grad_out.dtype)
        grad.index_add_(0, index.reshape(-1), (weights[:, :, None] * grad_out[:, None, :]).reshape(-1, grad.shape[1]))
        return grad, None, None


class VoxelField:
    """Density and colour on a ``res³`` grid (see the module docstring).

    Attributes:
        grid: ``(res³, 4)`` raw values, density first; a leaf tensor the fit optimises.
        background: ``(3,)`` raw colour of what lies beyond the far plane.
        occupied: ``(res³,)`` bool, the voxels that are sampled (all of them until
            :meth:`update_occupancy` is called).
    """

    def __init__(self, resolution: int, alpha_init: float = 1e-3, grid: torch.Tensor | None = None,
                 background: torch.Tensor | None = None, density_bias: float | None = None):
        self.resolution = int(resolution)
        n = self.resolution**3
        step = self.voxel_size
        self.density_bias = float(density_bias) if density_bias is not None else \
            math.log(math.expm1(-math.log1p(-alpha_init) / step))
        self.grid = (grid if grid is not None else torch.zeros(n, 4)).float().requires_grad_(True)
        self.background = (background if background is not None else torch.zeros(3)).float().requires_grad_(True)
        self.occupied = torch.ones(n, dtype=torch.bool)

    @property
    def voxel_size(self) -> float:
        """Edge length of one voxel in contracted coordinates."""
        return 2.0 * EXTENT / (self.resolution - 1)

    def parameters(self) -> list[torch.Tensor]:
        return [self.grid, self.background]

    def _to_index_space(self, c: torch.Tensor) -> torch.Tensor:
        return ((c + EXTENT) / (2.0 * EXTENT) * (self.resolution - 1)).clamp(0.0, self.resolution - 1 - 1e-4)

    def query(self, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density ``(N,)`` and colour ``(N, 3)`` at contracted points ``(N, 3)``."""
        raw = self.trilinear(c)
        return F.softplus(raw[:, 0] + self.density_bias), torch.sigmoid(raw[:, 1:])

    def trilinear(self, c: torch.Tensor) -> torch.Tensor:
        """``(N, 4)`` raw values at contracted points ``(N, 3)``: the eight vertices around
        each point, weighted by the volumes of the opposite sub-boxes (one weighted
        ``embedding_bag`` sum, which touches only those vertices)."""
        r = self.resolution
        p = self._to_index_space(c)
        i0 = p.floor()
        f = p - i0
        i0 = i0.long()
        base = (i0[:, 0] * r + i0[:, 1]) * r + i0[:, 2]
        offsets = torch.tensor([(dx * r + dy) * r + dz for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])
        wx, wy, wz = (torch.stack([1.0 - f[:, k], f[:, k]], 1) for k in range(3))
        weights = (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]).reshape(-1, 8)
        return _WeightedGather.apply(self.grid, base[:, None] + offsets, weights)

    def nearest_density(self, c: torch.Tensor) -> torch.Tensor:
        """``(N,)`` density of the vertex nearest to each contracted point (no gradient):
        the cheap look-up that decides which samples a ray still sees."""
        r = self.resolution
        i = self._to_index_space(c).round().long()
        return F.softplus(self.grid.detach()[(i[:, 0] * r + i[:, 1]) * r + i[:, 2], 0] + self.density_bias)

    def is_occupied(self, c: torch.Tensor) -> torch.Tensor:
        """``(N,)`` bool: whether the voxel nearest to each contracted point is occupied."""
        r = self.resolution
        i = self._to_index_space(c).round().long()
        return self.occupied[(i[:, 0] * r + i[:, 1]) * r + i[:, 2]]

    @torch.no_grad()
    def update_occupancy(self, threshold: float) -> float:
        """Mark as occupied every voxel within one voxel of one whose opacity over its own
        extent (the metric extent in the contracted shell) reaches ``threshold``; returns
        the occupied fraction."""
        r = self.resolution
        sigma = F.softplus(self.grid[:, 0] + self.density_bias).view(r, r, r)
        axis = torch.linspace(-EXTENT, EXTENT, r)
        c = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1)
        m = c.abs().amax(-1)
        stretch = torch.where(m <= 1.0, torch.ones_like(m), 1.0 / (2.0 - m.clamp(max=2.0 - 1e-3)) ** 2)
        alpha = 1.0 - torch.exp(-sigma * self.voxel_size * stretch)
        dilated = F.max_pool3d(alpha[None, None], 3, stride=1, padding=1)[0, 0]
        self.occupied = (dilated >= threshold).reshape(-1)
        return float(self.occupied.float().mean())

    @torch.no_grad()
    def grown(self, resolution: int) -> "VoxelField":
        """The same field resampled (trilinearly) onto a finer grid, with the same density
        bias; occupancy resets to everything."""
        r = self.resolution
        vol = self.grid.detach().T.reshape(1, 4, r, r, r)
        new = F.interpolate(vol, size=(resolution,) * 3, mode="trilinear", align_corners=True)
        return VoxelField(resolution, grid=new.reshape(4, -1).T.contiguous(),
                          background=self.background.detach().clone(), density_bias=self.density_bias)

    def vertices(self) -> torch.Tensor:
        """``(res³, 3)`` contracted coordinates of the grid's vertices (in storage order)."""
        axis = torch.linspace(-EXTENT, EXTENT, self.resolution)
        return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)

    @torch.no_grad()
    def fill_colour(self, rgb: torch.Tensor) -> None:
        """Set every vertex's colour and the background to ``rgb`` ``(3,)`` in (0, 1)."""
        raw = torch.logit(torch.as_tensor(rgb, dtype=torch.float32).clamp(0.02, 0.98))
        self.grid[:, 1:] = raw
        self.background.copy_(raw)

    @torch.no_grad()
    def empty_out(self, vertices: torch.Tensor) -> None:
        """Make the vertices ``(K,)`` (indices) empty: density ~0, hence skipped."""
        self.grid[vertices, 0] = EMPTY_RAW - self.density_bias

    def state(self) -> dict:
        """What a checkpoint holds of the field."""
        return {"resolution": self.resolution, "grid": self.grid.detach().clone(),
                "background": self.background.detach().clone(), "density_bias": self.density_bias,
                "occupied": self.occupied.clone()}

    @classmethod
    def from_state(cls, state: dict) -> "VoxelField":
        field = cls(int(state["resolution"]), grid=state["grid"], background=state["background"],
                    density_bias=float(state["density_bias"]))
        field.occupied = state["occupied"].bool()
        return field
