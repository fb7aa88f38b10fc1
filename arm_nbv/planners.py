"""Next-best-view strategies over reachable candidate views.

A planner preset (``planners/<name>.yaml``, :class:`PlannerConfig`) says which strategy
picks the next view and how the loop around it samples candidates. Every strategy is a
small class with one verb, ``select(candidates, collection, rng) -> Ranking``: it ranks
the candidates it is given, best first. Candidates are :class:`~arm_nbv.reach.ReachResult`
values that were already found reachable; a planner never sees an unreachable view.

Strategies (the paper's three, Sec. IV-C):

- ``uncertainty``: the candidate with the highest utility, the mean per-pixel
  uncertainty the renderer predicts there from the nearest collected images (paper
  Eq. 3). Scored by :func:`arm_nbv.scorer.rank_by_utility`, the same code the
  :class:`~arm_nbv.scorer.ReachableViewScorer` uses, so both rank identically.
- ``max-view-distance``: the candidate whose view direction (from the hemisphere
  centre) is farthest from the views already taken. Distance to the collection is the
  smallest angle to any collected view [rad]; ties are broken by the sum of angles.
- ``max-view-distance-paper``: the paper code's version of that baseline: the *mean*
  cosine distance ``1 - cos`` [-] to only those views taken within cosine distance
  ``0.6`` of the candidate; a candidate with none within ``0.6`` counts as the farthest.
  Its preset keeps the paper's minimum view change of 0.2 rad.
- ``random``: a uniformly random order.

Beyond the paper:

- ``uncertainty-coverage``: the network's utility fused with the angular gain of
  ``max-view-distance`` (:class:`FusionConfig`, :func:`fuse_scores`): their product, or
  the most uncertain among the candidates that gain nearly the most angle, optionally
  handing over to the angle alone once enough views are taken.
- ``uncertainty-probes``: expected error reduction over probe views. The network predicts
  the utility ``u_j`` at ``fusion.probes`` views spread evenly over the hemisphere's band
  (how badly each would render from the images taken); a candidate scores the utility-
  weighted angle it would take off the probes' nearest views,
  ``Σ_j u_j · max(0, θ_j − ∠(c, p_j)) / Σ_j u_j`` [rad] (:func:`probe_gains`).
- ``probe-coverage``: the same objective with every probe weighted alike: geometry alone,
  the control that tells what the network adds to ``uncertainty-probes``.
- ``uncertainty-reduction``: the uncertainty a candidate's image would remove at the
  probes, as the network predicts it from an image it renders there and takes as a
  reference (:func:`imagined_reductions`), for the best candidates by the probe-coverage
  score.

Each strategy class declares what it needs (``needs``: ``"renderer"`` for the network);
:func:`strategy_needs` tells the mission and the comparison which ones to load it for.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from .camera import Intrinsics
from .errors import ArmNbvError
from .presets import known_presets, load_preset
from .scorer import Ranking, UtilityRenderer, rank_by_utility
from .views import _poses, angular_distance, view_direction

log = logging.getLogger(__name__)

__all__ = [
    "PlannerConfig",
    "load_planner_config",
    "known_planners",
    "Collection",
    "Ranking",
    "RandomPlanner",
    "MaxViewDistancePlanner",
    "PaperMaxViewDistancePlanner",
    "UncertaintyPlanner",
    "make_planner",
    "STRATEGIES",
    "FusionConfig",
    "UncertaintyCoveragePlanner",
    "fuse_scores",
    "strategy_needs",
    "ProbeErrorReductionPlanner",
    "probe_directions",
    "probe_gains",
    "probe_weights",
    "ProbeCoveragePlanner",
    "planner_needs",
    "reachable_probe_poses",
    "ImaginedReductionPlanner",
    "imagined_reductions",
    "probe_reducibility",
    "per_second",
]

STRATEGIES = ("uncertainty", "max-view-distance", "max-view-distance-paper", "random", "uncertainty-coverage",
              "uncertainty-probes", "probe-coverage", "uncertainty-reduction")


@dataclass(frozen=True)
class FusionConfig:
    """How ``uncertainty-coverage`` weighs the network's utility ``u`` against the angular
    gain ``g`` of a candidate (its smallest angle to the views taken [rad])."""

    rule: Literal["product", "gate"] = "product"
    """``product``: score ``(u / max u) ** utility_exponent * (g / max g)``; ``gate``: the
    highest ``u`` among the candidates with ``g >= gate * max g``, then the rest by ``g``."""
    utility_exponent: float = 1.0
    """Weight of the utility in the product; 0 is farthest-point sampling, large values
    approach the ``uncertainty`` planner."""
    gate: float = 0.8
    """Share of the largest angular gain a candidate needs to be judged by its utility
    (``gate`` rule); 1 is farthest-point sampling, 0 the ``uncertainty`` planner."""
    handover_views: int | None = None
    """From this many views taken on, the angular gain alone decides (the network is not
    asked); null: never."""
    probes: int = 48
    """Probe views over the hemisphere's band whose utility ``uncertainty-probes`` weighs."""
    probe_weights: Literal["utility", "uniform", "reducibility"] = "utility"
    """``uncertainty-probes``: weigh each probe by the network's utility there; all alike
    (geometry alone, a control: the network is not run); or by ``reducibility``, how much
    the network's uncertainty there rises per radian when its nearest view is taken away
    (:func:`probe_reducibility`)."""
    reducibility_floor_deg: float = 3.0
    """``probe_weights: reducibility``: the smallest angle [deg] a probe's nearest view is
    taken to move when it is left out (the slope's denominator is at least this)."""
    probe_set: Literal["band", "reachable"] = "band"
    """Where the probes lie: ``band``, evenly over the hemisphere's elevation band
    (:func:`probe_directions`); ``reachable``, ``probes`` views drawn uniformly over the band
    among those the arm reaches from its home configuration (the distribution the
    comparison draws its test views from), drawn once per mission from its seed
    (:func:`reachable_probe_poses`)."""
    probe_exponent: float = 1.0
    """``uncertainty-probes``: weigh probe ``j`` by ``(u_j / max u) ** probe_exponent``; 1
    is proportional to the utility, larger values put the weight on the probes the network
    finds hardest (its utilities span a narrow range late in a mission while their order
    still follows the error), 0 weighs every probe alike, and negative values put it on the
    probes it finds easiest (a PSNR gain is a relative fall of the error, so the same fall
    of the uncertainty is worth ``1 / u_j`` as much at probe ``j``: -1)."""

    probe_neighbours: int = 1
    """The probe strategies: how many of a probe's nearest views taken its error is taken to
    depend on (the renderer conditions on ``max_references`` of them). A candidate scores
    the angle it takes off the weighted mean of the ``probe_neighbours`` smallest angles
    from each probe to the views taken (a missing view counts as π); 1 is the nearest view
    alone (:func:`probe_gains`)."""
    neighbour_decay: float = 1.0
    """Weight of a probe's ``i``-th nearest view in that mean, ``neighbour_decay ** (i - 1)``:
    1 weighs the ``probe_neighbours`` nearest alike, smaller values favour the nearest."""

    elevation_screen: int | None = None
    """The probe strategies: take the highest candidate (largest elevation about the
    hemisphere centre) among the ``elevation_screen`` best by the probe score and the
    ``elevation_screen`` best by ``max-view-distance``'s angle; the rest follow by the probe
    score. null ranks by the probe score alone."""

    elevation_weight: float | None = None
    """The probe strategies: rank by ``z(score) + elevation_weight · z(elevation)``, each
    standardised over the step's candidates (mean 0, standard deviation 1; the elevation
    about the hemisphere centre), the linear score that :file:`experiments/fit_gain_model.py`
    fits to the oracle's gains; null ranks by the probe score alone."""
    reduction_screen: int = 8
    """``uncertainty-reduction``: candidates whose image the network imagines, the best this
    many by the probe-coverage score (the rest follow them in that order)."""
    imagined_resolution: tuple[int, int] = (32, 32)
    """``uncertainty-reduction``: (height, width) [px] at which the network renders a
    candidate's image before it is encoded as a reference."""

    def __post_init__(self):
        if self.reduction_screen < 1:
            raise ValueError(f"fusion.reduction_screen must be at least 1, got {self.reduction_screen}")
        if min(self.imagined_resolution) < 1:
            raise ValueError(f"fusion.imagined_resolution must be positive, got {self.imagined_resolution}")
        if self.elevation_screen is not None and self.elevation_screen < 1:
            raise ValueError(f"fusion.elevation_screen must be at least 1 (or null), got {self.elevation_screen}")
        if self.probe_neighbours < 1:
            raise ValueError(f"fusion.probe_neighbours must be at least 1, got {self.probe_neighbours}")
        if not 0.0 < self.neighbour_decay <= 1.0:
            raise ValueError(f"fusion.neighbour_decay must be within (0, 1], got {self.neighbour_decay}")
        if not self.reducibility_floor_deg > 0:
            raise ValueError(f"fusion.reducibility_floor_deg must be > 0, got {self.reducibility_floor_deg}")
        if self.probes < 1:
            raise ValueError(f"fusion.probes must be at least 1, got {self.probes}")
        if not math.isfinite(self.probe_exponent):
            raise ValueError(f"fusion.probe_exponent must be a finite number, got {self.probe_exponent}")
        if not self.utility_exponent >= 0:
            raise ValueError(f"fusion.utility_exponent must be >= 0, got {self.utility_exponent}")
        if not 0.0 <= self.gate <= 1.0:
            raise ValueError(f"fusion.gate must be within [0, 1], got {self.gate}")
        if self.handover_views is not None and self.handover_views < 1:
            raise ValueError(f"fusion.handover_views must be at least 1 (or null), got {self.handover_views}")


