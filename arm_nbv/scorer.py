"""``ReachableViewScorer``: NeU-NBV's view scoring for your own arm stack.

Given the images an arm has taken so far (with their camera poses), candidate camera
poses and the arm's current joint configuration, the scorer says, for every candidate,
whether the arm can reach it (Pinocchio IK with joint limits, coal self- and environment
collision checks: :func:`arm_nbv.reach.filter`) and, for the reachable ones, how uncertain
the shipped (or your) neural renderer is about that view: its *utility*, the mean
per-pixel uncertainty (paper Eq. 3), over the rays the arm itself does not cover at the
configuration that reaches it (by default; :class:`arm_nbv.arm_occlusion.ArmOcclusion`).
Candidates come back ranked, best first.

Plain numpy in, plain frozen dataclasses out; no simulator, no CLI::

    from arm_nbv import ReachableViewScorer
    from arm_nbv.camera import Intrinsics

    scorer = ReachableViewScorer("ur5", obstacles=(table,), scene_center=(0.45, 0, 0.1), scene_radius=0.4,
                                 intrinsics=Intrinsics.from_fov(200, 200, 50.0))
    result = scorer.score(images, camera_to_world_poses, candidate_poses, q_now)
    best = result.best                       # the most uncertain reachable view
    best.q, best.utility, best.camera_to_world

    scorer.add_image(image, camera_to_world)  # or one image at a time, each encoded once
    result = scorer.score_next(candidate_poses, q_now)

The mission's ``uncertainty`` planner ranks with :func:`rank_by_utility`, the function
this class uses, so both make the same choice on the same inputs.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .camera import Intrinsics
from .errors import ArmNbvError, InputError
from .validation import check_hidden, check_obstacles, check_scene, check_score_inputs

if TYPE_CHECKING:
    from .nn.config import ModelConfig
    from .nn.render import EncodedReferences, RenderResult

log = logging.getLogger(__name__)

__all__ = ["Ranking", "ReachableViewScorer", "ScoredView", "ScoreResult", "ScorerInputError", "UtilityRenderer",
           "rank_by_utility"]


ScorerInputError = InputError
"""An argument of :class:`ReachableViewScorer` is wrong (its ``argument`` names it); the
checks are :mod:`arm_nbv.validation`'s."""


@runtime_checkable
class UtilityRenderer(Protocol):
    """What the scorer, the planners and the mission need of a renderer:
    :class:`arm_nbv.nn.Renderer` is one, and so is the renderer of every uncertainty
    method (:func:`arm_nbv.nn.methods.load_method_renderer`).

    It encodes the images taken (once each: :class:`arm_nbv.nn.ReferenceCache` adds new
    ones with ``encode_more``), scores candidate views by their mean uncertainty
    (``utility``) and renders per-pixel uncertainty maps (``render``).
    """

    @property
    def config(self) -> ModelConfig:
        """The network's settings (recorded with a run)."""
        ...

    def encode(self, images: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
               scene_center: Sequence[float] | None = None, scene_radius: float | None = None,
               hidden: np.ndarray | None = None) -> EncodedReferences:
        """Reference ``images (N, H, W, 3)`` at ``camera_to_world (N, 4, 4)`` [m], encoded;
        ``hidden``, their arm pixels (``(N, H, W)`` bool, or one ``(H, W)`` mask or None per
        image; asked for only when some image has any: a renderer that takes none may leave
        the parameter out)."""
        ...

    def encode_more(self, encoded: EncodedReferences, images: np.ndarray,
                    camera_to_world: np.ndarray, hidden: np.ndarray | None = None) -> EncodedReferences:
        """``encoded`` with more images of the same camera and scene frame; only those are encoded."""
        ...

    def utility(self, encoded: EncodedReferences, target_poses: np.ndarray, reference_indices=None,
                max_references: int | None = 5, rays_per_view: int | None = 144,
                resolution: tuple[int, int] = (60, 60), steps: int | None = None, samples: int = 100,
                seed: int = 0, intrinsics: Intrinsics | None = None) -> np.ndarray:
        """Mean predicted uncertainty ``(M,)`` of each of ``target_poses (M, 4, 4)``."""
        ...

    def render(self, encoded: EncodedReferences, target_poses: np.ndarray, resolution: tuple[int, int] | None = None,
               intrinsics: Intrinsics | None = None, reference_indices=None, max_references: int | None = 5,
               steps: int | None = None, samples: int = 100, seed: int = 0) -> RenderResult:
        """Colour, per-pixel uncertainty ``(M, h, w)`` and depth at ``target_poses (M, 4, 4)``."""
        ...


