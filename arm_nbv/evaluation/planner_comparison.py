"""``arm-nbv eval planners``: NBV planners compared by how well their images render the
object (the paper's simulator protocol, Sec. IV-C, Fig. 5/6), with the arm in the loop.

Per object, robot and seed:

1. **Test views** — ``test_views`` (100) views drawn uniformly from the *reachable* action
   space: hemisphere views (:func:`arm_nbv.views.sample_global`) that pass
   :func:`arm_nbv.reach.filter` from the robot's home configuration; each is captured once
   in PyBullet with the arm at its IK solution and no sensor noise (the ground truth). They
   depend only on (object, robot, seed, count), never on the planner, so every planner is
   judged on the same views; each result records a hash of them and the aggregation checks
   that the planners of a seed agree.
2. **Mission** — each planner runs a full ``arm-nbv run`` mission (:class:`arm_nbv.mission.Mission`:
   reach filter, OMPL, Ruckig, PyBullet execution, wrist-camera capture) with the same seed,
   hence the same initial views, for ``budget`` images.
3. **Rendering** — after every ``eval_every`` (2) measurements, every test view is rendered
   by the network (the shipped model or ``--model``) from at most ``max_references`` (5) of
   the images collected so far, the nearest by view direction, at ``resolution`` (default
   32 × 32 px: the CPU budget; the ground truth is area-downsampled to the same size);
   PSNR and SSIM (:mod:`arm_nbv.evaluation.metrics`, scikit-image) against the ground truth;
   beside them the **surface coverage** of the images collected so far
   (:mod:`arm_nbv.evaluation.coverage`: the area share of points sampled on the object's
   meshes that some image saw, from the simulator's depth), a judge that is not the network.
4. **Pairs** — every planner is compared with a reference planner (``--reference``,
   default ``max-view-distance``) on the same object × seed pairs, at every number of views
   (:mod:`arm_nbv.evaluation.paired`: mean difference, standard error, 95 % t interval,
   wins), and over the whole mission: the difference averaged over every evaluated number
   of views from 4 on.

Named protocols (``--protocol``, :data:`PROTOCOLS`) fix the objects, seeds, budget and
evaluation settings of a comparison: ``quick`` (a smoke test), ``standard`` (held-out
objects 900–949 plus ``car`` and ``indoor``, 40 pairs, budget 20) and ``paper`` (the
paper's scale, for a Ray cluster). Options given on the command line override them.

Missions run through :mod:`arm_nbv.sweep` (a local process pool, or Ray with ``--ray``);
each writes ``OUT/results/<id>.json`` as it finishes, and a rerun skips finished missions
(the id holds the planner preset's settings: an edited preset runs again).
Then ``OUT/measurements.csv`` (one row per mission, number of views and test view),
``OUT/table.md`` and ``OUT/plots/*.png`` (PSNR and SSIM against the number of views with
±1 standard-deviation bands, one figure per object and one over all objects) are written;
``OUT/missions.csv`` has one row per mission and number of views (mean PSNR and SSIM over
the test views, coverage). The last line printed is one JSON object with ``psnr_<planner>``,
``ssim_<planner>`` and ``cov_<planner>`` (``-`` written ``_``) at the final budget (the mean
over objects of the mean over seeds and test views) and, against the reference,
``dpsnr_<planner>``, ``dpsnr_se_<planner>``, ``dpsnr_lo_<planner>``, ``dpsnr_hi_<planner>``,
``dssim_<planner>``, ``dssim_lo_<planner>``, ``dcov_<planner>``, ``dcov_lo_<planner>`` at the
final budget and ``dpsnr_mean_<planner>``, ``dpsnr_mean_lo_<planner>``,
``dssim_mean_<planner>``, ``dssim_mean_lo_<planner>`` over the mission.

With ``--offline-field``, each mission also fits voxel fields to its images and scores
them on held-out simulator views (:mod:`arm_nbv.field.comparison`); ``table.md``,
``plots/offline_field.png`` and the JSON line then add each planner's difference to the
reference planner, paired by object and seed.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
import tempfile
import time
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ArmNbvError
from ..sweep import MissionSpec, load_results

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_PLANNERS", "DEFAULT_EXTRA_OBJECTS", "TestViews", "draw_test_views", "capture_test_views",
           "PlannerMission", "finite_mean",
           "evaluate_collection", "mission_specs", "planner_digest", "aggregate", "write_outputs", "held_out_objects",
           "Protocol", "PROTOCOLS", "DEFAULT_PROTOCOL", "DEFAULT_REFERENCE", "paired_against", "MISSION_FROM",
           "expand_objects", "reference_planner", "validate_names", "final_rows"]

DEFAULT_PLANNERS = ("uncertainty", "max-view-distance", "random")
DEFAULT_REFERENCE = "max-view-distance"
"""The planner every other is paired against: farthest-point sampling of view directions."""
MISSION_FROM = 4
"""The mission averages take every evaluated number of views from this one on (the 2
initial views are the same for every planner of a pair)."""
COVERAGE_STREAM = 7_100_002
"""Second word of the seed sequence of the surface samples of the coverage."""
COVERAGE_POINTS = 4000
"""Points sampled on the object's surface for its coverage (standard error of a share of
about 0.5: under 0.8 points of a percent)."""
DEFAULT_EXTRA_OBJECTS = ("car", "indoor")
HELD_OUT = "held-out"
"""Word of ``--objects`` that stands for the held-out (test-split) objects of the training data."""
TEST_VIEW_STREAM = 7_100_001
"""Second word of the seed sequence of the test views (keeps them apart from the mission's draws)."""


def held_out_objects() -> list[str]:
    """The held-out (test-split) objects of the training data, as ``random:NNN``."""
    from ..data import TEST_RANGE

    return [f"random:{i:03d}" for i in TEST_RANGE]


# ------------------------------------------------------------------------------ protocols
@dataclass(frozen=True)
class Protocol:
    """A named comparison: what is run and how it is judged (``--protocol``)."""

    name: str
    description: str
    """What the protocol is for and what it costs."""
    objects: tuple[str, ...]
    seeds: int
    budget: int
    test_views: int
    resolution: tuple[int, int]
    eval_every: int
    eval_from: int
    """First number of views evaluated (the initial 2, or later: they are the same for every planner)."""
    planners: tuple[str, ...]


def _held_out_range(start: int, stop: int) -> tuple[str, ...]:
    return tuple(f"random:{i:03d}" for i in range(start, stop))


PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    Protocol("quick", "a smoke test of the whole comparison: 2 objects, 1 seed, budget 6, 10 coarse test views "
             "(under 10 min on 2 cores)", ("random:900", "car"), 1, 6, 10, (16, 16), 2, 2,
             ("max-view-distance", "max-view-distance-paper", "uncertainty-probes")),
    Protocol("standard", "the report: held-out objects 900-937 plus car and indoor, 1 seed each (40 pairs), budget 20, "
             "20 test views at 24 x 24 px, every 4 views from 4; 5 planners, 200 missions",
             _held_out_range(900, 938) + DEFAULT_EXTRA_OBJECTS, 1, 20, 20, (24, 24), 4, 4,
             ("max-view-distance", "uncertainty-probes", "probe-coverage", "max-view-distance-paper", "uncertainty")),
    Protocol("paper", "the paper's scale (Sec. IV-C): held-out objects 900-949 plus car and indoor, 10 seeds, budget 20, "
             "100 test views every 2 views; for a Ray cluster", _held_out_range(900, 950) + DEFAULT_EXTRA_OBJECTS, 10,
             20, 100, (32, 32), 2, 2,
             ("max-view-distance", "uncertainty-probes", "probe-coverage", "max-view-distance-paper", "uncertainty",
              "uncertainty-coverage", "random")),
)}


