"""An offline radiance field fitted to a run's images on the CPU (the paper's third
experiment: how well the collected images reconstruct the scene).

A dense voxel grid of density and colour (DVGO / Plenoxels style, plain torch) over a
contracted, unbounded scene, fitted coarse to fine with empty-space skipping:

- :mod:`.voxel_field`: the grid, its contraction and trilinear interpolation;
- :mod:`.rendering`: rays, samples and the volume-rendering sums;
- :mod:`.fit`: the fit, rendering, scoring and checkpoints;
- :mod:`.runs`: a run directory's images, and the field fitted to them and scored (``arm-nbv fit``).
"""

from .config import FieldConfig
from .fit import FittedField, fit, fit_and_score, score
from .voxel_field import VoxelField

__all__ = ["FieldConfig", "FittedField", "VoxelField", "fit", "fit_and_score", "score"]