@dataclass(frozen=True)
class Ranking:
    """A planner's verdict on the candidates it was given.

    Attributes:
        order: Positions in the candidate list, best first (every candidate once).
        scores: ``(M,)`` the strategy's score per candidate (higher is better), in the
            order the candidates were given.
        score_name: What ``scores`` are ("utility", "view_distance_rad", "random").
        uncertainty: ``(M, h, w)`` per-pixel uncertainty of each candidate when the
            strategy rendered it, else ``None``.
        score_s: Wall time the scoring took [s].
    """

    order: tuple[int, ...]
    scores: np.ndarray
    score_name: str
    uncertainty: np.ndarray | None = None
    score_s: float = 0.0

    @property
    def best(self) -> int:
        return self.order[0]

    def __len__(self) -> int:
        return len(self.order)


def rank_by_utility(renderer: UtilityRenderer, images: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                    candidate_poses: np.ndarray, *, scene_center: np.ndarray | None, scene_radius: float | None,
                    max_references: int = 5, resolution: tuple[int, int] = (60, 60), rays_per_view: int | None = 144,
                    steps: int | None = None, return_maps: bool = False, prescreen_rays: int | None = None,
                    refine_top: int = 10, arm_masks=None, encoded=None) -> Ranking:
    """Rank ``candidate_poses (M, 4, 4)`` by utility, highest first.

    The references ``images (N, H, W, 3)`` at ``camera_to_world (N, 4, 4)`` are encoded
    once; each candidate is rendered from its ``max_references`` nearest references (by
    view direction about ``scene_center``) and its utility is the mean predicted
    uncertainty over a stratified grid of ``rays_per_view`` rays of the ``resolution``
    image (every pixel when None). With ``return_maps`` the full ``(M, h, w)``
    uncertainty maps are rendered too. ``scene_center``/``scene_radius`` None: estimated
    from the reference cameras (:func:`arm_nbv.nn.estimate_scene`).

    With ``prescreen_rays``, every candidate is first scored with that many rays, and only
    the ``refine_top`` best of that coarse pass are scored again with ``rays_per_view``;
    those come first in the ranking (by their fine utility), the others follow by their
    coarse one. The winner is thus always chosen on the fine estimate.

    ``arm_masks(positions, (h, w))`` (None: no arm), given positions in
    ``candidate_poses`` and the size of the ray grid, returns ``(len(positions), h, w)``
    bool, the rays the arm would cover in each candidate's image
    (:meth:`arm_nbv.arm_occlusion.ArmOcclusion.arm_masks`): those rays are left out of the
    candidate's mean (a candidate the arm covers wholly scores 0).

    ``encoded``: the references already encoded (:class:`arm_nbv.nn.EncodedReferences` of
    ``images``, e.g. from a :class:`arm_nbv.nn.ReferenceCache`); ``images`` are then not
    encoded again.
    """
    t0 = time.perf_counter()
    M = len(candidate_poses)
    if M == 0:
        return Ranking((), np.zeros(0), "utility", None, 0.0)
    if encoded is None:
        encoded = renderer.encode(images, camera_to_world, intrinsics, scene_center=scene_center,
                                  scene_radius=scene_radius)

    def utilities(positions, rays):
        poses = candidate_poses[positions]
        if arm_masks is None:
            return np.asarray(renderer.utility(encoded, poses, max_references=max_references, rays_per_view=rays,
                                               resolution=tuple(resolution), steps=steps), dtype=float)
        grid = _ray_grid(rays, resolution)
        unc = renderer.render(encoded, poses, grid, max_references=max_references, steps=steps).uncertainty
        off_arm = ~np.asarray(arm_masks(positions, grid), bool)
        return np.array([float(u[k].mean()) if k.any() else 0.0 for u, k in zip(unc, off_arm)])

    refined = np.ones(M, dtype=bool)
    if prescreen_rays is not None and M > refine_top:
        utility = utilities(np.arange(M), prescreen_rays)
        top = np.lexsort((np.arange(M), -utility))[:refine_top]
        utility[top] = utilities(top, rays_per_view)
        refined[:] = False
        refined[top] = True
    else:
        utility = utilities(np.arange(M), rays_per_view)
    maps = None
    if return_maps:
        maps = renderer.render(encoded, candidate_poses, tuple(resolution), max_references=max_references,
                               steps=steps).uncertainty
    order = tuple(int(i) for i in np.lexsort((np.arange(M), -utility, ~refined)))  # refined first, then by utility
    return Ranking(order, utility, "utility", maps, time.perf_counter() - t0)