def load_protocol(name: str) -> Protocol:
    """The protocol called ``name``; an unknown name lists the known ones."""
    from ..errors import UnknownNameError

    if name not in PROTOCOLS:
        raise UnknownNameError("protocol", name, PROTOCOLS)
    return PROTOCOLS[name]


# ------------------------------------------------------------------------------ test views
@dataclass(frozen=True, eq=False)
class TestViews:
    """The fixed test views of one (object, robot, seed)."""

    camera_to_world: np.ndarray
    """``(T, 4, 4)`` poses of the ground-truth images (simulator link state)."""
    rgb: np.ndarray
    """``(T, h, w, 3)`` float32 ground truth at the evaluation resolution."""
    q: np.ndarray
    """``(T, nq)`` configurations [rad] they were captured at."""
    sampled: int
    """Hemisphere views drawn to find the ``T`` reachable ones."""
    arm_mask: np.ndarray | None = None
    """``(T, h, w)`` bool, the pixels the arm reaches into (any of its full-resolution
    pixels), left out of PSNR and SSIM."""

    @property
    def digest(self) -> str:
        return hashlib.sha1(np.round(self.camera_to_world, 5).tobytes()).hexdigest()[:16]


def draw_test_views(robot, scene, seed: int, count: int, max_sampled: int | None = None,
                    stream: int = TEST_VIEW_STREAM) -> tuple[list, int]:
    """The reachable hemisphere views (:class:`arm_nbv.reach.ReachResult`, at most ``count``)
    that :func:`capture_test_views` captures for ``seed`` on the seed stream ``stream``, and
    how many views were drawn to find them; nothing is rendered."""
    from .. import reach

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(stream)]))
    return reach.sample_reachable(robot, scene.hemisphere, count, rng, tuple(scene.obstacles), max_sampled=max_sampled)


def capture_test_views(robot, scene, camera, seed: int, count: int, resolution: tuple[int, int],
                       max_sampled: int | None = None, stream: int = TEST_VIEW_STREAM) -> TestViews:
    """Draw ``count`` reachable hemisphere views (seeded by ``seed`` on the seed stream
    ``stream``; another stream gives other views of the same distribution; :func:`draw_test_views`)
    and capture them.

    Raises:
        ArmNbvError: fewer than ``count`` reachable views among ``max_sampled`` (default 40 ×
            ``count``) drawn.
    """
    from ..nn.render import resize_images
    from ..sim import World

    chosen, sampled = draw_test_views(robot, scene, seed, count, max_sampled, stream)
    if len(chosen) < count:
        raise ArmNbvError(f"only {len(chosen)} of {sampled} hemisphere views of '{scene.name}' are reachable by "
                          f"{robot.config.name}; ask for fewer test views (--test-views) or widen the hemisphere")
    h, w = resolution
    rgb, poses, qs, arm = [], [], [], []
    with World(robot, scene, camera=camera, noise_std=0.0, seed=int(seed)) as world:
        for v in chosen:
            world.set_configuration(v.q)
            cap = world.capture()
            rgb.append(resize_images(cap.rgb[None], h, w)[0])
            poses.append(cap.camera_to_world)
            qs.append(np.asarray(v.q, float))
            arm.append(resize_images(np.repeat(cap.arm_mask[None, ..., None], 3, -1).astype(np.float32), h, w)[0, ..., 0] > 0)
    return TestViews(np.stack(poses), np.stack(rgb).astype(np.float32), np.stack(qs), sampled, np.stack(arm))


