"""An offline radiance field fitted to a run's images on the CPU (the paper's third
experiment: how well the collected images reconstruct the scene).

A dense voxel grid of density and colour (DVGO / Plenoxels style, plain torch) over a
contracted, unbounded scene, fitted coarse to fine with empty-space skipping:

- :mod:`.voxel_field`: the grid, its contraction and trilinear interpolation;
- :mod:`.rendering`: rays, samples and the volume-rendering sums;
- :mod:`.fit`: the fit, rendering, scoring and checkpoints;
- :mod:`.runs`: a run directory's images, and the field fitted to them and scored (``arm-nbv fit``);
- :mod:`.comparison`: the fields of ``arm-nbv eval planners --offline-field``.

What is fitted and what is scored. The arm holds the camera, so it shows in some of a
run's images and can show in a held-out view too: its pixels (the simulator's
segmentation, ``masks/NNN.png`` label 0 in a run) are never drawn as training rays, and
are left out of the held-out PSNR and SSIM. The field is then the scene without the arm,
scored where the scene is seen. The simulator's depth, where asked for
(``depth_weight``, ``arm-nbv fit --depth``), adds an L1 term on each ray's expected
distance; it is off by default, as the paper fits the colour alone.

Why it is written here: no packaged field fits on a CPU in minutes. nerfstudio runs on
the CPU but at seconds an iteration, nerfacc's occupancy sampler and tiny-cuda-nn need a
CUDA build, and an MLP NeRF needs far more steps than a few minutes allow. A dense grid
with trilinear interpolation needs neither a network nor a GPU: each step touches only the
eight vertices around each sample, and empty-space skipping keeps the samples near
surfaces.
"""

from .config import FieldConfig
from .fit import FittedField, fit, fit_and_score, score
from .voxel_field import VoxelField

__all__ = ["FieldConfig", "FittedField", "VoxelField", "fit", "fit_and_score", "score"]