@dataclass(frozen=True)
class PlannerConfig:
    """One NBV planner preset (``planners/<name>.yaml``); defaults are the paper's setting."""

    strategy: Literal["uncertainty", "max-view-distance", "max-view-distance-paper", "random", "uncertainty-coverage",
                      "uncertainty-probes", "probe-coverage", "uncertainty-reduction"]
    """How the next view is chosen among the reachable candidates."""
    name: str = ""
    """Name of the preset (the file stem; filled in by the loader)."""
    initial_views: int = 2
    """Views taken at random reachable poses on the whole hemisphere before planning."""
    budget: int = 20
    """Total number of images of a mission, the initial views included."""
    candidates: int = 50
    """Reachable candidates wanted per planning step (K)."""
    min_angle_deg: float = 0.0
    """Smallest view change of a candidate from the current view [deg]."""
    max_angle_deg: float = 60.0
    """Largest view change of a candidate from the current view [deg]."""
    max_references: int = 5
    """At most this many nearest collected images condition the renderer per candidate (N)."""
    resolution: tuple[int, int] = (60, 60)
    """(height, width) [px] at which candidate uncertainty is rendered (the paper's 60 × 60)."""
    rays_per_view: int | None = 144
    """Rays averaged per candidate for its utility (a stratified grid over ``resolution``);
    null renders every pixel."""
    steps: int | None = None
    """LSTM marching steps at inference; null keeps the model's (the paper's 16)."""
    prescreen_rays: int | None = 64
    """Rays per candidate of a coarse first pass; only the ``refine_top`` best are scored
    again with ``rays_per_view`` and the winner is chosen among them (what this costs in
    agreement with a full-resolution ranking: ``docs/renderer_speed.md``). null: one fine
    pass over every candidate."""
    refine_top: int = 10
    """Candidates re-scored with ``rays_per_view`` after the pre-screen."""
    max_samples: int = 250
    """Cap on candidates sampled per step while fewer than ``candidates`` are reachable."""
    motion_attempts: int = 5
    """Ranked candidates tried in turn when motion planning finds no path to the best one."""
    motion_cost_s: float | None = None
    """Rank the planned steps' candidates by score per second, ``score / (motion_cost_s + d)``,
    ``d`` the Ruckig duration [s] of the straight joint-space move from the arm's
    configuration to the candidate's, at rest at both ends (the time a move takes at the
    least; :func:`per_second`): ``motion_cost_s`` is the time a view costs besides the
    move (capture, settling). null ranks by the score alone."""
    max_arm_fraction: float | None = None
    """Drop the candidates where the arm would hide more than this share of the object's
    pixels (:class:`arm_nbv.arm_occlusion.ArmOcclusion`, by FK and projection, before
    scoring); when every candidate would, only the least hidden stays. null keeps all."""
    max_arm_image_fraction: float | None = None
    """The same for the share of the image the arm would cover, wherever it falls (0 asks
    for views without the arm); null keeps all."""
    utility_without_arm: bool = True
    """``uncertainty``: leave the rays the arm would cover (by FK and projection) out of
    each candidate's utility; false averages over every ray, the arm's too."""
    references_without_arm: bool = False
    """The network pools no point that projects onto the arm in an image taken (the
    simulator's segmentation of each capture): such a point counts as unseen by that image,
    as a point outside it does (:meth:`arm_nbv.nn.Renderer.encode`'s ``hidden``; the
    encoder's features beside the arm still see it). false takes every pixel for the
    scene, the arm's too."""
    save_uncertainty: bool = True
    """Render and save the uncertainty map of each chosen view (the ``uncertainty`` strategy
    has it anyway; the others pay one extra rendering per step)."""
    map_resolution: tuple[int, int] = (30, 30)
    """(height, width) [px] of the saved uncertainty map of each chosen view."""
    fusion: FusionConfig = field(default_factory=FusionConfig)
    """Utility and angular gain together (``uncertainty-coverage`` only)."""
    source: str = ""
    """File the preset was read from (filled in by the loader)."""

    def __post_init__(self):
        if self.initial_views < 1:
            raise ValueError(f"initial_views must be at least 1, got {self.initial_views}")
        if self.budget < self.initial_views:
            raise ValueError(f"budget ({self.budget}) must be at least initial_views ({self.initial_views})")
        if self.candidates < 1:
            raise ValueError(f"candidates must be at least 1, got {self.candidates}")
        if not 0.0 <= self.min_angle_deg < self.max_angle_deg <= 180.0:
            raise ValueError(f"need 0 <= min_angle_deg < max_angle_deg <= 180, got "
                             f"{self.min_angle_deg} and {self.max_angle_deg}")
        if self.max_references < 1:
            raise ValueError(f"max_references must be at least 1, got {self.max_references}")
        if min(self.resolution) < 1 or min(self.map_resolution) < 1:
            raise ValueError(f"resolutions must be positive, got {self.resolution} and {self.map_resolution}")
        if self.rays_per_view is not None and self.rays_per_view < 1:
            raise ValueError(f"rays_per_view must be at least 1 (or null for every pixel), got {self.rays_per_view}")
        if (self.prescreen_rays is not None and self.prescreen_rays < 1) or self.refine_top < 1:
            raise ValueError(f"prescreen_rays (or null) and refine_top must be at least 1, got {self.prescreen_rays} "
                             f"and {self.refine_top}")
        if self.motion_cost_s is not None and not self.motion_cost_s > 0:
            raise ValueError(f"motion_cost_s must be > 0 [s] (or null), got {self.motion_cost_s}")
        if self.max_samples < self.candidates:
            raise ValueError(f"max_samples ({self.max_samples}) must be at least candidates ({self.candidates})")
        if self.motion_attempts < 1:
            raise ValueError(f"motion_attempts must be at least 1, got {self.motion_attempts}")
        for key in ("max_arm_fraction", "max_arm_image_fraction"):
            value = getattr(self, key)
            if value is not None and not 0.0 <= value <= 1.0:
                raise ValueError(f"{key} must be in [0, 1] (or null), got {value}")