def evaluation_points(budget: int, every: int, initial: int = 2, start: int | None = None) -> list[int]:
    """Numbers of collected images at which the test views are rendered: ``start``
    (default ``initial``), then every ``every`` more, and the full budget."""
    first = min(initial if start is None else max(int(start), 1), budget)
    points = list(range(first, budget + 1, every))
    if not points or points[-1] != budget:
        points.append(budget)
    return points


def evaluate_collection(renderer, images: np.ndarray, camera_to_world: np.ndarray, intrinsics, hemisphere,
                        test: TestViews, points: Sequence[int], max_references: int = 5,
                        seed: int = 0, hidden: np.ndarray | None = None) -> dict[str, list]:
    """PSNR and SSIM of every test view rendered from the first ``n`` collected images,
    for each ``n`` in ``points`` (the ``max_references`` nearest of them by direction);
    ``hidden``: per collected image its ``(H, W)`` bool pixels the renderer leaves out (the
    arm) or None (:meth:`arm_nbv.nn.Renderer.encode`).

    Returns ``{"n_views": [...], "psnr": [[T values] per n], "ssim": [...]}``.
    """
    from ..nn.render import nearest_references
    from .metrics import psnr_ssim_batch

    h, w = test.rgb.shape[1:3]
    encoded = renderer.encode(images, camera_to_world, intrinsics, scene_center=hemisphere.center,
                              scene_radius=hemisphere.radius, hidden=hidden)
    center = np.asarray(hemisphere.center, float)
    out = {"n_views": [], "psnr": [], "ssim": []}
    for n in points:
        idx = nearest_references(camera_to_world[:n], test.camera_to_world, center, max_references)
        res = renderer.render(encoded, test.camera_to_world, (h, w), reference_indices=[list(r) for r in idx],
                              seed=seed)
        p, s = psnr_ssim_batch(res.rgb, test.rgb, None if test.arm_mask is None else ~test.arm_mask)
        out["n_views"].append(int(n))
        out["psnr"].append([round(float(x), 4) for x in p])
        out["ssim"].append([round(float(x), 5) for x in s])
    return out


# ------------------------------------------------------------------------------ one mission
def _file_digest(path: str | os.PathLike) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


@dataclass(frozen=True)
class PlannerMission:
    """The sweep's mission function (picklable): run ``spec``'s mission and evaluate it.

    Attributes:
        runs_dir: Keep each mission's run directory as ``runs_dir/<id>``; None writes it to
            a temporary folder that is removed (what remote workers do).
    """

    runs_dir: str | None = None

    def __call__(self, spec: MissionSpec) -> dict:
        import torch

        from ..mission import Mission, MissionConfig
        from ..nn import Renderer, load_model
        from ..planners import load_planner_config
        from ..recorder import read_arm_pixels, read_depth
        from .coverage import coverage_curve, sample_scene_surface
        from ..robot import Robot
        from ..scene import load_scene

        s = spec.settings_dict
        t0 = time.perf_counter()
        robot = Robot(spec.robot)
        scene = load_scene(spec.object)
        camera = mission_camera(s)
        resolution = tuple(int(v) for v in s["resolution"])
        test = capture_test_views(robot, scene, camera, spec.seed, int(s["test_views"]), resolution)
        t_test = time.perf_counter() - t0

        overrides = {"budget": spec.budget, "save_uncertainty": False}
        if s.get("candidates"):
            overrides["candidates"] = int(s["candidates"])
        planner = load_planner_config(spec.planner, **overrides)
        cfg = MissionConfig(robot=spec.robot, object=spec.object, planner=planner, seed=spec.seed,
                            camera=s["camera"]["source"] if s.get("camera") else "camera",
                            model=s.get("model"), third_person=False, gif=False,
                            summary=False)
        tmp = None
        if self.runs_dir is None:
            tmp = tempfile.mkdtemp(prefix="arm-nbv-mission-")
            run_dir = Path(tmp)
        else:
            run_dir = Path(self.runs_dir) / spec.id
            if run_dir.exists():  # an unfinished earlier attempt of this very mission
                shutil.rmtree(run_dir)
        try:
            t1 = time.perf_counter()
            with Mission(cfg, run_dir) as mission:
                summary = mission.run()
                images = mission.collection.image_array
                poses = mission.collection.pose_array
                intrinsics = mission.intrinsics
                depths = [read_depth(mission.run_dir / st.depth) for st in mission.steps]
                arm = [read_arm_pixels(mission.run_dir / st.mask) if st.mask else None for st in mission.steps]
            t_mission = time.perf_counter() - t1
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)

        points = evaluation_points(spec.budget, int(s["eval_every"]), start=s.get("eval_from"))
        t2 = time.perf_counter()
        surface = sample_scene_surface(scene, COVERAGE_POINTS,
                                       np.random.default_rng(np.random.SeedSequence([spec.seed, COVERAGE_STREAM])))
        coverage = coverage_curve(surface, depths, list(poses), intrinsics, points)
        t_cov = time.perf_counter() - t2
        t2 = time.perf_counter()
        renderer = Renderer(load_model(s.get("model")), device="cpu")
        with torch.inference_mode():
            metrics = evaluate_collection(renderer, images, poses, intrinsics, scene.hemisphere, test, points,
                                          int(s["max_references"]), seed=spec.seed,
                                          hidden=arm if s.get("references_without_arm") else None)
        t_eval = time.perf_counter() - t2
        extra, t3 = {}, time.perf_counter()
        if s.get("offline_field"):
            from ..field.comparison import mission_field_metrics

            valid = None if any(a is None for a in arm) else ~np.stack(arm)
            extra["offline_field"] = mission_field_metrics(robot, scene, camera, spec.seed, images, poses, intrinsics,
                                                           iterations=s["offline_field"].get("iterations"),
                                                           seeds=s["offline_field"]["seeds"],
                                                           valid=valid)
            extra["offline_field_s"] = round(time.perf_counter() - t3, 2)
        plan_steps = [st.timings.plan_step_s for st in summary.steps if st.kind == "planned"]
        return {
            **metrics,
            **extra,
            "coverage": [round(c, 5) for c in coverage],
            "plan_step_median_s": round(float(np.median(plan_steps)), 3) if plan_steps else None,
            "test_views": len(test.camera_to_world),
            "test_views_sha": test.digest,
            "test_views_sampled": test.sampled,
            "resolution": list(resolution),
            "collected_camera_to_world": np.round(poses, 6).tolist(),
            "views_reached": summary.reached_fraction,
            "arm_motion_s": round(float(sum(st.motion.duration_s for st in summary.steps)), 3),
            "timings_s": {"test_views": round(t_test, 2), "mission": round(t_mission, 2), "coverage": round(t_cov, 2),
                          "render": round(t_eval, 2), "total": round(time.perf_counter() - t0, 2)},
        }


