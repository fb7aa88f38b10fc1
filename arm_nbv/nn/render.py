"""Rendering colour, uncertainty and depth at novel views; scoring candidate views.

:class:`Renderer` splits the work the way a planner needs it: :meth:`Renderer.encode`
runs the CNN encoder once per reference image, :meth:`Renderer.render` and
:meth:`Renderer.utility` reuse those features for any number of target views (each with
its own subset of references, by default the ``max_references`` nearest by view
direction). :func:`render` is the one-call form.

Scene scale: the network works in a normalised frame (world minus ``scene_center``,
divided by ``scene_radius``, the hemisphere radius). Pass both; when they are omitted they
are estimated from the reference cameras (the point nearest to all optical axes, and the
mean distance of the cameras to it).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..camera import Intrinsics, as_intrinsics, invert_pose, rays
from ..errors import ArmNbvError
from .backends import Backend, resolve_backend
from .checkpoint import load_model
from .loss import sample_colour
from .march import FeatureTable, MarchInputs, feature_table, joined_hidden
from .network import References, UncertaintyNetwork

log = logging.getLogger(__name__)

__all__ = ["EncodedReferences", "ReferenceCache", "RenderResult", "Renderer", "render", "nearest_references",
           "estimate_scene", "resize_images", "normalise_poses"]


@dataclass(frozen=True)
class RenderResult:
    """Per target view: ``rgb (M, h, w, 3)`` in [0, 1], ``uncertainty (M, h, w)`` in
    [0, 0.25], ``depth (M, h, w)`` [m] along the optical axis (z-depth, as the sim's)."""

    rgb: np.ndarray
    uncertainty: np.ndarray
    depth: np.ndarray

    @property
    def utility(self) -> np.ndarray:
        """Mean uncertainty of each view ``(M,)``."""
        return self.uncertainty.reshape(len(self.uncertainty), -1).mean(1)


@dataclass(frozen=True)
class EncodedReferences:
    """Reference images encoded once (:meth:`Renderer.encode`).

    Attributes:
        features: ``(N, C, H/2, W/2)`` sampling maps (:meth:`UncertaintyNetwork.sampling_map`).
        rgb: ``(N, 3, H, W)`` the images resized to the model's input size.
        world_to_camera: ``(N, 4, 4)`` float32, normalised scene frame.
        intrinsics: ``(N, 4)`` fx, fy, cx, cy in pixels of the resized images.
        camera_to_world: ``(N, 4, 4)`` the reference poses as given (world frame) [m].
        source_intrinsics: the intrinsics of the given images.
        scene_center: ``(3,)`` [m]; scene_radius [m].
        table: the sampling maps and images as the fast backends read them
            (:func:`arm_nbv.nn.march.feature_table`); built from ``features`` when None.
        hidden: ``(N, H, W)`` bool at the resized images' size, the pixels that do not show
            the scene (the arm): no point that projects onto one is pooled; None when every
            pixel shows it.
    """

    features: torch.Tensor
    rgb: torch.Tensor
    world_to_camera: torch.Tensor
    intrinsics: torch.Tensor
    camera_to_world: np.ndarray
    source_intrinsics: Intrinsics
    scene_center: np.ndarray
    scene_radius: float
    table: FeatureTable | None = None
    hidden: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def feature_table(self) -> FeatureTable:
        """:attr:`table`, built (once) from the maps when it was not given."""
        if self.table is None:
            object.__setattr__(self, "table", feature_table(self.features, self.rgb, self.hidden))
        return self.table

    def extended(self, other: "EncodedReferences") -> "EncodedReferences":
        """These references followed by ``other``'s, encoded in the same scene frame."""
        if not (np.allclose(other.scene_center, self.scene_center) and other.scene_radius == self.scene_radius):
            raise ValueError("references encoded in different scene frames cannot be joined: encode them with the "
                             "same scene_center and scene_radius")
        if other.source_intrinsics != self.source_intrinsics:
            raise ValueError("references taken with different intrinsics cannot be joined")
        hidden = joined_hidden([(self.hidden, len(self)), (other.hidden, len(other))], tuple(self.rgb.shape[-2:]),
                               self.rgb.device)
        return EncodedReferences(
            features=torch.cat([self.features, other.features]), rgb=torch.cat([self.rgb, other.rgb]),
            world_to_camera=torch.cat([self.world_to_camera, other.world_to_camera]),
            intrinsics=torch.cat([self.intrinsics, other.intrinsics]),
            camera_to_world=np.concatenate([self.camera_to_world, other.camera_to_world]),
            source_intrinsics=self.source_intrinsics, scene_center=self.scene_center,
            scene_radius=self.scene_radius, table=self.feature_table().extended(other.feature_table()), hidden=hidden)


def estimate_scene(camera_to_world: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre ``(3,)`` [m] nearest (least squares) to every optical axis, and the mean
    camera distance to it [m]. With one camera (or parallel axes) the centre is put one
    unit... the mean camera-to-origin distance in front of the first camera."""
    T = np.asarray(camera_to_world, dtype=float)
    c = T[:, :3, 3]
    z = T[:, :3, 2]
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for ci, zi in zip(c, z):
        P = np.eye(3) - np.outer(zi, zi)
        A += P
        b += P @ ci
    if len(T) >= 2 and np.linalg.cond(A) < 1e6:
        center = np.linalg.solve(A, b)
    else:
        center = c[0] + z[0] * max(np.linalg.norm(c[0]), 1e-3)
    radius = float(np.mean(np.linalg.norm(c - center, axis=1)))
    return center, max(radius, 1e-6)


def normalise_poses(camera_to_world: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """Poses ``(N, 4, 4)`` in the normalised scene frame (translation − centre) / radius."""
    T = np.array(camera_to_world, dtype=float, copy=True)
    T[..., :3, 3] = (T[..., :3, 3] - np.asarray(center, dtype=float)) / float(radius)
    return T


def resize_images(images: np.ndarray, height: int, width: int) -> np.ndarray:
    """Images ``(N, H, W, 3)`` (float in [0, 1] or uint8) → float32 ``(N, height, width, 3)``
    by area interpolation (the training data is downsampled the same way)."""
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"reference images must be (N, H, W, 3), got shape {images.shape}")
    if images.dtype == np.uint8:
        images = images.astype(np.float32) / 255.0
    images = images.astype(np.float32, copy=False)
    if images.shape[1:3] == (height, width):
        return np.ascontiguousarray(images)
    interp = cv2.INTER_AREA if images.shape[1] >= height else cv2.INTER_LINEAR
    return np.stack([cv2.resize(im, (width, height), interpolation=interp) for im in images])


def nearest_references(reference_poses: np.ndarray, target_poses: np.ndarray, center: np.ndarray,
                       k: int) -> np.ndarray:
    """Indices ``(M, min(k, N))`` of the ``k`` references nearest to each target by view
    direction (angle between the camera positions seen from ``center``), nearest first."""
    ref = np.asarray(reference_poses)[:, :3, 3] - center
    tgt = np.asarray(target_poses)[:, :3, 3] - center
    ref = ref / np.maximum(np.linalg.norm(ref, axis=1, keepdims=True), 1e-12)
    tgt = tgt / np.maximum(np.linalg.norm(tgt, axis=1, keepdims=True), 1e-12)
    angle = np.arccos(np.clip(tgt @ ref.T, -1.0, 1.0))
    k = min(int(k), len(ref))
    return np.argsort(angle, axis=1, kind="stable")[:, :k]


class Renderer:
    """Encodes references once and renders or scores many target views with them.

    Args:
        model: the network; None loads the shipped default.
        device: torch device (CPU by default).
        chunk_rays: rays × references evaluated together (bounds memory).
        backend: the runtime of the march (:mod:`arm_nbv.nn.backends`); None or
            ``"auto"`` takes the fastest installed one that agrees with ``"eager"``.
    """

    def __init__(self, model: UncertaintyNetwork | None = None, device: str | torch.device = "cpu",
                 chunk_rays: int = 60_000, backend: str | None = None):
        self.device = torch.device(device)
        self.model = (model if model is not None else load_model(device=self.device)).to(self.device).eval()
        self.chunk_rays = int(chunk_rays)
        name = backend
        if type(self.model) is not UncertaintyNetwork or self.device.type != "cpu":
            if backend not in (None, "auto", "eager"):
                resolve_backend(backend)  # an unknown name is still an error
                raise ArmNbvError(f"backend '{backend}' runs an UncertaintyNetwork on the CPU; this renderer has a "
                                 f"{type(self.model).__name__} on {self.device}: use backend='eager'")
            name = "eager"
        self.backend = Backend(name, self.model)

    @property
    def config(self):
        return self.model.config

    @torch.inference_mode()
    def encode(self, images: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
               scene_center: Sequence[float] | None = None, scene_radius: float | None = None,
               hidden: np.ndarray | None = None) -> EncodedReferences:
        """Encode reference ``images (N, H, W, 3)`` (float [0, 1] or uint8) taken at
        ``camera_to_world (N, 4, 4)`` [m] with ``intrinsics`` (of the given images).

        ``hidden`` (``(N, H, W)`` bool, or one ``(H, W)`` mask or None per image) marks the
        pixels that do not show the scene, such as the
        arm in a wrist camera's image (the simulator's segmentation): a point that projects
        onto one counts as unseen by that image, as a point outside it does, and is not
        pooled (the encoder's features beside the arm, and a bilinear sample within a pixel
        of it, still carry some of it). An image's pixel at the network's input size is hidden where any of its
        source pixels is. None (the default): every pixel shows the scene.
        """
        intrinsics = as_intrinsics(intrinsics)
        poses = np.asarray(camera_to_world, dtype=float)
        images = np.asarray(images)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"reference poses must be (N, 4, 4) camera_to_world, got shape {poses.shape}")
        if len(images) != len(poses) or len(poses) == 0:
            raise ValueError(f"need one pose per reference image and at least one of each, "
                             f"got {len(images)} images and {len(poses)} poses")
        if images.ndim == 4 and images.shape[1:3] != (intrinsics.height, intrinsics.width):
            raise ValueError(f"reference images are {images.shape[2]}×{images.shape[1]} px but the intrinsics "
                             f"describe {intrinsics.width}×{intrinsics.height} px")
        if scene_center is None or scene_radius is None:
            c, r = estimate_scene(poses)
            center = np.asarray(scene_center, dtype=float) if scene_center is not None else c
            radius = float(scene_radius) if scene_radius is not None else r
            log.info("scene centre/radius estimated from the reference cameras: %s, %.3f m", center, radius)
        else:
            center, radius = np.asarray(scene_center, dtype=float), float(scene_radius)
        if not radius > 0:
            raise ValueError(f"scene_radius must be positive [m], got {radius}")
        cfg = self.config
        small = resize_images(images, cfg.input_height, cfg.input_width)
        rgb = torch.from_numpy(small).permute(0, 3, 1, 2).contiguous().to(self.device)
        # image by image: a batched convolution's float rounding depends on the batch, and an
        # image's features must not depend on which images were encoded with it (a collection
        # grown one image at a time, or encoded at once on resume, must render the same)
        feats = torch.cat([self.model.sampling_map(rgb[i : i + 1]) for i in range(len(rgb))])
        hidden_t = None
        if hidden is not None:
            size = (intrinsics.height, intrinsics.width)
            masks = [np.zeros(size, bool) if m is None else np.asarray(m) for m in hidden]
            if len(masks) != len(poses) or any(m.shape != size for m in masks):
                raise ValueError(f"hidden pixels must be (N, H, W) = {(len(poses), *size)} bool, one mask per "
                                 f"reference image, got shapes {sorted({m.shape for m in masks})} for {len(masks)}")
            small_hidden = np.stack([cv2.resize(m.astype(np.float32), (cfg.input_width, cfg.input_height),
                                                interpolation=cv2.INTER_AREA) > 0 for m in masks])
            if small_hidden.any():  # else as without masks (every backend takes that)
                hidden_t = torch.from_numpy(small_hidden).to(self.device)
        k = intrinsics.scaled(cfg.input_width, cfg.input_height)
        w2c = invert_pose(normalise_poses(poses, center, radius))
        return EncodedReferences(
            features=feats, rgb=rgb,
            world_to_camera=torch.as_tensor(w2c, dtype=torch.float32, device=self.device),
            intrinsics=torch.tensor([[k.fx, k.fy, k.cx, k.cy]] * len(poses), dtype=torch.float32, device=self.device),
            camera_to_world=poses, source_intrinsics=intrinsics, scene_center=center, scene_radius=radius,
            table=feature_table(feats, rgb, hidden_t) if not self.backend.uses_references else None,
            hidden=hidden_t,
        )

    def encode_more(self, encoded: EncodedReferences, images: np.ndarray,
                    camera_to_world: np.ndarray, hidden: np.ndarray | None = None) -> EncodedReferences:
        """``encoded`` with ``images (n, H, W, 3)`` at ``camera_to_world (n, 4, 4)`` [m] (and
        their ``hidden`` pixels, :meth:`encode`) added (same camera and scene frame); only
        the new images are encoded."""
        more = self.encode(images, camera_to_world, encoded.source_intrinsics, encoded.scene_center,
                           encoded.scene_radius, hidden)
        return encoded.extended(more)

    def _prepare_targets(self, encoded: "EncodedReferences", target_poses, resolution, intrinsics,
                         reference_indices, max_references):
        """Checked target poses ``(M, 4, 4)``, the camera scaled to ``resolution`` (and its
        ``h``, ``w``), each target's references ``(M, K)`` with their mask, and the targets'
        poses in the normalised scene frame."""
        targets = np.asarray(target_poses, dtype=float)
        if targets.ndim == 2:
            targets = targets[None]
        if targets.ndim != 3 or targets.shape[1:] != (4, 4):
            raise ValueError(f"target poses must be (M, 4, 4) camera_to_world, got shape {targets.shape}")
        cam = as_intrinsics(intrinsics) if intrinsics is not None else encoded.source_intrinsics
        h, w = (cam.height, cam.width) if resolution is None else (int(resolution[0]), int(resolution[1]))
        if h < 1 or w < 1:
            raise ValueError(f"resolution must be positive (h, w), got {resolution}")
        cam = cam.scaled(w, h)
        idx, mask = self._reference_indices(encoded, targets, reference_indices, max_references)
        norm = normalise_poses(targets, encoded.scene_center, encoded.scene_radius)
        return targets, cam, h, w, idx, mask, norm

    def _reference_indices(self, encoded: EncodedReferences, target_poses: np.ndarray, reference_indices,
                           max_references: int | None) -> tuple[np.ndarray, np.ndarray]:
        M = len(target_poses)
        if reference_indices is None:
            k = len(encoded) if max_references is None else max(1, min(int(max_references), len(encoded)))
            idx = nearest_references(encoded.camera_to_world, target_poses, encoded.scene_center, k)
            return idx, np.ones(idx.shape, dtype=bool)
        rows = [list(np.atleast_1d(np.asarray(r, dtype=int))) for r in reference_indices]
        if len(rows) == 1 and M > 1:
            rows = rows * M
        if len(rows) != M:
            raise ValueError(f"reference_indices must give one list per target view ({M}), got {len(rows)}")
        K = max(len(r) for r in rows)
        if K == 0 or any(len(r) == 0 for r in rows):
            raise ValueError("every target view needs at least one reference index")
        idx = np.zeros((M, K), dtype=int)
        mask = np.zeros((M, K), dtype=bool)
        for i, r in enumerate(rows):
            bad = [j for j in r if not 0 <= j < len(encoded)]
            if bad:
                raise ValueError(f"reference index {bad[0]} out of range: {len(encoded)} references are encoded")
            idx[i, : len(r)] = r
            mask[i, : len(r)] = True
        return idx, mask

    def _gather(self, encoded: EncodedReferences, idx: np.ndarray, mask: np.ndarray) -> References:
        t = torch.as_tensor(idx, device=self.device).reshape(-1)
        V, K = idx.shape
        w2c = encoded.world_to_camera[t].reshape(V, K, 4, 4)
        return References(
            maps=encoded.features, rgb=encoded.rgb if self.config.use_reference_rgb else None,
            image_size=tuple(encoded.rgb.shape[-2:]), rotation=w2c[..., :3, :3].contiguous(), translation=w2c[..., :3, 3].contiguous(),
            intrinsics=encoded.intrinsics[t].reshape(V, K, 4), mask=torch.as_tensor(mask, device=self.device),
            index=t.reshape(V, K), hidden=encoded.hidden,
        )

    @torch.inference_mode()
    def render(self, encoded: EncodedReferences, target_poses: np.ndarray, resolution: tuple[int, int] | None = None,
               intrinsics: Intrinsics | None = None, reference_indices=None, max_references: int | None = 5,
               steps: int | None = None, samples: int = 100, seed: int = 0) -> RenderResult:
        """Colour, uncertainty and depth at ``target_poses (M, 4, 4)`` camera_to_world [m].

        Args:
            resolution: ``(h, w)`` of the output; the target camera is ``intrinsics``
                (default: the references') resampled to it.
            reference_indices: per target view, the references to use (a list of index
                lists, or one list for all); None picks the ``max_references`` nearest by
                view direction (all references when ``max_references`` is None).
            steps: LSTM steps (default: the model's).
            samples: logit-normal draws per channel for colour and uncertainty.
            seed: seeds those draws.

        The rays of every target view go through :meth:`_evaluate` in chunks of whole
        views when several fit in :meth:`_rays_per_chunk`, else of part of one view.
        """
        targets, cam, h, w, idx, mask, norm = self._prepare_targets(encoded, target_poses, resolution, intrinsics,
                                                                     reference_indices, max_references)
        M, K = idx.shape
        R = h * w
        gen = torch.Generator(device=self.device).manual_seed(int(seed))
        budget = max(1, int(self._rays_per_chunk(K)))
        views_per_chunk = max(1, budget // R)
        rays_per_chunk = R if views_per_chunk > 1 else budget
        rgb_out = np.zeros((M, R, 3), np.float32)
        unc_out = np.zeros((M, R), np.float32)
        depth_out = np.zeros((M, R), np.float32)
        all_o = np.zeros((M, R, 3), np.float32)
        all_d = np.zeros((M, R, 3), np.float32)
        for m in range(M):
            o, d = rays(norm[m], cam)
            all_o[m], all_d[m] = o.reshape(-1, 3), d.reshape(-1, 3)
        axis = norm[:, :3, 2]  # optical axes (M, 3)
        for v0 in range(0, M, views_per_chunk):
            v1 = min(M, v0 + views_per_chunk)
            refs = self._gather(encoded, idx[v0:v1], mask[v0:v1])
            for r0 in range(0, R, rays_per_chunk):
                r1 = min(R, r0 + rays_per_chunk)
                o = torch.from_numpy(all_o[v0:v1, r0:r1]).to(self.device)
                d = torch.from_numpy(all_d[v0:v1, r0:r1]).to(self.device)
                rgb, unc, t = self._evaluate(o, d, refs, encoded, steps=steps, samples=samples, generator=gen)
                rgb_out[v0:v1, r0:r1] = rgb.cpu().numpy()
                unc_out[v0:v1, r0:r1] = unc.cpu().numpy()
                cos = (all_d[v0:v1, r0:r1] * axis[v0:v1, None, :]).sum(-1)
                depth_out[v0:v1, r0:r1] = t.cpu().numpy() * cos * encoded.scene_radius
        return RenderResult(rgb_out.reshape(M, h, w, 3), unc_out.reshape(M, h, w), depth_out.reshape(M, h, w))

    def _rays_per_chunk(self, references: int) -> int:
        """Rays (of one or more views) evaluated together when each has ``references``
        references: ``chunk_rays`` rays × references. A subclass whose evaluation costs
        otherwise per ray overrides it."""
        return self.chunk_rays // max(1, references)

    def _evaluate(self, origins: torch.Tensor, directions: torch.Tensor, refs: References,
                  encoded: EncodedReferences, *, steps: int | None, samples: int,
                  generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One chunk of :meth:`render`: rays ``(V, R, 3)`` (normalised frame) of ``V`` views
        with their references ``refs`` → colour ``(V, R, 3)``, uncertainty ``(V, R)`` and
        the distance along each ray ``(V, R)`` (normalised units).

        This one marches (through the backend) and draws ``samples`` logit-normal colours
        per channel from ``generator``; the other uncertainty methods' renderers override it.
        """
        if self.backend.uses_references:
            mu, logvar, t = self.model(origins, directions, refs, steps=steps)
        else:
            inputs = MarchInputs(origins, directions, refs.rotation, refs.translation, refs.intrinsics, refs.mask,
                                 refs.index)
            mu, logvar, t = self.backend.march(inputs, encoded.feature_table(),
                                               self.config.steps if steps is None else int(steps))
        rgb, unc = sample_colour(mu, logvar, samples, generator)
        return rgb, unc, t

    def utility(self, encoded: EncodedReferences, target_poses: np.ndarray, reference_indices=None,
                max_references: int | None = 5, rays_per_view: int | None = 144,
                resolution: tuple[int, int] = (60, 60), steps: int | None = None, samples: int = 100,
                seed: int = 0, intrinsics: Intrinsics | None = None) -> np.ndarray:
        """Mean predicted uncertainty of each target view ``(M,)`` (the paper's Eq. 3).

        With ``rays_per_view`` set, the mean is taken over a regular, stratified grid of
        about that many rays (one ray at the centre of each block of the ``resolution``
        image); None renders every pixel of ``resolution``.
        """
        h, w = int(resolution[0]), int(resolution[1])
        if rays_per_view is not None:
            if rays_per_view < 1:
                raise ValueError(f"rays_per_view must be ≥ 1 (or None for every pixel), got {rays_per_view}")
            side = math.sqrt(rays_per_view * w / h)
            w_s = max(1, min(w, round(side)))
            h_s = max(1, min(h, round(rays_per_view / w_s)))
            h, w = h_s, w_s
        res = self.render(encoded, target_poses, (h, w), intrinsics=intrinsics, reference_indices=reference_indices,
                          max_references=max_references, steps=steps, samples=samples, seed=seed)
        return res.utility


class ReferenceCache:
    """Encodes a growing set of reference images once each.

    :meth:`encoded` is given all the images so far every time; the ones it has seen
    before (the same leading images and poses, compared by value) keep their features and
    only the new ones are encoded (:meth:`Renderer.encode_more`). Anything else (another
    camera or scene frame, a changed image) encodes everything again.

    Args:
        renderer: encodes the images.
    """

    def __init__(self, renderer: "Renderer"):
        self.renderer = renderer
        self._encoded: EncodedReferences | None = None
        self._images: list[np.ndarray] = []
        self._hidden: list[np.ndarray | None] = []
        self.encoded_images = 0
        """Images encoded so far (a new one or a re-encoded one counts each time)."""

    def __len__(self) -> int:
        return 0 if self._encoded is None else len(self._encoded)

    def encoded(self, images, camera_to_world: np.ndarray, intrinsics: Intrinsics, scene_center,
                scene_radius: float, hidden=None) -> EncodedReferences:
        """The references ``images (N, H, W, 3)`` (an array or a list of ``(H, W, 3)``) at
        ``camera_to_world (N, 4, 4)`` [m], encoded in the given scene frame, with their
        ``hidden`` pixels (``(N, H, W)`` bool or a list of ``(H, W)``; :meth:`Renderer.encode`)."""
        poses = np.asarray(camera_to_world, dtype=float)
        if scene_center is None or scene_radius is None:  # the frame of Renderer.encode, made explicit here
            c, r = estimate_scene(poses)
            scene_center = c if scene_center is None else scene_center
            scene_radius = r if scene_radius is None else scene_radius
        if hidden is not None and len(hidden) != len(poses):
            raise ValueError(f"need one hidden mask per reference image, got {len(hidden)} for {len(poses)} images")
        # None stands for a mask that hides nothing, given or not
        hidden = [None] * len(poses) if hidden is None else [
            None if m is None or not np.any(m) else np.array(m, bool) for m in hidden]
        n = self._known(images, poses, intrinsics, scene_center, scene_radius, hidden)
        if n == len(poses):
            return self._encoded
        new = np.stack([np.asarray(im) for im in images[n:]])
        new_hidden = hidden[n:]
        # a renderer without masks is asked for none when no new image has any
        masks = {"hidden": new_hidden} if any(m is not None for m in new_hidden) else {}
        if n == 0:
            enc = self.renderer.encode(new, poses, intrinsics, scene_center, scene_radius, **masks)
            self._images, self._hidden = [], []
        else:
            enc = self.renderer.encode_more(self._encoded, new, poses[n:], **masks)
        self._images += [np.array(im, copy=True) for im in new]
        self._hidden += new_hidden
        self.encoded_images += len(new)
        self._encoded = enc
        return enc

    def _known(self, images, poses, intrinsics, scene_center, scene_radius, hidden) -> int:
        """How many leading images are encoded already (0 when the cache does not apply)."""
        enc = self._encoded
        if enc is None or len(enc) > len(poses) or enc.source_intrinsics != as_intrinsics(intrinsics):
            return 0
        if not (np.array_equal(enc.scene_center, np.asarray(scene_center, dtype=float))
                and enc.scene_radius == float(scene_radius)):
            return 0
        n = len(enc)
        if not np.array_equal(enc.camera_to_world, poses[:n]):
            return 0
        if not all(np.array_equal(a, np.asarray(b)) for a, b in zip(self._images, images[:n])):
            return 0
        if not all((a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))
                   for a, b in zip(self._hidden, hidden[:n])):
            return 0
        return n


def render(reference_images: np.ndarray, reference_poses: np.ndarray, intrinsics: Intrinsics, target_poses: np.ndarray,
           resolution: tuple[int, int] | None = None, model: UncertaintyNetwork | None = None, *,
           scene_center: Sequence[float] | None = None, scene_radius: float | None = None,
           reference_indices=None, max_references: int | None = None, steps: int | None = None,
           samples: int = 100, seed: int = 0, device: str = "cpu", hidden: np.ndarray | None = None) -> RenderResult:
    """One call: encode ``reference_images (N, H, W, 3)`` at ``reference_poses (N, 4, 4)``
    and render ``target_poses (M, 4, 4)`` at ``resolution (h, w)`` (see :class:`Renderer`).
    By default every reference is used for every target."""
    renderer = Renderer(model, device=device)
    encoded = renderer.encode(reference_images, reference_poses, intrinsics, scene_center, scene_radius, hidden)
    return renderer.render(encoded, target_poses, resolution, reference_indices=reference_indices,
                           max_references=max_references, steps=steps, samples=samples, seed=seed)