def known_planners() -> list[str]:
    """Names of the planner presets shipped in ``planners/`` (motion settings excluded)."""
    return known_presets("planner")


def load_planner_config(name_or_path: str | os.PathLike, **overrides) -> PlannerConfig:
    """Read a planner preset by name (``uncertainty``) or path; ``overrides`` replace keys
    (``budget=4``) and are checked like the file's own."""
    given = {k: v for k, v in overrides.items() if v is not None}
    return load_preset(PlannerConfig, "planner", name_or_path, given, name_key="name")


@dataclass
class Collection:
    """The images taken so far, with their poses: what conditions the next choice.

    Attributes:
        intrinsics: Camera of every image.
        images: ``(H, W, 3)`` float32 in [0, 1], one per view.
        camera_to_world: ``(4, 4)`` OpenCV poses, one per view.
        hidden: ``(H, W)`` bool per view, its pixels that do not show the scene (the arm),
            or None where that is not known.
        use_hidden: the renderer leaves each image's hidden pixels out
            (:meth:`arm_nbv.nn.Renderer.encode`); False reads every pixel.
    """

    intrinsics: Intrinsics
    images: list[np.ndarray] = field(default_factory=list)
    camera_to_world: list[np.ndarray] = field(default_factory=list)
    hidden: list[np.ndarray | None] = field(default_factory=list)
    use_hidden: bool = False
    _references: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def add(self, image: np.ndarray, camera_to_world: np.ndarray, hidden: np.ndarray | None = None) -> None:
        image = np.asarray(image, np.float32)
        if image.shape != (self.intrinsics.height, self.intrinsics.width, 3):
            raise ValueError(f"image of shape {image.shape} does not match the camera "
                             f"({self.intrinsics.height}, {self.intrinsics.width}, 3)")
        if hidden is not None:
            hidden = np.asarray(hidden, bool)
            if hidden.shape != image.shape[:2]:
                raise ValueError(f"hidden pixels of shape {hidden.shape} do not match the image {image.shape[:2]}")
        self.images.append(image)
        self.camera_to_world.append(np.asarray(camera_to_world, float).copy())
        self.hidden.append(None if hidden is None else hidden.copy())

    def __len__(self) -> int:
        return len(self.images)

    @property
    def image_array(self) -> np.ndarray:
        """``(N, H, W, 3)`` float32."""
        return np.stack(self.images).astype(np.float32)

    @property
    def pose_array(self) -> np.ndarray:
        """``(N, 4, 4)`` camera_to_world."""
        return np.stack(self.camera_to_world)

    def encoded(self, renderer: UtilityRenderer, scene_center, scene_radius: float):
        """The images encoded by ``renderer`` (:class:`arm_nbv.nn.EncodedReferences`) in the
        scene frame of ``scene_center`` [m] and ``scene_radius`` [m]: each image is encoded
        once, when it is first asked for, and its features stay with the collection."""
        from .nn import ReferenceCache  # torch: only for the renderer's encodings

        cache = self._references.get(id(renderer))
        if cache is None or cache.renderer is not renderer:
            cache = self._references[id(renderer)] = ReferenceCache(renderer)
        return cache.encoded(self.images, self.pose_array, self.intrinsics, np.asarray(scene_center, float),
                             float(scene_radius), self.hidden if self.use_hidden else None)