def mission_specs(objects: Sequence[str], robots: Sequence[str], planners: Sequence[str], seeds: Sequence[int],
                  budget: int, test_views: int = 100, resolution: tuple[int, int] = (32, 32), eval_every: int = 2,
                  max_references: int = 5, model: str | None = None, candidates: int | None = None,
                  offline_field: bool = False, eval_from: int | None = None,
                  field_iterations: int | None = None, field_seeds: int | None = None,
                  references_without_arm: bool = False, camera: str | None = None) -> list[MissionSpec]:
    """Every (object, robot, planner, seed) of a comparison; the evaluation settings, the
    model (by content), the planner preset (by its resolved settings,
    :func:`planner_digest`) and a camera other than the shipped one (by its values) are part
    of each mission's id, so an edited preset is run again."""
    from ..nn import DEFAULT_CHECKPOINT

    model_path = Path(model) if model else DEFAULT_CHECKPOINT
    if not model_path.is_file():
        raise ArmNbvError(f"{model_path}: no such model checkpoint; pass --model PATH (made by `arm-nbv train`)")
    settings = {"test_views": int(test_views), "resolution": [int(resolution[0]), int(resolution[1])],
                "eval_every": int(eval_every), "max_references": int(max_references),
                "model": str(model_path.resolve()) if model else None, "model_sha": _file_digest(model_path)}
    if candidates:
        settings["candidates"] = int(candidates)
    if offline_field:
        from ..field.comparison import FIELD_RESOLUTION, FIELD_SEEDS, FIELD_TEST_VIEWS, field_settings_digest

        fit_seeds = list(FIELD_SEEDS) if field_seeds is None else list(range(int(field_seeds)))
        if not fit_seeds:
            raise ArmNbvError(f"--field-seeds must be at least 1, got {field_seeds}")
        settings["offline_field"] = {"seeds": fit_seeds, "test_views": FIELD_TEST_VIEWS,
                                     "resolution": list(FIELD_RESOLUTION), "fit": field_settings_digest()}
        if field_iterations is not None:
            if int(field_iterations) < 1:
                raise ArmNbvError(f"--field-iterations must be at least 1, got {field_iterations}")
            settings["offline_field"]["iterations"] = int(field_iterations)
    if eval_from is not None and int(eval_from) != 2:
        settings["eval_from"] = int(eval_from)
    if references_without_arm:
        settings["references_without_arm"] = True
    if camera is not None:
        settings["camera"] = camera_settings(camera)
    presets = {p: planner_digest(p) for p in planners}
    return [MissionSpec(o, r, p, int(seed), int(budget), {**settings, "planner_sha": presets[p]})
            for o in objects for r in robots for p in planners for seed in seeds]


def camera_settings(camera: str) -> dict:
    """A mission's record of its wrist camera (a preset name or YAML path): the file, made
    absolute, and every value it resolves to."""
    from ..scene import load_camera_config

    return _camera_record(load_camera_config(camera))


def _camera_record(camera) -> dict:
    import dataclasses

    return {**dataclasses.asdict(camera), "source": str(Path(camera.source).resolve())}


def mission_camera(settings: Mapping):
    """The wrist camera of a mission's settings: the shipped one, or the recorded file, which
    must still hold the values the mission's id was made from."""
    from ..scene import load_camera_config

    recorded = settings.get("camera")
    if recorded is None:
        return load_camera_config()
    camera = load_camera_config(recorded["source"])
    if _camera_record(camera) != dict(recorded):
        raise ArmNbvError(f"{recorded['source']}: the camera file changed after its missions were listed; "
                          "run the comparison again to list them with its new values")
    return camera