def _ray_grid(rays_per_view: int | None, resolution: tuple[int, int]) -> tuple[int, int]:
    """The ``(h, w)`` grid of about ``rays_per_view`` rays that
    :meth:`arm_nbv.nn.Renderer.utility` averages over a ``resolution`` view (all of it for None)."""
    h, w = int(resolution[0]), int(resolution[1])
    if rays_per_view is None:
        return h, w
    w_s = max(1, min(w, round(math.sqrt(rays_per_view * w / h))))
    return max(1, min(h, round(rays_per_view / w_s))), w_s


@dataclass(frozen=True)
class ScoredView:
    """One candidate's verdict.

    Attributes:
        index: Position of the candidate in the ``candidate_poses`` given.
        target: ``(4, 4)`` the candidate pose asked for (camera_to_world).
        reason: :class:`arm_nbv.reach.Reason`; ``REACHABLE`` or why not.
        q: ``(nq,)`` [rad] the joint configuration reaching it (reachable only;
            for the others the closest attempt the IK made, see ``reach.ReachResult``).
        roll: [rad] roll about the optical axis the reach filter chose.
        camera_to_world: ``(4, 4)`` the camera pose at ``q`` (the view actually taken).
        utility: Mean predicted uncertainty in [0, 0.25]; NaN when unreachable.
        rank: 0 for the best reachable view, 1 for the next...; -1 when unreachable.
        uncertainty: ``(h, w)`` per-pixel uncertainty when asked for, else ``None``.
    """

    index: int
    target: np.ndarray
    reason: object
    q: np.ndarray
    roll: float
    camera_to_world: np.ndarray
    utility: float
    rank: int
    uncertainty: np.ndarray | None = None

    @property
    def reachable(self) -> bool:
        return self.rank >= 0


@dataclass(frozen=True)
class ScoreResult:
    """Every candidate, ranked: reachable ones by decreasing utility, then the
    unreachable ones in the order given.

    Attributes:
        views: One :class:`ScoredView` per candidate.
        reach_s: Time of the reachability filter [s].
        score_s: Time of the rendering (encoding included) [s].
    """

    views: tuple[ScoredView, ...]
    reach_s: float = 0.0
    score_s: float = 0.0

    @property
    def ranking(self) -> tuple[int, ...]:
        """Candidate indices of the reachable views, best first."""
        return tuple(v.index for v in self.views if v.reachable)

    @property
    def n_reachable(self) -> int:
        return sum(v.reachable for v in self.views)

    @property
    def best(self) -> ScoredView:
        """The most uncertain reachable view.

        Raises:
            ArmNbvError: when no candidate is reachable (check ``n_reachable`` first).
        """
        if not self.views or not self.views[0].reachable:
            reasons = sorted({getattr(v.reason, "name", str(v.reason)) for v in self.views})
            raise ArmNbvError(f"none of the {len(self.views)} candidates is reachable (reasons: {', '.join(reasons)}); "
                              "sample candidates closer to the current view or check the obstacles")
        return self.views[0]

    def by_index(self, index: int) -> ScoredView:
        """The verdict on candidate ``index``."""
        for v in self.views:
            if v.index == index:
                return v
        raise IndexError(f"no candidate {index}; {len(self.views)} were scored")