def _poses_of(candidates: Sequence) -> np.ndarray:
    return np.stack([np.asarray(c.camera_to_world, float) for c in candidates]) if len(candidates) else np.zeros((0, 4, 4))


def _order_desc(scores: np.ndarray) -> tuple[int, ...]:
    """Indices sorted by decreasing score (stable: earlier candidates win exact ties)."""
    return tuple(int(i) for i in np.lexsort((np.arange(len(scores)), -np.asarray(scores, float))))


class RandomPlanner:
    """A uniformly random order of the reachable candidates."""

    name = "random"
    needs: frozenset[str] = frozenset()

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        scores = rng.random(len(candidates))
        return Ranking(_order_desc(scores), scores, "random")


class MaxViewDistancePlanner:
    """The candidate farthest (in view angle about the hemisphere centre) from the views taken."""

    name = "max-view-distance"
    needs: frozenset[str] = frozenset()

    def __init__(self, hemisphere):
        self.hemisphere = hemisphere

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        scores, sums = self.view_distances(_poses_of(candidates), collection.pose_array)
        return Ranking(_order_max_then_sum(scores, sums), scores, "view_distance_rad")

    def view_distances(self, candidate_poses: np.ndarray, taken_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and summed angle [rad] from each candidate ``(M, 4, 4)`` to the taken views ``(N, 4, 4)``."""
        if len(candidate_poses) == 0:
            return np.zeros(0), np.zeros(0)
        if len(taken_poses) == 0:
            raise ValueError("max-view-distance needs at least one view taken")
        c = view_direction(np.asarray(candidate_poses, float), self.hemisphere)  # (M, 3)
        t = view_direction(np.asarray(taken_poses, float), self.hemisphere)  # (N, 3)
        angles = np.asarray(angular_distance(c[:, None, :], t[None, :, :])).reshape(len(c), len(t))  # (M, N) [rad]
        return angles.min(axis=1), angles.sum(axis=1)


class PaperMaxViewDistancePlanner:
    """The paper code's farthest-view baseline: the mean cosine distance to the near views.

    For a candidate direction ``c`` and the taken directions ``t_j`` (unit vectors from the
    hemisphere centre), the cosine distance is ``d_j = 1 - c·t_j`` in [0, 2]. Only the views
    with ``d_j < near_distance`` (0.6, about 66°) count, and the score is their mean; a
    candidate with none of them is the farthest of all and scores
    :attr:`FARTHEST` (2, above any mean of distances below 0.6). Exact ties go to the
    earlier candidate, as ``argmax`` does.
    """

    name = "max-view-distance-paper"
    needs: frozenset[str] = frozenset()
    FARTHEST = 2.0
    """Score [-] of a candidate with no taken view within ``near_distance``."""

    def __init__(self, hemisphere, near_distance: float = 0.6):
        self.hemisphere = hemisphere
        self.near_distance = float(near_distance)

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        scores = self.scores(_poses_of(candidates), collection.pose_array)
        return Ranking(_order_desc(scores), scores, "mean_cosine_distance")

    def scores(self, candidate_poses: np.ndarray, taken_poses: np.ndarray) -> np.ndarray:
        """``(M,)`` mean cosine distance [-] from each candidate ``(M, 4, 4)`` to the taken
        views ``(N, 4, 4)`` within ``near_distance``; :attr:`FARTHEST` where none is."""
        if len(candidate_poses) == 0:
            return np.zeros(0)
        if len(taken_poses) == 0:
            raise ValueError("max-view-distance-paper needs at least one view taken")
        c = view_direction(np.asarray(candidate_poses, float), self.hemisphere)  # (M, 3)
        t = view_direction(np.asarray(taken_poses, float), self.hemisphere)  # (N, 3)
        d = 1.0 - np.clip(c @ t.T, -1.0, 1.0)  # (M, N) cosine distance
        near = d < self.near_distance
        count = near.sum(axis=1)
        mean = np.where(near, d, 0.0).sum(axis=1) / np.maximum(count, 1)
        return np.where(count > 0, mean, self.FARTHEST)


def _order_max_then_sum(mins: np.ndarray, sums: np.ndarray) -> tuple[int, ...]:
    # lexsort: last key is primary
    return tuple(int(i) for i in np.lexsort((np.arange(len(mins)), -sums, -mins)))


class UncertaintyPlanner:
    """The candidate with the highest utility (mean predicted uncertainty), paper Eq. 3.

    Args:
        renderer: An :class:`arm_nbv.nn.Renderer` (the network, ready to score).
        hemisphere: The scene's :class:`~arm_nbv.views.Hemisphere`; its centre and radius
            normalise the network's frame.
        config: The planner preset (``max_references``, ``resolution``).
        occlusion: An :class:`arm_nbv.arm_occlusion.ArmOcclusion` of the arm; with
            ``config.utility_without_arm`` the rays it covers at a candidate are left out
            of the candidate's utility. None counts every ray.
    """

    name = "uncertainty"
    needs: frozenset[str] = frozenset({"renderer"})

    def __init__(self, renderer: UtilityRenderer, hemisphere, config: PlannerConfig, occlusion=None):
        self.renderer = renderer
        self.hemisphere = hemisphere
        self.config = config
        self.occlusion = occlusion if config.utility_without_arm else None

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator,
               return_maps: bool = False) -> Ranking:
        t0 = time.perf_counter()
        center, radius = np.asarray(self.hemisphere.center, float), float(self.hemisphere.radius)
        encoded = collection.encoded(self.renderer, center, radius)  # only the images new since the last step
        encode_s = time.perf_counter() - t0
        arm_masks = None
        if self.occlusion is not None and len(candidates):
            qs = np.stack([np.asarray(c.q, float) for c in candidates])
            poses = _poses_of(candidates)

            def arm_masks(positions, grid):
                return self.occlusion.arm_masks(qs[positions], poses[positions], grid)

        ranking = rank_by_utility(
            self.renderer, None, collection.pose_array, collection.intrinsics,
            _poses_of(candidates), scene_center=center, scene_radius=radius, max_references=self.config.max_references,
            resolution=self.config.resolution, rays_per_view=self.config.rays_per_view, steps=self.config.steps,
            return_maps=return_maps, prescreen_rays=self.config.prescreen_rays, refine_top=self.config.refine_top,
            encoded=encoded, arm_masks=arm_masks,
        )
        return replace(ranking, score_s=ranking.score_s + encode_s)


def fuse_scores(utility: np.ndarray, gain: np.ndarray, fusion: FusionConfig) -> np.ndarray:
    """Scores ``(M,)`` (higher is better) of candidates with ``utility (M,)`` (mean predicted
    uncertainty) and angular ``gain (M,)`` [rad], by ``fusion.rule``.

    ``product``: ``(u / max u) ** utility_exponent * (g / max g)`` in [0, 1].
    ``gate``: ``1 + u / max u`` for the candidates with ``g >= gate * max g`` (they all rank
    first, by utility), ``g / max g`` for the rest.
    """
    u = np.asarray(utility, float)
    g = np.asarray(gain, float)
    if u.shape != g.shape:
        raise ValueError(f"utility {u.shape} and gain {g.shape} must have the same shape")
    if len(u) == 0:
        return np.zeros(0)
    u_rel = u / u.max() if u.max() > 0 else np.ones_like(u)
    g_rel = g / g.max() if g.max() > 0 else np.ones_like(g)
    if fusion.rule == "product":
        return u_rel ** fusion.utility_exponent * g_rel
    eligible = g >= fusion.gate * g.max()
    return np.where(eligible, 1.0 + u_rel, g_rel)


class UncertaintyCoveragePlanner:
    """The network's utility fused with the angular gain (:func:`fuse_scores`).

    Every candidate's utility is the mean uncertainty over a stratified grid of
    ``rays_per_view`` rays of the ``resolution`` view, rendered from its ``max_references``
    nearest collected images; its gain is :meth:`MaxViewDistancePlanner.view_distances`'
    smallest angle. Once ``fusion.handover_views`` views are taken the gain alone ranks (as
    ``max-view-distance``, ties by the summed angle) and the network is not run.

    Args:
        renderer: An :class:`arm_nbv.nn.Renderer`.
        hemisphere: The scene's :class:`~arm_nbv.views.Hemisphere`.
        config: The planner preset (``fusion``, ``max_references``, ``resolution``,
            ``rays_per_view``, ``steps``).
    """

    name = "uncertainty-coverage"
    needs: frozenset[str] = frozenset({"renderer"})

    def __init__(self, renderer: UtilityRenderer, hemisphere, config: PlannerConfig):
        self.renderer = renderer
        self.hemisphere = hemisphere
        self.config = config
        self.distance = MaxViewDistancePlanner(hemisphere)

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        t0 = time.perf_counter()
        poses = _poses_of(candidates)
        gain, sums = self.distance.view_distances(poses, collection.pose_array)
        fusion = self.config.fusion
        if len(poses) == 0 or (fusion.handover_views is not None and len(collection) >= fusion.handover_views):
            return Ranking(_order_max_then_sum(gain, sums), gain, "view_distance_rad", None,
                           time.perf_counter() - t0)
        cfg = self.config
        encoded = collection.encoded(self.renderer, np.asarray(self.hemisphere.center, float),
                                     float(self.hemisphere.radius))  # only the images new since the last step
        utility = np.asarray(self.renderer.utility(encoded, poses, max_references=cfg.max_references,
                                                   rays_per_view=cfg.rays_per_view, resolution=tuple(cfg.resolution),
                                                   steps=cfg.steps), float)
        scores = fuse_scores(utility, gain, fusion)
        return Ranking(_order_desc(scores), scores, f"utility_{fusion.rule}_gain", None, time.perf_counter() - t0)


def probe_directions(hemisphere, count: int) -> np.ndarray:
    """``(count, 3)`` unit directions evenly spread (a Fibonacci lattice: uniform in area)
    over the hemisphere's elevation band."""
    z_lo = math.sin(math.radians(hemisphere.min_elevation_deg))
    z_hi = math.sin(math.radians(hemisphere.max_elevation_deg))
    i = np.arange(count) + 0.5
    z = z_lo + (z_hi - z_lo) * i / count
    phi = i * math.pi * (3.0 - math.sqrt(5.0))  # the golden angle [rad]
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def probe_gains(candidate_dirs: np.ndarray, taken_dirs: np.ndarray, probe_dirs: np.ndarray,
                probe_utility: np.ndarray, neighbours: int = 1, decay: float = 1.0) -> np.ndarray:
    """``(M,)`` expected error reduction [rad] of each candidate direction ``(M, 3)`` over the
    probes ``p_j (P, 3)`` with utility ``u_j (P,)``: ``Σ_j u_j · (S_j − S_j(c)) / Σ_j u_j``.

    ``S_j`` is the weighted mean ``Σ_i w_i θ_ji / Σ_i w_i``, ``w_i = decay ** (i - 1)``, of the
    ``neighbours`` smallest angles ``θ_j1 <= θ_j2 <= ...`` from probe ``j`` to the taken
    directions ``(N, 3)`` (π for each missing one when ``N < neighbours``); ``S_j(c)`` is the
    same with ``c`` taken as well. With ``neighbours = 1`` the gain is
    ``max(0, θ_j1 − ∠(c, p_j))``, the angle taken off the probe's nearest view."""
    c = np.asarray(candidate_dirs, float)
    p = np.asarray(probe_dirs, float)
    t = np.asarray(taken_dirs, float).reshape(-1, 3)
    u = np.clip(np.asarray(probe_utility, float), 0.0, None)
    k = int(neighbours)
    if k < 1:
        raise ValueError(f"neighbours must be at least 1, got {neighbours}")
    angles = np.asarray(angular_distance(p[:, None, :], t[None, :, :])).reshape(len(p), len(t))  # (P, N)
    angles = np.sort(np.concatenate([angles, np.full((len(p), max(k - len(t), 0)), math.pi)], axis=1), axis=1)[:, :k]
    to_probe = np.asarray(angular_distance(c[:, None, :], p[None, :, :])).reshape(len(c), len(p))  # (M, P)
    w = float(decay) ** np.arange(k)
    w = w / w.sum()
    with_c = np.concatenate([np.broadcast_to(angles, (len(c),) + angles.shape), to_probe[..., None]], axis=2)
    after = np.sort(with_c, axis=2)[..., :k] @ w  # (M, P): the same with the candidate taken
    gain = np.clip(angles @ w - after, 0.0, None)  # >= 0 but for rounding: a view taken brings none farther
    total = u.sum()
    weights = u / total if total > 0 else np.full(len(u), 1.0 / max(len(u), 1))
    return gain @ weights


def per_second(ranking: Ranking, durations: np.ndarray, cost_s: float) -> Ranking:
    """``ranking`` ordered by ``score / (cost_s + duration)``, ``durations (M,)`` [s] the
    time of the move to each candidate; exact ties (a score of 0 among them) keep
    ``ranking``'s order, and candidates without a score (NaN) follow in that order. The
    quotient is a rate for scores that are gains (>= 0); a negative score is raised by a
    longer move."""
    scores = np.asarray(ranking.scores, float)
    d = np.asarray(durations, float)
    if scores.shape != d.shape:
        raise ValueError(f"need one duration per candidate ({scores.shape[0]}), got {d.shape[0]}")
    rate = scores / (float(cost_s) + d)
    rate = np.where(np.isfinite(rate), rate, -np.inf)
    position = np.empty(len(scores), int)
    position[list(ranking.order)] = np.arange(len(scores))
    order = tuple(int(i) for i in np.lexsort((position, -rate)))
    return Ranking(order, rate, f"{ranking.score_name}_per_s", ranking.uncertainty, ranking.score_s)


def _standardised(values: np.ndarray) -> np.ndarray:
    """``values`` less their mean, over their standard deviation (0 where they are all alike)."""
    v = np.asarray(values, float)
    sd = v.std()
    return (v - v.mean()) / sd if sd > 1e-12 else np.zeros_like(v)


def probe_reducibility(renderer, encoded, probe_poses: np.ndarray, config: PlannerConfig,
                       utility: np.ndarray | None = None) -> np.ndarray:
    """``(P,)`` how much the network's uncertainty at each probe view ``(P, 4, 4)`` depends
    on how near its nearest view is: ``max(0, u_j⁻ − u_j) / max(θ_j2 − θ_j1, floor)``.

    ``u_j`` is the probe's utility from its ``max_references`` nearest images (``utility``
    when given: ``renderer.utility`` of the probes with those settings), ``u_j⁻`` the same
    with the nearest left out (the next one takes its place when there is one), both over
    the same rays; ``θ_j1 <= θ_j2`` are the angles from the probe to its two nearest views,
    the angle by which its nearest view moves away, at least
    ``fusion.reducibility_floor_deg``. The finite difference is a slope of the network's
    uncertainty in the nearest view's angle, read from the images taken alone: a probe
    whose error a nearer view would not remove weighs little, however uncertain it is.
    All zero with fewer than two images."""
    from .nn.render import nearest_references

    probe_poses = np.asarray(probe_poses, float).reshape(-1, 4, 4)
    K, N, P = config.max_references, len(encoded), len(probe_poses)
    if N < 2 or P == 0:
        return np.zeros(P)
    kwargs = dict(rays_per_view=config.rays_per_view, resolution=tuple(config.resolution), steps=config.steps)
    order = nearest_references(encoded.camera_to_world, probe_poses, encoded.scene_center, K + 1)  # (P, min(K+1, N))
    if utility is None:
        utility = renderer.utility(encoded, probe_poses, max_references=K, **kwargs)
    u = np.asarray(utility, float)
    u_minus = np.asarray(renderer.utility(encoded, probe_poses, reference_indices=order[:, 1 : K + 1].tolist(),
                                          **kwargs), float)
    angle = np.asarray(angular_distance(probe_poses[:, None, :3, 3] - encoded.scene_center,
                                        encoded.camera_to_world[None, :, :3, 3] - encoded.scene_center))  # (P, N)
    theta = np.take_along_axis(angle, order[:, :2], axis=1)
    moved = np.maximum(theta[:, 1] - theta[:, 0], math.radians(config.fusion.reducibility_floor_deg))
    return np.clip(u_minus - u, 0.0, None) / moved


def probe_weights(utility: np.ndarray, exponent: float) -> np.ndarray:
    """``(P,)`` probe weights ``(u / max u) ** exponent`` from the utilities ``u (P,)``
    (negative utilities count as 0, and as ``1e-6 · max u`` for a negative ``exponent``;
    all-zero utilities weigh every probe alike)."""
    u = np.clip(np.asarray(utility, float), 0.0, None)
    top = u.max() if len(u) else 0.0
    if top <= 0:
        return np.ones(len(u))
    share = u / top
    if exponent < 0:
        share = np.maximum(share, 1e-6)
    return share ** float(exponent)


class ProbeErrorReductionPlanner:
    """Expected error reduction over probe views (:func:`probe_gains`).

    The network renders the utility of ``fusion.probes`` probe views
    (:func:`probe_directions`, on the sphere of the hemisphere), each from its
    ``max_references`` nearest collected images, over ``rays_per_view`` rays of the
    ``resolution`` view; the candidates themselves are scored by geometry. Exact ties
    (no candidate brings any probe nearer) fall back to ``max-view-distance``'s order.
    A probe's utility counts every ray: a probe is a view on the sphere, not a pose the arm
    takes (it has no IK solution), so no arm is posed in it and ``utility_without_arm``
    does not apply.

    Args:
        renderer: An :class:`arm_nbv.nn.Renderer`.
        hemisphere: The scene's :class:`~arm_nbv.views.Hemisphere`.
        config: The planner preset.
    """

    name = "uncertainty-probes"
    needs: frozenset[str] = frozenset({"renderer"})

    uniform = False
    """Weigh every probe alike, whatever ``fusion.probe_weights`` says."""

    @classmethod
    def needs_for(cls, config: PlannerConfig) -> frozenset[str]:
        """:attr:`needs`, and ``"reachable_probes"`` when ``fusion.probe_set`` is ``reachable``."""
        return cls.needs | ({"reachable_probes"} if config.fusion.probe_set == "reachable" else frozenset())

    def __init__(self, renderer: UtilityRenderer, hemisphere, config: PlannerConfig,
                 probe_poses: np.ndarray | None = None):
        self.renderer = renderer
        self.hemisphere = hemisphere
        self.config = config
        self.distance = MaxViewDistancePlanner(hemisphere)
        if config.fusion.probe_set == "reachable":
            if probe_poses is None or len(probe_poses) == 0:
                raise ArmNbvError(f"the '{config.name or config.strategy}' planner (fusion.probe_set: reachable) needs "
                                  "reachable probe views (reachable_probe_poses)")
            self.probe_poses = np.asarray(probe_poses, float)
            self.probe_dirs = view_direction(self.probe_poses, hemisphere)
        else:
            self.probe_dirs = probe_directions(hemisphere, config.fusion.probes)
            self.probe_poses = _poses(hemisphere, self.probe_dirs)

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        t0 = time.perf_counter()
        poses = _poses_of(candidates)
        if len(poses) == 0:
            return Ranking((), np.zeros(0), "expected_error_reduction_rad", None, 0.0)
        cfg = self.config
        if self.uniform or cfg.fusion.probe_weights == "uniform":
            utility = np.ones(len(self.probe_dirs))
        else:
            encoded = collection.encoded(self.renderer, np.asarray(self.hemisphere.center, float),
                                         float(self.hemisphere.radius))  # only the images new since the last step
            utility = np.asarray(self.renderer.utility(encoded, self.probe_poses, max_references=cfg.max_references,
                                                       rays_per_view=cfg.rays_per_view,
                                                       resolution=tuple(cfg.resolution), steps=cfg.steps), float)
            if cfg.fusion.probe_weights == "reducibility":
                utility = probe_reducibility(self.renderer, encoded, self.probe_poses, cfg, utility)
            else:
                utility = probe_weights(utility, cfg.fusion.probe_exponent)
        directions = view_direction(poses, self.hemisphere)
        scores = probe_gains(directions, view_direction(collection.pose_array, self.hemisphere), self.probe_dirs,
                             utility, cfg.fusion.probe_neighbours, cfg.fusion.neighbour_decay)
        if cfg.fusion.elevation_weight is not None:
            scores = _standardised(scores) + cfg.fusion.elevation_weight * _standardised(directions[:, 2])
        order, by_distance = self._order(scores, poses, collection)
        screen = cfg.fusion.elevation_screen
        if screen is not None:
            screened = list(dict.fromkeys(order[:screen] + by_distance[:screen]))
            height = directions[screened, 2]
            first = [screened[j] for j in np.argsort(-height, kind="stable")]
            order = tuple(first + [i for i in order if i not in screened])
        return Ranking(order, scores, "expected_error_reduction_rad", None, time.perf_counter() - t0)

    def _order(self, scores: np.ndarray, poses: np.ndarray, collection: Collection) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The candidates by decreasing ``scores``, exact ties in ``max-view-distance``'s
        order; and that order."""
        gain, sums = self.distance.view_distances(poses, collection.pose_array)
        by_distance = _order_max_then_sum(gain, sums)
        fallback = np.argsort(by_distance)  # position of each candidate in that order
        return tuple(int(i) for i in np.lexsort((fallback, -scores))), by_distance


class ProbeCoveragePlanner(ProbeErrorReductionPlanner):
    """:class:`ProbeErrorReductionPlanner` with every probe weighted alike: the angle taken
    off the probes' nearest views, from geometry alone (no network)."""

    name = "probe-coverage"
    needs: frozenset[str] = frozenset()
    uniform = True

    def __init__(self, hemisphere, config: PlannerConfig, probe_poses: np.ndarray | None = None):
        super().__init__(None, hemisphere, config, probe_poses)


class ImaginedReductionPlanner(ProbeErrorReductionPlanner):
    """The uncertainty a candidate's image would remove at the probe views, as the network
    predicts it from an image it imagines there (:func:`imagined_reductions`).

    The ``fusion.reduction_screen`` first candidates of ``probe-coverage``'s ranking (this
    class's probe ranking with every probe alike) are scored; the rest follow them in that
    order."""

    name = "uncertainty-reduction"
    needs: frozenset[str] = frozenset({"renderer"})
    uniform = True  # the screen is geometry's: the network is asked only about the screened candidates

    def select(self, candidates: Sequence, collection: Collection, rng: np.random.Generator) -> Ranking:
        t0 = time.perf_counter()
        by_geometry = list(super().select(candidates, collection, rng).order)
        if not by_geometry:
            return Ranking((), np.zeros(0), "imagined_uncertainty_reduction", None, 0.0)
        poses = _poses_of(candidates)
        screened = by_geometry[: self.config.fusion.reduction_screen]
        encoded = collection.encoded(self.renderer, np.asarray(self.hemisphere.center, float),
                                     float(self.hemisphere.radius))
        reduction = imagined_reductions(self.renderer, encoded, poses[screened], self.probe_poses, self.config)
        scores = np.full(len(poses), np.nan)  # not imagined: no score
        scores[screened] = reduction
        first = [screened[j] for j in np.argsort(-reduction, kind="stable")]
        order = tuple(first + by_geometry[len(screened):])
        return Ranking(order, scores, "imagined_uncertainty_reduction", None, time.perf_counter() - t0)


def imagined_reductions(renderer, encoded, candidate_poses: np.ndarray, probe_poses: np.ndarray,
                        config: PlannerConfig, samples: int = 400) -> np.ndarray:
    """``(M,)`` the mean uncertainty the network predicts a view at each of
    ``candidate_poses (M, 4, 4)`` would remove from ``probe_poses (P, 4, 4)``.

    The network renders each candidate's colour (``fusion.imagined_resolution``, from its
    ``max_references`` nearest images) and takes that image as a reference at the
    candidate's pose. Each probe ``j`` whose ``max_references`` nearest views the candidate
    would enter is rendered again from its own nearest images and the imagined one; a
    candidate scores ``Σ_j (u_j − u_j(c)) / P`` over those probes (the others count 0), the
    utilities over ``rays_per_view`` rays of ``resolution`` with ``samples`` draws each.
    An imagined image can raise a probe's uncertainty, so a score can be below 0."""
    from .nn.render import nearest_references, resize_images

    candidate_poses = np.asarray(candidate_poses, float).reshape(-1, 4, 4)
    probe_poses = np.asarray(probe_poses, float).reshape(-1, 4, 4)
    M, P = len(candidate_poses), len(probe_poses)
    if M == 0:
        return np.zeros(0)
    K, N = config.max_references, len(encoded)
    kwargs = dict(rays_per_view=config.rays_per_view, resolution=tuple(config.resolution), steps=config.steps,
                  samples=samples)
    before = np.asarray(renderer.utility(encoded, probe_poses, max_references=K, **kwargs), float)
    cam = encoded.source_intrinsics
    h, w = config.fusion.imagined_resolution
    imagined = renderer.render(encoded, candidate_poses, (h, w), max_references=K, steps=config.steps).rgb
    grown = renderer.encode_more(encoded, resize_images(imagined, cam.height, cam.width), candidate_poses)
    own = nearest_references(encoded.camera_to_world, probe_poses, encoded.scene_center, K)  # (P, min(K, N))
    rows, targets, owner = [], [], []
    for m in range(M):
        pool = np.concatenate([encoded.camera_to_world, candidate_poses[m : m + 1]])
        entered = (nearest_references(pool, probe_poses, encoded.scene_center, K) == N).any(axis=1)
        for j in np.flatnonzero(entered):
            rows.append([int(i) for i in own[j]] + [N + m])
            targets.append(int(j))
            owner.append(m)
    reduction = np.zeros(M)
    if rows:
        after = np.asarray(renderer.utility(grown, probe_poses[targets], reference_indices=rows, **kwargs), float)
        np.add.at(reduction, np.asarray(owner), before[targets] - after)
    return reduction / P


_STRATEGY_CLASSES = {"random": RandomPlanner, "max-view-distance": MaxViewDistancePlanner,
                     "max-view-distance-paper": PaperMaxViewDistancePlanner, "uncertainty": UncertaintyPlanner,
                     "uncertainty-coverage": UncertaintyCoveragePlanner,
                     "uncertainty-probes": ProbeErrorReductionPlanner, "probe-coverage": ProbeCoveragePlanner,
                     "uncertainty-reduction": ImaginedReductionPlanner}


def strategy_needs(strategy: str) -> frozenset[str]:
    """What strategy ``strategy`` needs to be built: ``{"renderer"}`` for those that ask
    the network, empty for the geometric ones."""
    try:
        return _STRATEGY_CLASSES[strategy].needs
    except KeyError:
        raise ArmNbvError(f"unknown strategy '{strategy}'; known: {', '.join(STRATEGIES)}") from None


def planner_needs(config: PlannerConfig) -> frozenset[str]:
    """What the planner of preset ``config`` needs: its strategy's :func:`strategy_needs`,
    or what the strategy class says of the preset (``needs_for``: the probe strategies add
    ``"reachable_probes"`` for ``fusion.probe_set: reachable``, :func:`reachable_probe_poses`,
    given to :func:`make_planner`)."""
    strategy_needs(config.strategy)  # an unknown strategy is refused, listing the known ones
    cls = _STRATEGY_CLASSES[config.strategy]
    return cls.needs_for(config) if hasattr(cls, "needs_for") else cls.needs


PROBE_STREAM = 7_100_003
"""Second word of the seed sequence of a mission's reachable probe views."""


def reachable_probe_poses(robot, hemisphere, count: int, seed: int, obstacles=()) -> np.ndarray:
    """``(P, 4, 4)`` probe views (``P <= count``) for ``fusion.probe_set: reachable``:
    hemisphere views uniform in area over the band that ``robot`` reaches from its home
    configuration among ``obstacles``, seeded by the mission's ``seed`` (a stream of its own,
    apart from the comparison's test views)."""
    from .reach import sample_reachable  # Pinocchio: only for the planners that need it

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), PROBE_STREAM]))
    chosen, sampled = sample_reachable(robot, hemisphere, int(count), rng, tuple(obstacles))
    if not chosen:
        raise ArmNbvError(f"none of {sampled} hemisphere views is reachable: no probe views for fusion.probe_set: "
                          "reachable (use probe_set: band)")
    if len(chosen) < count:
        log.warning("only %d of %d reachable probe views found among %d drawn", len(chosen), count, sampled)
    return np.stack([np.asarray(v.camera_to_world, float) for v in chosen])