def planner_digest(planner: str) -> str:
    """Digest of what planner preset ``planner`` (a name or a YAML path) resolves to: every
    setting, not its name, file or comments."""
    import dataclasses

    from ..planners import load_planner_config

    config = dataclasses.asdict(load_planner_config(planner))
    config.pop("name", None)
    config.pop("source", None)
    return hashlib.sha1(json.dumps(config, sort_keys=True, default=list).encode()).hexdigest()[:12]


# ------------------------------------------------------------------------------ aggregation
@dataclass(frozen=True)
class Comparison:
    """The aggregated results of a sweep."""

    rows: list[dict]
    """One per (mission, number of views, test view)."""
    groups: list[str]
    """Object labels (``object`` or ``object @ robot`` with several robots), in sweep order."""
    planners: list[str]
    points: list[int]
    """Numbers of views evaluated (those every mission of the sweep has)."""
    stats: dict
    """``stats[group][planner][n] = (mean PSNR, std, mean SSIM, std, measurements, missions)``;
    group ``"all objects"`` pools every object."""
    failures: list[dict]
    """``{"id", "object", "robot", "planner", "seed", "error"}`` of failed or missing missions."""
    budget: int
    per_mission: dict = field(default_factory=dict)
    """``per_mission[(object, robot, seed)][planner][n] = (mean PSNR, mean SSIM, coverage)``
    over the test views of that mission (coverage NaN where the result has none)."""
    plan_step_s: dict = field(default_factory=dict)
    """``plan_step_s[planner]``: median planning step [s] of each of its missions."""


ALL = "all objects"


def _label(obj: str, robot: str, several_robots: bool) -> str:
    return f"{obj} @ {robot}" if several_robots else obj


def aggregate(specs: Sequence[MissionSpec], results_dir: str | os.PathLike) -> Comparison:
    """Read the result files of ``specs`` and compute the statistics."""
    records = {r["id"]: r for r in load_results(results_dir, specs)}
    several_robots = len({s.robot for s in specs}) > 1
    groups = list(dict.fromkeys(_label(s.object, s.robot, several_robots) for s in specs))
    planners = list(dict.fromkeys(s.planner for s in specs))
    rows, failures = [], []
    digests: dict[tuple, set] = defaultdict(set)
    per_mission: dict = defaultdict(dict)
    plan_step_s: dict = defaultdict(list)
    for spec in specs:
        rec = records.get(spec.id)
        base = {"object": spec.object, "robot": spec.robot, "planner": spec.planner, "seed": spec.seed}
        if rec is None or rec.get("status") != "ok":
            failures.append({"id": spec.id, **base, "error": "not run" if rec is None else rec.get("error", "")})
            continue
        res = rec["result"]
        digests[(spec.object, spec.robot, spec.seed)].add(res["test_views_sha"])
        coverage = res.get("coverage") or [float("nan")] * len(res["n_views"])
        curve = {}
        for n, ps, ss, cov in zip(res["n_views"], res["psnr"], res["ssim"], coverage):
            for t, (p, s) in enumerate(zip(ps, ss)):
                rows.append({**base, "n_views": int(n), "test_view": t, "psnr": float(p), "ssim": float(s)})
            curve[int(n)] = (finite_mean(ps), finite_mean(ss), float("nan") if cov is None else float(cov))
        per_mission[(spec.object, spec.robot, spec.seed)][spec.planner] = curve
        if res.get("plan_step_median_s") is not None:
            plan_step_s[spec.planner].append(float(res["plan_step_median_s"]))
    for key, d in digests.items():
        if len(d) > 1:
            raise ArmNbvError(f"the planners of {key} were evaluated on different test views {sorted(d)}: results from "
                              f"different versions are mixed in {results_dir}; remove them and rerun")
    budget = max((s.budget for s in specs), default=0)
    per_mission_points = defaultdict(set)
    for r in rows:
        per_mission_points[(r["object"], r["robot"], r["planner"], r["seed"])].add(r["n_views"])
    points = sorted(set.intersection(*per_mission_points.values())) if per_mission_points else []
    buckets: dict[tuple, list] = defaultdict(list)
    missions: dict[tuple, set] = defaultdict(set)
    for r in rows:
        g = _label(r["object"], r["robot"], several_robots)
        for group in (g, ALL):
            buckets[(group, r["planner"], r["n_views"])].append((r["psnr"], r["ssim"]))
            missions[(group, r["planner"], r["n_views"])].add((r["object"], r["robot"], r["seed"]))
    stats: dict = {}
    for group in groups + [ALL]:
        stats[group] = {}
        for planner in planners:
            stats[group][planner] = {}
            for n in points:
                vals = np.array(buckets.get((group, planner, n), []), float).reshape(-1, 2)
                if len(vals) == 0:
                    continue
                psnr, ssim = (vals[np.isfinite(vals[:, j]), j] for j in (0, 1))
                stats[group][planner][n] = (finite_mean(psnr), float(np.std(psnr)) if len(psnr) else float("nan"),
                                            finite_mean(ssim), float(np.std(ssim)) if len(ssim) else float("nan"),
                                            len(vals), len(missions[(group, planner, n)]))
    return Comparison(rows, groups, planners, points, stats, failures, budget, dict(per_mission), dict(plan_step_s))