class ReachableViewScorer:
    """Reachability + uncertainty scoring of candidate views for one arm.

    Args:
        robot: A robot preset name (``"ur5"``), a YAML path or an :class:`arm_nbv.robot.Robot`.
        model: A checkpoint path, an :class:`arm_nbv.nn.UncertaintyNetwork`, or None for
            the shipped model.
        obstacles: :class:`arm_nbv.geometry.Box` / ``Mesh`` values the arm must not touch.
        scene_center: Centre [m] of the observed object (what the views look at).
        scene_radius: Distance [m] of the cameras from it (the view hemisphere's radius):
            the network works in a frame normalised by it. Give both, or neither: then
            they are estimated from the images' camera poses at every call (the point
            nearest to all optical axes, the mean camera distance to it).
        intrinsics: The camera of the images (:class:`arm_nbv.camera.Intrinsics` or a 3×3
            ``K`` [px]), when every call uses the same one.
        max_references: At most this many nearest images condition each candidate.
        resolution: ``(h, w)`` [px] at which uncertainty is rendered.
        rays_per_view: Rays averaged per candidate for its utility (None: every pixel).
        steps: LSTM marching steps (None: the model's).
        prescreen_rays: Rays of a coarse first pass over every candidate; only the
            ``refine_top`` best are then scored with ``rays_per_view`` (None: no pre-screen).
        refine_top: Candidates re-scored finely after the pre-screen.
        utility_without_arm: Leave out of each reachable candidate's utility the rays its
            own arm would cover: the IK solution ``q`` that reaches the candidate poses the
            arm's collision geometry, projected into the candidate's image
            (:meth:`arm_nbv.arm_occlusion.ArmOcclusion.arm_masks`, near plane 0.02 m);
            those rays are left out of the candidate's mean (rendered with the grid, not
            counted), and a candidate the arm covers wholly scores 0. The mission's
            ``uncertainty`` planner does the same (its key of the same name, on by
            default). False averages over every ray. The ``uncertainty`` maps of
            ``return_uncertainty`` are whole, the arm's pixels too.
        reach_options: :class:`arm_nbv.reach.ReachOptions` (None: the defaults).
        device: torch device of the network.
        renderer: A :class:`UtilityRenderer` to score with, in place of one built from
            ``model`` (for example another uncertainty method's).
        backend: Runtime of the renderer's march (:mod:`arm_nbv.nn.backends`); None or
            ``"auto"``: the fastest installed one that agrees with ``"eager"``.
    """

    def __init__(self, robot, model=None, obstacles: Sequence = (), *, scene_center: Sequence[float] | None = None,
                 scene_radius: float | None = None, intrinsics=None, max_references: int = 5,
                 resolution: tuple[int, int] = (60, 60),
                 rays_per_view: int | None = 144, steps: int | None = None, prescreen_rays: int | None = 64,
                 refine_top: int = 10, utility_without_arm: bool = True, reach_options=None, device: str = "cpu",
                 renderer: UtilityRenderer | None = None, backend: str | None = None):
        from .robot import Robot  # pinocchio: for this class only; rank_by_utility needs no robot

        self.robot = robot if isinstance(robot, Robot) else Robot(str(robot))
        self.obstacles = check_obstacles(obstacles)
        if (scene_center is None) != (scene_radius is None):
            raise ScorerInputError("scene_center" if scene_center is None else "scene_radius",
                                   "give scene_center and scene_radius together (or neither, to estimate both)")
        if scene_center is not None:
            center = np.asarray(scene_center, dtype=float).reshape(-1)
            if center.shape != (3,) or not np.all(np.isfinite(center)):
                raise ScorerInputError("scene_center", f"expected 3 finite coordinates [m], got {scene_center!r}")
            if not (isinstance(scene_radius, (int, float, np.floating)) and np.isfinite(scene_radius)
                    and scene_radius > 0):
                raise ScorerInputError("scene_radius", f"expected a positive distance [m], got {scene_radius!r}")
            check_scene(self.robot, center, float(scene_radius))
            self.scene_center, self.scene_radius = center, float(scene_radius)
        else:
            self.scene_center, self.scene_radius = None, None
        self.intrinsics = intrinsics
        if max_references < 1:
            raise ScorerInputError("max_references", f"must be at least 1, got {max_references}")
        self.max_references = int(max_references)
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self.rays_per_view = rays_per_view
        self.steps = steps
        self.prescreen_rays = prescreen_rays
        self.refine_top = int(refine_top)
        self.utility_without_arm = bool(utility_without_arm)
        self._occlusions: dict = {}  # Intrinsics -> ArmOcclusion, built at the first call that needs it
        self.reach_options = reach_options
        if renderer is None:
            from .nn import Renderer, load_model  # torch: only without a renderer given

            if model is None or isinstance(model, (str, bytes)) or hasattr(model, "__fspath__"):
                model = load_model(model, device=device)
            renderer = Renderer(model, device=device, backend=backend)
        elif backend is not None:
            raise ScorerInputError("backend", "give a backend or a renderer, not both (the renderer has its own)")
        self.renderer = renderer
        from .nn import ReferenceCache  # torch

        self._references = ReferenceCache(renderer)
        self._added_images: list[np.ndarray] = []
        self._added_poses: list[np.ndarray] = []
        self._added_hidden: list[np.ndarray | None] = []
        self._added_intrinsics: Intrinsics | None = None

    @classmethod
    def for_scene(cls, robot, scene, model=None, **kwargs) -> "ReachableViewScorer":
        """A scorer for an :class:`arm_nbv.scene.Scene`: its obstacles and hemisphere."""
        h = scene.hemisphere
        return cls(robot, model, scene.obstacles, scene_center=h.center, scene_radius=h.radius, **kwargs)

    def score(self, images: np.ndarray, camera_to_world_poses: np.ndarray, candidate_poses: np.ndarray,
              q_now: np.ndarray, intrinsics: Intrinsics | np.ndarray | None = None, return_uncertainty: bool = False,
              rng: np.random.Generator | None = None, hidden: np.ndarray | None = None) -> ScoreResult:
        """Score ``candidate_poses (M, 4, 4)`` given the images taken so far.

        Args:
            images: ``(N, H, W, 3)`` float in [0, 1] or uint8, the images taken so far.
            camera_to_world_poses: ``(N, 4, 4)`` their camera poses (OpenCV axes) [m].
            candidate_poses: ``(M, 4, 4)`` candidate camera_to_world poses.
            q_now: ``(nq,)`` [rad] the arm's current configuration (IK seeds from it).
            intrinsics: :class:`arm_nbv.camera.Intrinsics` of ``images``, or their 3×3
                camera matrix ``K`` [px] (OpenCV convention, pixel centres at +0.5); the
                constructor's when None.
            return_uncertainty: Also render each reachable candidate's ``(h, w)`` map.
            rng: Seeds the IK's random restarts (default: seed 0, so a call repeats).
            hidden: ``(N, H, W)`` bool, the pixels of ``images`` that do not show the scene
                (your arm, from a segmentation or your own projection of it): the network
                pools no point that projects onto them (:meth:`arm_nbv.nn.Renderer.encode`).
                None takes every pixel for the scene.

        Images seen by an earlier call (the same leading images and poses) keep their
        features: a caller that passes its growing collection each time pays only for the
        new images' encoding.
        """
        images, poses, cands, q_now, intrinsics = self._check_inputs(images, camera_to_world_poses, candidate_poses,
                                                                     q_now, intrinsics)
        return self._score(images, poses, intrinsics, cands, q_now, return_uncertainty, rng,
                           check_hidden(hidden, images))

    def add_image(self, image: np.ndarray, camera_to_world: np.ndarray,
                  intrinsics: Intrinsics | np.ndarray | None = None, hidden: np.ndarray | None = None) -> None:
        """Add one image ``(H, W, 3)`` (float in [0, 1] or uint8) taken at ``camera_to_world
        (4, 4)`` [m] to the scorer's own collection, which :meth:`score_next` scores against.
        Its features are computed once, at the next :meth:`score_next`; every image must have
        the same camera (``intrinsics``, or the constructor's). ``hidden (H, W)`` bool marks
        its pixels that do not show the scene (the arm), onto which no pooled point projects."""
        image = np.asarray(image)
        if image.ndim != 3:
            raise ScorerInputError("image", f"expected one (H, W, 3) RGB image, got shape {image.shape}")
        pose = np.asarray(camera_to_world, dtype=float)
        if pose.shape != (4, 4):
            raise ScorerInputError("camera_to_world", f"expected one (4, 4) camera_to_world matrix, got shape "
                                   f"{pose.shape}")
        if intrinsics is None:
            intrinsics = self._added_intrinsics if self._added_intrinsics is not None else self.intrinsics
        dummy_q = np.zeros(self.robot.nq)
        images, poses, _, _, intrinsics = self._check_inputs(image[None], pose[None], pose[None], dummy_q, intrinsics)
        if self._added_images and (intrinsics != self._added_intrinsics
                                   or images.dtype != self._added_images[0].dtype):
            raise ScorerInputError("intrinsics", "every added image needs the camera and dtype of the first one "
                                   f"({self._added_intrinsics}); call clear_images() to start a new collection")
        mask = check_hidden(None if hidden is None else np.asarray(hidden)[None], images)
        self._added_images.append(images[0])
        self._added_poses.append(poses[0])
        self._added_hidden.append(None if mask is None else mask[0])
        self._added_intrinsics = intrinsics

    def clear_images(self) -> None:
        """Forget the images of :meth:`add_image` (and their features)."""
        self._added_images, self._added_poses, self._added_hidden, self._added_intrinsics = [], [], [], None

    @property
    def n_images(self) -> int:
        """Images added with :meth:`add_image`."""
        return len(self._added_images)

    def score_next(self, candidate_poses: np.ndarray, q_now: np.ndarray, return_uncertainty: bool = False,
                   rng: np.random.Generator | None = None) -> ScoreResult:
        """:meth:`score` against the images of :meth:`add_image`: the same result as
        ``score(images, poses, ...)`` with all of them, each image encoded only once."""
        if not self._added_images:
            raise ScorerInputError("images", "no image added yet: call add_image(image, camera_to_world) first")
        images, poses = np.stack(self._added_images), np.stack(self._added_poses)
        _, _, cands, q_now, intrinsics = self._check_inputs(images[:1], poses[:1], candidate_poses, q_now,
                                                            self._added_intrinsics)
        return self._score(images, poses, intrinsics, cands, q_now, return_uncertainty, rng, self._added_hidden)

    def _check_inputs(self, images, poses, cands, q_now, intrinsics):
        return check_score_inputs(self.robot, self.scene_center, images, poses, cands, q_now,
                                  self.intrinsics if intrinsics is None else intrinsics)

    def _score(self, images, poses, intrinsics, cands, q_now, return_uncertainty, rng, hidden=None) -> ScoreResult:
        from . import reach  # pinocchio, as Robot above

        rng = np.random.default_rng(0) if rng is None else rng
        t0 = time.perf_counter()
        verdicts = reach.filter(self.robot, cands, q_now, self.obstacles, self.reach_options, rng)
        reach_s = time.perf_counter() - t0
        reachable = [r for r in verdicts if r.reachable]
        t0 = time.perf_counter()
        encoded = self._references.encoded(images, poses, intrinsics, self.scene_center, self.scene_radius, hidden) \
            if reachable else None
        encode_s = time.perf_counter() - t0
        ranking = rank_by_utility(
            self.renderer, images, poses, intrinsics, np.stack([r.camera_to_world for r in reachable])
            if reachable else np.zeros((0, 4, 4)), scene_center=self.scene_center, scene_radius=self.scene_radius,
            max_references=self.max_references, resolution=self.resolution, rays_per_view=self.rays_per_view,
            steps=self.steps, return_maps=return_uncertainty, prescreen_rays=self.prescreen_rays,
            refine_top=self.refine_top, encoded=encoded,
            arm_masks=self._arm_masks(reachable, intrinsics) if self.utility_without_arm and reachable else None,
        )
        views = []
        for rank, k in enumerate(ranking.order):
            r = reachable[k]
            views.append(_scored(r, float(ranking.scores[k]), rank,
                                 None if ranking.uncertainty is None else ranking.uncertainty[k]))
        views += [_scored(r, float("nan"), -1, None) for r in verdicts if not r.reachable]
        return ScoreResult(tuple(views), reach_s, ranking.score_s + encode_s)

    def _arm_masks(self, reachable, intrinsics: Intrinsics):
        """``arm_masks(positions, grid)`` for :func:`rank_by_utility`: the rays the arm covers
        in each reachable candidate's image, posed by the IK solution that reaches it."""
        from .arm_occlusion import ArmOcclusion  # pinocchio, as Robot above

        occlusion = self._occlusions.get(intrinsics)
        if occlusion is None:
            occlusion = self._occlusions[intrinsics] = ArmOcclusion(self.robot, None, intrinsics)
        qs = np.stack([np.asarray(r.q, float) for r in reachable])
        poses = np.stack([np.asarray(r.camera_to_world, float) for r in reachable])

        def arm_masks(positions, grid):
            return occlusion.arm_masks(qs[positions], poses[positions], grid)

        return arm_masks


def _scored(r, utility: float, rank: int, uncertainty) -> ScoredView:
    return ScoredView(index=int(r.index), target=np.asarray(r.target, float), reason=r.reason,
                      q=np.asarray(r.q, float) if r.q is not None else np.zeros(0), roll=float(r.roll),
                      camera_to_world=np.asarray(r.camera_to_world, float), utility=utility, rank=rank,
                      uncertainty=uncertainty)