def make_planner(config: PlannerConfig, hemisphere, renderer: UtilityRenderer | None = None, occlusion=None,
                 probe_poses: np.ndarray | None = None):
    """The strategy object of ``config``; those whose ``needs`` hold ``"renderer"`` need one
    (``uncertainty`` also takes the arm's ``occlusion``, :class:`UncertaintyPlanner`), and
    those that need ``"reachable_probes"`` the ``probe_poses`` (:func:`reachable_probe_poses`)."""
    if "renderer" in strategy_needs(config.strategy) and renderer is None:
        raise ArmNbvError(f"the '{config.strategy}' planner needs the renderer (arm_nbv.nn.Renderer)")
    if config.strategy == "uncertainty-coverage":
        return UncertaintyCoveragePlanner(renderer, hemisphere, config)
    if config.strategy == "uncertainty-probes":
        return ProbeErrorReductionPlanner(renderer, hemisphere, config, probe_poses)
    if config.strategy == "probe-coverage":
        return ProbeCoveragePlanner(hemisphere, config, probe_poses)
    if config.strategy == "uncertainty-reduction":
        return ImaginedReductionPlanner(renderer, hemisphere, config, probe_poses)
    if config.strategy == "random":
        return RandomPlanner()
    if config.strategy == "max-view-distance":
        return MaxViewDistancePlanner(hemisphere)
    if config.strategy == "max-view-distance-paper":
        return PaperMaxViewDistancePlanner(hemisphere)
    if config.strategy == "uncertainty":
        if renderer is None:
            raise ArmNbvError("the 'uncertainty' planner needs the renderer (arm_nbv.nn.Renderer)")
        return UncertaintyPlanner(renderer, hemisphere, config, occlusion)
    raise ArmNbvError(f"unknown strategy '{config.strategy}'; known: {', '.join(STRATEGIES)}")