def finite_mean(values) -> float:
    """The mean of the finite ``values``: a test view the arm fills has no PSNR, and one whose
    free pixels hold no whole 7×7 window no SSIM (:func:`arm_nbv.evaluation.metrics.ssim`);
    NaN when none is finite."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def final_figures(comp: Comparison) -> dict[str, float]:
    """``psnr_<planner>``, ``ssim_<planner>`` at the final evaluated budget: mean over
    objects of each object's mean over seeds and test views."""
    out: dict[str, float] = {}
    if not comp.points:
        return out
    n = comp.points[-1]
    for planner in comp.planners:
        per_obj = [comp.stats[g][planner][n] for g in comp.groups if n in comp.stats[g].get(planner, {})]
        key = planner_key(planner)
        out[f"psnr_{key}"] = float(np.mean([s[0] for s in per_obj])) if per_obj else float("nan")
        out[f"ssim_{key}"] = float(np.mean([s[2] for s in per_obj])) if per_obj else float("nan")
        covs = [c[planner][n][2] for c in comp.per_mission.values() if planner in c and n in c[planner]]
        out[f"cov_{key}"] = float(np.mean(covs)) if covs else float("nan")
        steps = comp.plan_step_s.get(planner)
        if steps:
            out[f"plan_step_s_{key}"] = float(np.median(steps))
    out["views"] = int(n)
    return out


METRICS = ("psnr", "ssim", "cov")
"""The paired metrics, in the order of a ``per_mission`` tuple."""


def paired_against(comp: Comparison, reference: str, mission_from: int = MISSION_FROM) -> dict:
    """Every planner's paired difference against ``reference``.

    Pairs are the (object, robot, seed) with a finished mission of both. Returns
    ``{planner: {metric: {n: PairedDifference, ..., "mission": PairedDifference}}}`` for
    metric in :data:`METRICS`; ``"mission"`` pairs each pair's difference averaged over
    the evaluated numbers of views ``>= mission_from``.
    """
    from .paired import paired_difference

    out: dict = {}
    mission_points = [n for n in comp.points if n >= mission_from]
    for planner in comp.planners:
        if planner == reference:
            continue
        pairs = [c for c in comp.per_mission.values() if planner in c and reference in c]
        out[planner] = {}
        for m, metric in enumerate(METRICS):
            table = {}
            for n in comp.points:
                a = [c[planner][n][m] if n in c[planner] else float("nan") for c in pairs]
                b = [c[reference][n][m] if n in c[reference] else float("nan") for c in pairs]
                table[n] = paired_difference(a, b)
            if mission_points:
                a = [np.mean([c[planner][n][m] for n in mission_points]) for c in pairs]
                b = [np.mean([c[reference][n][m] for n in mission_points]) for c in pairs]
                table["mission"] = paired_difference(a, b)
            out[planner][metric] = table
    return out


def paired_figures(paired: dict, final: int, mission_from: int = MISSION_FROM) -> dict[str, float]:
    """The last JSON line's paired keys (``dpsnr_<planner>``...; see the module docstring);
    ``dpsnr_min_hi_<planner>`` is the lowest upper end of the PSNR interval over the
    numbers of views from ``mission_from``."""
    out: dict[str, float] = {}
    for planner, table in paired.items():
        key = planner_key(planner)
        for metric in METRICS:
            d = table[metric].get(final)
            if d is not None:
                out[f"d{metric}_{key}"] = d.mean
                out[f"d{metric}_lo_{key}"] = d.lo
                if metric == "psnr":
                    out[f"dpsnr_se_{key}"] = d.se
                    out[f"dpsnr_hi_{key}"] = d.hi
                    out[f"dpsnr_wins_{key}"] = d.wins
                    out[f"pairs_{key}"] = d.pairs
            mission = table[metric].get("mission")
            if mission is not None and metric != "cov":
                out[f"d{metric}_mean_{key}"] = mission.mean
                out[f"d{metric}_mean_lo_{key}"] = mission.lo
                if metric == "psnr":
                    out[f"dpsnr_mean_se_{key}"] = mission.se
        psnr = table["psnr"]
        highs = [d.hi for n, d in psnr.items() if n != "mission" and n >= mission_from and d.pairs > 1]
        if highs:
            out[f"dpsnr_min_hi_{key}"] = float(min(highs))
    return out


def planner_key(planner: str) -> str:
    """A planner's name in JSON keys: a preset name with ``-`` written ``_`` (a YAML path: its stem)."""
    if planner.endswith((".yaml", ".yml")):
        planner = Path(planner).stem
    return planner.replace("-", "_")


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    fields = ["object", "robot", "planner", "seed", "n_views", "test_view", "psnr", "ssim"]
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    key = lambda r: (r["object"], r["robot"], r["planner"], r["seed"], r["n_views"], r["test_view"])  # noqa: E731
    for r in sorted(rows, key=key):
        w.writerow({**r, "psnr": f"{r['psnr']:.4f}", "ssim": f"{r['ssim']:.5f}"})
    return buf.getvalue()


def _missions_csv_text(comp: Comparison) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["object", "robot", "planner", "seed", "n_views", "psnr_mean", "ssim_mean", "coverage"])
    for (obj, robot, seed), curves in sorted(comp.per_mission.items()):
        for planner in comp.planners:
            for n, (p, s, c) in sorted(curves.get(planner, {}).items()):
                w.writerow([obj, robot, planner, seed, n, f"{p:.4f}", f"{s:.5f}", f"{c:.5f}"])
    return buf.getvalue()


def _interval(d, digits: int, scale: float = 1.0) -> str:
    if d.pairs == 0:
        return "–"
    if d.pairs < 2:
        return f"{d.mean * scale:+.{digits}f} ({d.wins}/{d.pairs})"
    return (f"{d.mean * scale:+.{digits}f} [{d.lo * scale:+.{digits}f}, {d.hi * scale:+.{digits}f}] "
            f"({d.wins}/{d.pairs})")


