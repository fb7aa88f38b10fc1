"""The training data in memory: every object folder rendered by ``arm-nbv data``, at the
model's input size, in the normalised frame the network reads (:class:`TrainingData`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..camera import Intrinsics
from ..data import load_object
from ..errors import ArmNbvError
from ..nn.render import normalise_poses

__all__ = ["TrainingData"]


class TrainingData:
    """Every object folder of a data directory in memory at the model's input size.

    Attributes:
        images: per object ``(V, 3, H, W)`` uint8 tensors.
        poses: per object ``(V, 4, 4)`` float32 camera_to_world in the normalised frame.
        object_pixels: per object, per view, the flat indices of the pixels that see the
            object (None unless loaded with ``masks``).
        intrinsics: the (shared) intrinsics at ``(H, W)``.
        names: object names.
    """

    def __init__(self, folders: list[Path], height: int, width: int, progress: bool = True, masks: bool = False):
        if not folders:
            raise ArmNbvError("no rendered objects found: run `arm-nbv data --out DIR` first and pass --data DIR")
        if height != width:
            raise ArmNbvError(f"training data is square; the model input is {height}×{width}")
        self.images, self.poses, self.directions, self.names, self.ray_depth = [], [], [], [], []
        self.object_pixels: list[list[torch.Tensor]] | None = [] if masks else None
        intr = None
        for folder in tqdm(folders, desc="loading data", unit="obj", disable=not progress):
            ob = load_object(folder, size=height, depth=True, mask=masks)
            if intr is None:
                intr = ob.intrinsics
            elif not np.allclose([intr.fx, intr.fy, intr.cx, intr.cy],
                                 [ob.intrinsics.fx, ob.intrinsics.fy, ob.intrinsics.cx, ob.intrinsics.cy]):
                raise ArmNbvError(f"{folder}: its camera differs from the first object's; "
                                  "render all training data with one camera")
            T = normalise_poses(ob.camera_to_world, ob.scene_center, ob.scene_radius)
            self.images.append(torch.from_numpy(ob.rgb).permute(0, 3, 1, 2).contiguous())
            self.poses.append(torch.as_tensor(T, dtype=torch.float32))
            d = T[:, :3, 3] / np.linalg.norm(T[:, :3, 3], axis=1, keepdims=True)
            self.directions.append(d)
            self.names.append(ob.name)
            if masks:
                self.object_pixels.append([torch.from_numpy(np.flatnonzero(m).astype(np.int32)) for m in ob.mask])
            self.ray_depth.append(ob.depth.reshape(len(ob.depth), -1) / ob.scene_radius)  # z-depth, normalised
        self.intrinsics: Intrinsics = intr
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1).reshape(-1, 3)
        ray_scale = np.linalg.norm(d_cam, axis=1).astype(np.float32)  # distance along the ray per unit z-depth
        self.ray_depth = [torch.from_numpy((d * ray_scale).astype(np.float16)) for d in self.ray_depth]
        self.pixel_directions = torch.as_tensor(d_cam, dtype=torch.float32)  # (H*W, 3) camera frame

    def __len__(self) -> int:
        return len(self.images)

    @property
    def views(self) -> int:
        return sum(len(x) for x in self.images)