PAIRED_FORMAT = {"psnr": ("PSNR [dB]", 2, 1.0), "ssim": ("SSIM", 3, 1.0), "cov": ("coverage [points of %]", 1, 100.0)}


def paired_markdown(comp: Comparison, paired: dict, reference: str, mission_from: int = MISSION_FROM) -> list[str]:
    """Tables of the paired differences: per metric, planner × number of views."""
    if not paired or not comp.points:
        return []
    mission_points = [n for n in comp.points if n >= mission_from]
    head = [f"{n} views" for n in comp.points if n >= mission_from] + [
        f"mission ({mission_points[0]}..{mission_points[-1]})" if mission_points else "mission"]
    lines = [f"### Paired against `{reference}`: planner minus reference, mean [95 % interval] (wins/pairs)", "",
             "Over the object × seed pairs with a finished mission of both; the interval is Student's t over pairs. "
             f"The mission column averages each pair's difference over the numbers of views from {mission_from}.", ""]
    for metric in METRICS:
        title, digits, scale = PAIRED_FORMAT[metric]
        lines += [f"**{title}**", "", "| planner | " + " | ".join(head) + " |",
                  "| --- | " + " | ".join("---:" for _ in head) + " |"]
        for planner, table in paired.items():
            cells = [_interval(table[metric][n], digits, scale) for n in mission_points]
            cells.append(_interval(table[metric]["mission"], digits, scale) if "mission" in table[metric] else "–")
            lines.append(f"| {planner} | " + " | ".join(cells) + " |")
        lines.append("")
    if comp.plan_step_s:
        lines += ["Median planning step [s] (median over missions of each mission's median): " + ", ".join(
            f"{p} {np.median(v):.2f}" for p, v in comp.plan_step_s.items()), ""]
    return lines


def _pm(mean: float, std: float, digits: int) -> str:
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def markdown_table(comp: Comparison, settings: dict, reference: str | None = None) -> str:
    """Markdown tables: every object at the final budget, all objects against the number of
    views, and (with a ``reference``) every planner paired against it."""
    lines = []
    if comp.points:
        n = comp.points[-1]
        lines += [f"### PSNR / SSIM of the test views after {n} views (mean ± std over seeds and test views)", "",
                  "| object | planner | missions | PSNR [dB] | SSIM |", "| --- | --- | ---: | ---: | ---: |"]
        for group in comp.groups + ([ALL] if len(comp.groups) > 1 else []):
            for planner in comp.planners:
                st = comp.stats[group][planner].get(n)
                if st is None:
                    continue
                name = f"**{group}**" if group == ALL else group
                lines.append(f"| {name} | {planner} | {st[5]} | {_pm(st[0], st[1], 2)} | {_pm(st[2], st[3], 3)} |")
        lines += ["", f"### {ALL}: PSNR [dB] / SSIM against the number of views", "",
                  "| planner | " + " | ".join(f"{p} views" for p in comp.points) + " |",
                  "| --- | " + " | ".join("---:" for _ in comp.points) + " |"]
        for planner in comp.planners:
            cells = []
            for p in comp.points:
                st = comp.stats[ALL][planner].get(p)
                cells.append("–" if st is None else f"{st[0]:.2f} / {st[2]:.3f}")
            lines.append(f"| {planner} | " + " | ".join(cells) + " |")
        if reference is not None and reference in comp.planners:
            lines += [""] + paired_markdown(comp, paired_against(comp, reference), reference)
    else:
        lines.append("No finished missions.")
    lines += ["", "Settings: " + ", ".join(f"{k} = {v}" for k, v in settings.items())]
    if comp.failures:
        lines += ["", f"{len(comp.failures)} missions failed or did not run (left out above):", ""]
        lines += [f"- `{f['id']}`: {f['error']}" for f in comp.failures]
    return "\n".join(lines) + "\n"


def _slug(text: str) -> str:
    import re

    if "/" in text or "\\" in text:
        text = Path(text).stem
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "object"


def _plot(comp: Comparison, group: str, path: Path) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4))
    for planner in comp.planners:
        st = comp.stats[group][planner]
        xs = [n for n in comp.points if n in st]
        if not xs:
            continue
        for ax, (m, s) in zip(axes, ((0, 1), (2, 3))):
            mean = np.array([st[n][m] for n in xs])
            std = np.array([st[n][s] for n in xs])
            (line,) = ax.plot(xs, mean, marker="o", ms=3, label=planner)
            ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.18, linewidth=0)
    for ax, name in zip(axes, ("PSNR [dB]", "SSIM")):
        ax.set_xlabel("number of views")
        ax.set_ylabel(name)
        ax.set_xticks(comp.points)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{group}: test views rendered from the collected images (mean ± std)", fontsize=10)
    return _png(fig)


def _png(fig) -> bytes:
    """``fig`` as PNG bytes (no timestamp, so an unchanged plot writes the same file), then closed."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _paired_plot(comp: Comparison, paired: dict, reference: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.4))
    for planner, table in paired.items():
        for ax, metric in zip(axes, METRICS):
            _, _, scale = PAIRED_FORMAT[metric]
            xs = [n for n in comp.points if table[metric][n].pairs > 1]
            if not xs:
                continue
            mean = np.array([table[metric][n].mean for n in xs]) * scale
            lo = np.array([table[metric][n].lo for n in xs]) * scale
            hi = np.array([table[metric][n].hi for n in xs]) * scale
            (line,) = ax.plot(xs, mean, marker="o", ms=3, label=planner_key(planner).replace("_", "-"))
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)
    for ax, metric in zip(axes, METRICS):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel("number of views")
        ax.set_ylabel(f"Δ {PAIRED_FORMAT[metric][0]}")
        ax.set_xticks(comp.points)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"paired against {reference}: mean difference over object × seed pairs, 95 % interval", fontsize=10)
    return _png(fig)


def _write_if_changed(path: Path, data: bytes) -> None:
    """Write atomically, and only when the content differs (a rerun that changes nothing
    leaves the files as they were)."""
    if path.is_file() and path.read_bytes() == data:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_outputs(comp: Comparison, out: str | os.PathLike, settings: dict,
                  reference: str | None = None) -> dict[str, Path]:
    """``measurements.csv``, ``missions.csv``, ``table.md``, ``plots/<object>.png``,
    ``plots/all_objects.png`` and, with a ``reference``, ``plots/paired.png``."""
    out = Path(out)
    paths = {"csv": out / "measurements.csv", "missions": out / "missions.csv", "table": out / "table.md"}
    _write_if_changed(paths["csv"], _csv_text(comp.rows).encode())
    _write_if_changed(paths["missions"], _missions_csv_text(comp).encode())
    _write_if_changed(paths["table"], markdown_table(comp, settings, reference).encode())
    if reference is not None and reference in comp.planners and comp.points and len(comp.planners) > 1:
        paths["plot:paired"] = out / "plots" / "paired.png"
        _write_if_changed(paths["plot:paired"], _paired_plot(comp, paired_against(comp, reference), reference))
    if comp.points:
        for group in comp.groups + [ALL]:
            name = "all_objects" if group == ALL else _slug(group)
            p = out / "plots" / f"{name}.png"
            _write_if_changed(p, _plot(comp, group, p))
            paths[f"plot:{group}"] = p
    return paths


# ------------------------------------------------------------------------------ a comparison's settings
DEFAULT_PROTOCOL = Protocol("", "", (HELD_OUT,) + DEFAULT_EXTRA_OBJECTS, 10, 20, 100, (32, 32), 2, 2, DEFAULT_PLANNERS)
"""What a comparison without a named protocol runs."""


def expand_objects(words: Sequence[str]) -> list[str]:
    """The objects of a protocol: each word, with :data:`HELD_OUT` standing for the held-out
    objects and ``random:A..B`` for ``random:A`` to ``random:B``, both included."""
    objects: list[str] = []
    for w in words:
        span = re.fullmatch(r"random:(\d{1,3})\.\.(\d{1,3})", w)
        if w == HELD_OUT:
            objects += held_out_objects()
        elif span:
            lo, hi = int(span[1]), int(span[2])
            if lo > hi:
                raise ArmNbvError(f"object range '{w}' runs backwards: write the smaller number first "
                                  f"(random:{hi:03d}..{lo:03d})")
            objects += [f"random:{i:03d}" for i in range(lo, hi + 1)]
        else:
            objects.append(w)
    return objects


def reference_planner(requested: str | None, planners: Sequence[str]) -> str:
    """The planner the others are paired against: ``requested``, which must be one of
    ``planners``; none: :data:`DEFAULT_REFERENCE` when it is one of them, else the first."""
    if requested is None:
        return DEFAULT_REFERENCE if DEFAULT_REFERENCE in planners else planners[0]
    if requested not in planners:
        from ..errors import UnknownNameError

        raise UnknownNameError("reference", requested, planners, "the reference must be one of the planners compared "
                               "(add it to --planners)")
    return requested


def final_rows(comp: Comparison, reference: str) -> tuple[list[dict], dict]:
    """The table of the final budget, one row per planner (means, and the differences from
    ``reference``), and the figures of the last JSON line (:func:`final_figures`,
    :func:`paired_figures`)."""
    rows = []
    figures = final_figures(comp)
    if comp.points:
        n = comp.points[-1]
        paired = paired_against(comp, reference)
        for planner in comp.planners:
            st = comp.stats[ALL][planner].get(n)
            if st is None:
                continue
            row = {"planner": planner_key(planner), "views": n, "missions": st[5], "psnr": st[0], "ssim": st[2],
                   "coverage": figures.get(f"cov_{planner_key(planner)}", float("nan"))}
            d = paired.get(planner)
            if d is not None:
                row.update({"dpsnr": d["psnr"][n].mean, "dpsnr_lo": d["psnr"][n].lo, "dpsnr_hi": d["psnr"][n].hi,
                            "dpsnr_mission": d["psnr"]["mission"].mean if "mission" in d["psnr"] else float("nan"),
                            "dcov": d["cov"][n].mean})
            rows.append(row)
        figures.update(paired_figures(paired, n))
    return rows, figures


def validate_names(objects: Sequence[str], robots: Sequence[str], planners: Sequence[str]) -> None:
    """Bad names fail here, before any mission starts, with the known names listed."""
    from ..planners import load_planner_config
    from ..robot import load_robot_config
    from ..scene import load_scene_config

    if not objects or not robots or not planners:
        raise ArmNbvError("need at least one object, one robot and one planner")
    for r in robots:
        load_robot_config(r)
    for p in planners:
        load_planner_config(p)
    for o in dict.fromkeys(objects):
        load_scene_config(o)
