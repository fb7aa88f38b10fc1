"""ReachableViewScorer: every candidate back with a verdict, reachable ones ranked by the
network's utility, the same ranking the mission's uncertainty planner makes, no simulator."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arm_nbv import reach
from arm_nbv.arm_occlusion import ArmOcclusion
from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.errors import ArmNbvError
from arm_nbv.planners import Collection, PlannerConfig, UncertaintyPlanner
from arm_nbv.robot import Robot
from arm_nbv.scene import load_camera_config, load_scene
from arm_nbv.scorer import ReachableViewScorer, ScorerInputError, _ray_grid, rank_by_utility
from arm_nbv.views import sample_global, sample_local

RES = (12, 12)  # tiny renderings keep the test quick; the ranking code is the same at 60 × 60
RAYS = 36
_MODEL = os.environ.get("ARM_NBV_TEST_MODEL")  # None: the shipped model


@pytest.fixture(scope="module")
def setup():
    """UR5, the car scene, three images rendered by PyBullet at reachable views."""

    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.sim.objects import render_scene_views

    robot = Robot("ur5")
    scene = load_scene("car")
    hemi = scene.hemisphere
    cam = load_camera_config()
    intr = Intrinsics.from_fov(64, 64, cam.fov_deg)
    rng = np.random.default_rng(1)
    verdicts = reach.filter(robot, sample_global(hemi, 30, rng), robot.home, scene.obstacles, None, rng)
    ok = [v for v in verdicts if v.reachable][:3]
    assert len(ok) == 3
    images = render_scene_views(scene, [v.camera_to_world for v in ok], intr, cam.near, cam.far)
    poses = np.stack([v.camera_to_world for v in ok])
    q_now = ok[-1].q
    candidates = sample_local(hemi, poses[-1], 16, np.random.default_rng(2))
    renderer = Renderer(load_model(_MODEL))
    scorer = ReachableViewScorer(robot, obstacles=scene.obstacles, scene_center=hemi.center, scene_radius=hemi.radius,
                                 max_references=2, resolution=RES, rays_per_view=RAYS, renderer=renderer)
    return dict(robot=robot, scene=scene, hemi=hemi, intr=intr, images=images, poses=poses, q_now=q_now,
                candidates=candidates, scorer=scorer, renderer=renderer)


def test_every_candidate_comes_back_ranked_with_its_reach_verdict(setup):
    s = setup
    res = s["scorer"].score(s["images"], s["poses"], s["candidates"], s["q_now"], s["intr"])
    assert sorted(v.index for v in res.views) == list(range(len(s["candidates"])))
    expected = reach.filter(s["robot"], s["candidates"], s["q_now"], s["scene"].obstacles, None,
                            np.random.default_rng(0))
    for v in res.views:
        assert v.reason == expected[v.index].reason
        np.testing.assert_allclose(v.target, s["candidates"][v.index])
    assert 0 < res.n_reachable == sum(e.reachable for e in expected)
    reachable = [v for v in res.views if v.reachable]
    assert [v.rank for v in reachable] == list(range(len(reachable)))
    assert all(v.rank == -1 and np.isnan(v.utility) for v in res.views if not v.reachable)
    assert res.views[: len(reachable)] == tuple(reachable)  # reachable first
    u = np.array([v.utility for v in reachable])
    # the pre-screen's best `refine_top` come first, by their fine utility; the others follow by their coarse one
    k = min(s["scorer"].refine_top, len(u))
    assert len(u) > k  # both passes are exercised
    assert np.all(np.diff(u[:k]) <= 0) and np.all(np.diff(u[k:]) <= 0) and np.all((u >= 0) & (u <= 0.25))
    assert res.best is reachable[0] and res.ranking == tuple(v.index for v in reachable)
    # a reachable verdict's q puts the camera at its pose, which is the candidate turned about its optical axis
    for v in reachable:
        T = s["robot"].camera_pose(v.q)
        np.testing.assert_allclose(T, v.camera_to_world, atol=2e-3)
        np.testing.assert_allclose(T[:3, 3], v.target[:3, 3], atol=2e-3)
        np.testing.assert_allclose(T[:3, 2], v.target[:3, 2], atol=3e-3)
        assert s["robot"].within_limits(v.q) and s["robot"].collision_checker(s["scene"].obstacles).is_free(v.q)


def test_the_uncertainty_planner_makes_the_scorers_choice(setup):
    s = setup
    res = s["scorer"].score(s["images"], s["poses"], s["candidates"], s["q_now"], s["intr"])
    verdicts = reach.filter(s["robot"], s["candidates"], s["q_now"], s["scene"].obstacles, None, np.random.default_rng(0))
    reachable = [v for v in verdicts if v.reachable]
    collection = Collection(s["intr"])
    for img, pose in zip(s["images"], s["poses"]):
        collection.add(img, pose)
    cfg = PlannerConfig(strategy="uncertainty", max_references=2, resolution=RES, rays_per_view=RAYS)
    occlusion = ArmOcclusion(s["robot"], s["scene"], s["intr"], load_camera_config().near)  # as the mission builds it
    ranking = UncertaintyPlanner(s["renderer"], s["hemi"], cfg, occlusion).select(reachable, collection,
                                                                                   np.random.default_rng(5))
    assert [reachable[i].index for i in ranking.order] == list(res.ranking)
    assert reachable[ranking.best].index == res.best.index
    np.testing.assert_allclose([ranking.scores[i] for i in ranking.order], [v.utility for v in res.views if v.reachable])


# UR5 configurations over the car where the wrist camera sees its arm (tests/test_arm_occlusion.py:
# 38 % and 25 % of the image in PyBullet's render), and one where it does not
ARM_IN_VIEW = [[-2.315605, -2.593446, 2.403591, -0.416634, -1.081884, 1.100362],
               [-2.328424, -2.657893, 2.339838, -0.32645, -1.123037, 0.314588],
               [-0.068146, -1.999102, 1.931007, -1.723116, -1.731177, -0.166162]]


def test_the_utility_leaves_out_the_rays_the_arm_covers_at_its_ik_solution(setup):
    """A candidate whose IK solution puts the arm in its image scores the mean uncertainty
    of the other rays: the map rendered here, the arm's pixels found by projecting the arm
    at the verdict's q, the mean taken over the rest; with the option off, over all."""
    s = setup
    q_now = np.asarray(ARM_IN_VIEW[0])
    cands = np.stack([s["robot"].camera_pose(np.asarray(q)) for q in ARM_IN_VIEW])
    kw = dict(obstacles=s["scene"].obstacles, scene_center=s["hemi"].center, scene_radius=s["hemi"].radius,
              max_references=2, resolution=RES, rays_per_view=RAYS, prescreen_rays=None, renderer=s["renderer"])
    masked = ReachableViewScorer(s["robot"], **kw).score(s["images"], s["poses"], cands, q_now, s["intr"])
    counted = ReachableViewScorer(s["robot"], utility_without_arm=False, **kw).score(s["images"], s["poses"], cands,
                                                                                      q_now, s["intr"])
    assert masked.n_reachable == counted.n_reachable == 3
    views = [masked.by_index(i) for i in range(3)]
    grid = _ray_grid(RAYS, RES)
    encoded = s["renderer"].encode(s["images"], s["poses"], s["intr"], scene_center=s["hemi"].center,
                                   scene_radius=s["hemi"].radius)
    unc = s["renderer"].render(encoded, np.stack([v.camera_to_world for v in views]), grid,
                               max_references=2).uncertainty
    occlusion = ArmOcclusion(s["robot"], s["scene"], s["intr"])
    arm = occlusion.arm_masks(np.stack([v.q for v in views]), np.stack([v.camera_to_world for v in views]), grid)
    assert arm.shape == (3, *grid)
    # from q_now the IK reaches all three with the arm in view (39 %, 11 % and 56 % of the grid): the last two
    # with other configurations than the ones listed, which is why the masks come from the verdict's q
    assert 0.3 < arm[0].mean() < 0.5 and 0.05 < arm[1].mean() < 0.2 and 0.45 < arm[2].mean() < 0.65
    # the masks are the arm in the image: their shares are the full-resolution estimate's
    for v, a in zip(views, arm):
        assert a.mean() == pytest.approx(occlusion.measure(v.q, v.camera_to_world).arm_fraction, abs=0.06)
    for k, v in enumerate(views):
        off_arm = float(unc[k][~arm[k]].mean())
        all_rays = float(unc[k].mean())
        assert v.utility == pytest.approx(off_arm, rel=1e-5, abs=1e-7)
        assert counted.by_index(k).utility == pytest.approx(all_rays, rel=1e-5, abs=1e-7)
        if arm[k].any():
            assert abs(off_arm - all_rays) > 0.02 * all_rays  # the arm's rays moved the mean (here by 11-36 %)
    # from the configuration listed with it, the last pose has no arm in view: both means are one
    q_free = np.asarray(ARM_IN_VIEW[2])
    free = [ReachableViewScorer(s["robot"], utility_without_arm=flag, **kw).score(
        s["images"], s["poses"], cands[2:], q_free, s["intr"]).best for flag in (True, False)]
    assert not occlusion.arm_masks(free[0].q, free[0].camera_to_world, grid).any()
    assert free[0].utility == free[1].utility and free[0].utility > 0


def test_utility_is_the_mean_of_the_uncertainty_map_when_every_pixel_counts(setup):
    s = setup
    poses = s["candidates"][:4]
    r = rank_by_utility(s["renderer"], s["images"], s["poses"], s["intr"], poses, scene_center=np.array(s["hemi"].center),
                        scene_radius=s["hemi"].radius, max_references=3, resolution=RES, rays_per_view=None,
                        return_maps=True)
    assert r.uncertainty.shape == (4, *RES)
    np.testing.assert_allclose(r.scores, r.uncertainty.reshape(4, -1).mean(1), rtol=1e-5, atol=1e-7)
    assert np.all(r.scores[list(r.order)][:-1] >= r.scores[list(r.order)][1:])


def test_uncertainty_maps_on_request(setup):
    s = setup
    res = s["scorer"].score(s["images"], s["poses"], s["candidates"][:6], s["q_now"], s["intr"], return_uncertainty=True)
    for v in res.views:
        if v.reachable:
            assert v.uncertainty.shape == RES and np.all((v.uncertainty >= 0) & (v.uncertainty <= 0.25))
        else:
            assert v.uncertainty is None


def test_uint8_images_score_like_their_float_version(setup):
    s = setup
    u8 = np.rint(s["images"] * 255).astype(np.uint8)
    a = s["scorer"].score(u8, s["poses"], s["candidates"][:6], s["q_now"], s["intr"])
    b = s["scorer"].score(u8.astype(np.float32) / 255, s["poses"], s["candidates"][:6], s["q_now"], s["intr"])
    assert a.ranking == b.ranking
    np.testing.assert_allclose([v.utility for v in a.views if v.reachable], [v.utility for v in b.views if v.reachable])


@pytest.mark.parametrize("bad, argument", [
    (dict(images=np.zeros((3, 64, 64))), "images"),
    (dict(images=np.full((3, 64, 64, 3), 2.0)), "images"),
    (dict(images=np.zeros((3, 32, 64, 3))), "images"),
    (dict(poses=np.zeros((2, 4, 4))), "camera_to_world_poses"),
    (dict(poses=np.tile(np.diag([1.0, 1, 2, 1]), (3, 1, 1))), "camera_to_world_poses"),
    (dict(candidates=np.zeros((5, 3, 4))), "candidate_poses"),
    (dict(q_now=np.zeros(4)), "q_now"),
    (dict(intr=np.zeros((3, 3))), "intrinsics"),
    (dict(intr="fx=200"), "intrinsics"),
])
def test_bad_input_is_named(setup, bad, argument):
    s = setup
    args = dict(images=s["images"], poses=s["poses"], candidates=s["candidates"][:3], q_now=s["q_now"], intr=s["intr"])
    args.update(bad)
    with pytest.raises(ScorerInputError) as err:
        s["scorer"].score(args["images"], args["poses"], args["candidates"], args["q_now"], args["intr"])
    assert err.value.argument == argument


def test_no_reachable_candidate_is_a_value_and_best_explains(setup):
    s = setup
    far = look_at([3.0, 0.0, 0.5], s["hemi"].center)  # 3 m away, facing the scene: beyond any UR5 configuration
    res = s["scorer"].score(s["images"], s["poses"], far[None], s["q_now"], s["intr"])
    assert res.n_reachable == 0 and res.ranking == () and res.views[0].reason == reach.Reason.NO_IK
    with pytest.raises(ArmNbvError, match="none of the 1 candidates is reachable"):
        res.best


def test_the_scorer_never_imports_the_simulator():
    """A whole scoring call in a fresh interpreter loads neither pybullet nor the simulator, CLI or mission."""
    code = f"""
import sys
import numpy as np
from arm_nbv import ReachableViewScorer
from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.errors import ArmNbvError
from arm_nbv.geometry import Box, pose_matrix
from arm_nbv.views import Hemisphere, sample_global, sample_local

hemi = Hemisphere((0.45, 0.0, 0.1), 0.4, 15.0)
table = Box("table", (0.8, 1.0, 0.04), pose_matrix((0.55, 0.0, -0.03)))
scorer = ReachableViewScorer("ur5", {_MODEL!r}, (table,), scene_center=hemi.center, scene_radius=hemi.radius,
                             resolution=(8, 8), rays_per_view=16)
rng = np.random.default_rng(0)
poses = sample_global(hemi, 2, rng)
images = rng.random((2, 32, 32, 3))
result = scorer.score(images, poses, sample_local(hemi, poses[-1], 6, rng), scorer.robot.home,
                      Intrinsics.from_fov(32, 32, 50.0))
assert len(result.views) == 6
bad = [m for m in sys.modules if m == "pybullet" or m.startswith("arm_nbv.sim") or m in ("arm_nbv.cli", "arm_nbv.mission")]
assert not bad, bad
"""
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(Path(__file__).resolve().parents[1]))


def test_a_camera_matrix_works_like_intrinsics(setup):
    s = setup
    a = s["scorer"].score(s["images"], s["poses"], s["candidates"][:6], s["q_now"], s["intr"])
    b = s["scorer"].score(s["images"], s["poses"], s["candidates"][:6], s["q_now"], s["intr"].K)
    assert a.ranking == b.ranking
    np.testing.assert_allclose([v.utility for v in a.views if v.reachable], [v.utility for v in b.views if v.reachable])


def test_camera_at_construction_and_an_estimated_scene(setup):
    s = setup
    scorer = ReachableViewScorer(s["robot"], obstacles=s["scene"].obstacles, intrinsics=s["intr"].K, max_references=2,
                                 resolution=RES, rays_per_view=RAYS, renderer=s["renderer"])
    res = scorer.score(s["images"], s["poses"], s["candidates"][:6], s["q_now"])  # the four arguments
    assert len(res.views) == 6 and res.n_reachable > 0
    u = [v.utility for v in res.views if v.reachable]
    assert np.all(np.diff(u) <= 0)
    with pytest.raises(ScorerInputError, match="scene_radius"):
        ReachableViewScorer(s["robot"], scene_center=(0, 0, 0), renderer=s["renderer"])
    with pytest.raises(ScorerInputError) as err:
        ReachableViewScorer(s["robot"], renderer=s["renderer"]).score(s["images"], s["poses"], s["candidates"][:2],
                                                                      s["q_now"])
    assert err.value.argument == "intrinsics"


def test_the_prescreen_ranks_the_finely_rescored_candidates_first(setup):
    s = setup
    poses = s["candidates"]
    args = dict(scene_center=np.array(s["hemi"].center), scene_radius=s["hemi"].radius, max_references=3,
                resolution=RES, rays_per_view=RAYS)
    one = rank_by_utility(s["renderer"], s["images"], s["poses"], s["intr"], poses, **args)
    two = rank_by_utility(s["renderer"], s["images"], s["poses"], s["intr"], poses, prescreen_rays=9, refine_top=5, **args)
    coarse = rank_by_utility(s["renderer"], s["images"], s["poses"], s["intr"], poses, rays_per_view=9,
                             **{k: v for k, v in args.items() if k != "rays_per_view"})
    top = set(coarse.order[:5])
    assert set(two.order[:5]) == top  # the coarse pass's five best come first ...
    fine_top = two.scores[list(two.order[:5])]
    assert np.all(np.diff(fine_top) <= 0)  # ... by their fine utility ...
    # ... which is the one-pass one, up to Monte-Carlo noise: the two passes draw their own 100
    # logit-normal samples per pixel; a variance from 100 samples has a relative standard error
    # of sqrt(2/99) = 14 %, over 36 rays 2.4 %, so the difference of two such means 3.4 %: 3σ = 10 %
    np.testing.assert_allclose(np.sort(fine_top), np.sort(one.scores[list(top)]), rtol=0.10)
    rest = two.order[5:]
    np.testing.assert_allclose(two.scores[list(rest)], coarse.scores[list(rest)])  # the others keep the coarse one
    assert sorted(two.order) == list(range(len(poses)))


# ------------------------------------------------------------ conventions
def _in_millimetres(T):
    T = T.copy()
    T[..., :3, 3] *= 1000.0
    return T


@pytest.mark.parametrize("convert, argument, hint", [
    (lambda T: T @ np.diag([1.0, -1, -1, 1]), "candidate_poses", "OpenGL axes: multiply by diag(1, −1, −1, 1)"),
    (lambda T: np.linalg.inv(T), "candidate_poses", "world_to_camera matrices: pass their inverse"),
    (lambda T: _in_millimetres(T), "candidate_poses", "millimetres: divide the translations by 1000"),
    (lambda T: np.swapaxes(T, -1, -2), "candidate_poses", "transposed"),
    (lambda T: T @ np.diag([1.0, 1, -1, 1]), "candidate_poses", "reflection"),
])
def test_candidates_in_another_convention_are_refused_with_the_fix(setup, convert, argument, hint):
    s = setup
    with pytest.raises(ScorerInputError) as err:
        s["scorer"].score(s["images"], s["poses"], convert(s["candidates"][:4]), s["q_now"], s["intr"])
    assert err.value.argument == argument and hint in str(err.value), str(err.value)
    assert isinstance(err.value, ArmNbvError) and isinstance(err.value, ValueError)


def test_references_in_opengl_axes_are_refused_with_and_without_a_scene_center(setup):
    s = setup
    gl = s["poses"] @ np.diag([1.0, -1, -1, 1])
    with pytest.raises(ScorerInputError, match=r"OpenGL axes: multiply by diag\(1, −1, −1, 1\)") as err:
        s["scorer"].score(s["images"], gl, s["candidates"][:4], s["q_now"], s["intr"])
    assert err.value.argument == "camera_to_world_poses"
    estimating = ReachableViewScorer(s["robot"], obstacles=s["scene"].obstacles, max_references=2, resolution=RES,
                                     rays_per_view=RAYS, renderer=s["renderer"])  # no scene_center: axes must meet in front
    with pytest.raises(ScorerInputError, match="meet behind them"):
        estimating.score(s["images"], gl, s["candidates"][:4], s["q_now"], s["intr"])


def test_a_candidate_looking_away_from_the_scene_is_refused(setup):
    s = setup
    away = s["candidates"][:3].copy()
    turn = np.eye(4)
    turn[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # 90° about the camera's x axis
    away[1] = away[1] @ turn
    with pytest.raises(ScorerInputError, match="camera 1 looks 90° away from scene_center"):
        s["scorer"].score(s["images"], s["poses"], away, s["q_now"], s["intr"])


@pytest.mark.parametrize("images, message", [
    (lambda im: np.rint(im * 65535).astype(np.uint16), "uint16 images"),
    (lambda im: np.rint(im * 255).astype(np.int64), "pass images.astype(np.uint8)"),
    (lambda im: im * 255.0, "divide by 255"),
    (lambda im: np.where(im > 0.5, np.nan, im), "NaN"),
])
def test_images_of_another_type_or_range_say_what_to_pass(setup, images, message):
    s = setup
    with pytest.raises(ScorerInputError, match=re.escape(message)) as err:
        s["scorer"].score(images(s["images"]), s["poses"], s["candidates"][:3], s["q_now"], s["intr"])
    assert err.value.argument == "images"


def test_an_obstacle_that_is_not_a_geometry_is_named(setup):
    s = setup
    table = {"name": "table", "size": (0.8, 1.0, 0.04)}
    with pytest.raises(ScorerInputError, match=r"obstacle 1 is a dict.*Box\(\*\*obstacle\)") as err:
        ReachableViewScorer(s["robot"], obstacles=(s["scene"].obstacles[0], table), renderer=s["renderer"])
    assert err.value.argument == "obstacles"


def test_a_scene_given_in_millimetres_is_refused_at_construction(setup):
    s = setup
    c = np.asarray(s["hemi"].center) * 1000.0
    with pytest.raises(ScorerInputError, match="millimetres: divide by 1000") as err:
        ReachableViewScorer(s["robot"], scene_center=c, scene_radius=s["hemi"].radius, renderer=s["renderer"])
    assert err.value.argument == "scene_center"
    with pytest.raises(ScorerInputError, match="millimetres") as err:
        ReachableViewScorer(s["robot"], scene_center=s["hemi"].center, scene_radius=s["hemi"].radius * 1000,
                            renderer=s["renderer"])
    assert err.value.argument == "scene_radius"


def test_an_image_added_after_a_score_changes_the_next_score_as_a_fresh_scorer_would(setup):
    s = setup
    kw = dict(obstacles=s["scene"].obstacles, scene_center=s["hemi"].center, scene_radius=s["hemi"].radius,
              max_references=2, resolution=RES, rays_per_view=RAYS, intrinsics=s["intr"])
    scorer = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw)
    for img, pose in zip(s["images"][:2], s["poses"][:2]):
        scorer.add_image(img, pose)
    before = scorer.score_next(s["candidates"], s["q_now"])
    scorer.add_image(s["images"][2], s["poses"][2])
    after = scorer.score_next(s["candidates"], s["q_now"])
    assert scorer._references.encoded_images == 3  # the first two were not encoded again
    fresh = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw).score(s["images"], s["poses"],
                                                                               s["candidates"], s["q_now"])
    assert after.ranking == fresh.ranking
    np.testing.assert_allclose([v.utility for v in after.views if v.reachable],
                               [v.utility for v in fresh.views if v.reachable], rtol=1e-5, atol=1e-7)
    # the third image moved the utilities (it is one of the two nearest to some candidates)
    u_before = np.array([before.by_index(v.index).utility for v in after.views if v.reachable])
    u_after = np.array([v.utility for v in after.views if v.reachable])
    assert np.abs(u_after - u_before).max() > 1e-4


def test_score_with_a_growing_collection_encodes_only_the_new_images(setup):
    s = setup
    scorer = ReachableViewScorer(s["robot"], renderer=s["renderer"], obstacles=s["scene"].obstacles,
                                 scene_center=s["hemi"].center, scene_radius=s["hemi"].radius, max_references=2,
                                 resolution=RES, rays_per_view=RAYS)
    scorer.score(s["images"][:2], s["poses"][:2], s["candidates"], s["q_now"], s["intr"])
    scorer.score(s["images"], s["poses"], s["candidates"], s["q_now"], s["intr"])
    assert scorer._references.encoded_images == 3
    changed = s["images"].copy()
    changed[0] = 1.0 - changed[0]  # another first image: everything is encoded again
    scorer.score(changed, s["poses"], s["candidates"], s["q_now"], s["intr"])
    assert scorer._references.encoded_images == 6


def test_add_image_rejects_a_wrong_shape(setup):
    scorer = setup["scorer"]
    with pytest.raises(ScorerInputError, match="image"):
        scorer.add_image(np.zeros((64, 64)), np.eye(4))
    with pytest.raises(ScorerInputError, match="no image added"):
        ReachableViewScorer(setup["robot"], renderer=setup["renderer"]).score_next(setup["candidates"],
                                                                                   setup["q_now"])


def test_hidden_pixels_change_the_utilities_and_add_image_scores_as_score_does(setup):
    """The arm's pixels of your images (``hidden``) are left out; masks that hide nothing
    change nothing, and the one-image-at-a-time form scores as the batch form."""
    s = setup
    kw = dict(obstacles=s["scene"].obstacles, scene_center=s["hemi"].center, scene_radius=s["hemi"].radius,
              max_references=2, resolution=RES, rays_per_view=RAYS, intrinsics=s["intr"])
    hidden = np.zeros(s["images"].shape[:3], bool)
    hidden[:, 16:48, 8:40] = True  # an arm-sized patch in every image

    def utilities(result):
        return np.array([v.utility for v in result.views if v.reachable])

    plain = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw).score(s["images"], s["poses"],
                                                                               s["candidates"], s["q_now"])
    empty = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw).score(
        s["images"], s["poses"], s["candidates"], s["q_now"], hidden=np.zeros_like(hidden))
    masked = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw).score(
        s["images"], s["poses"], s["candidates"], s["q_now"], hidden=hidden)
    np.testing.assert_array_equal(utilities(empty), utilities(plain))
    assert np.abs(utilities(masked) - utilities(plain)).max() > 1e-3
    one_by_one = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw)
    for img, pose, m in zip(s["images"], s["poses"], hidden):
        one_by_one.add_image(img, pose, hidden=m)
    np.testing.assert_allclose(utilities(one_by_one.score_next(s["candidates"], s["q_now"])), utilities(masked),
                               rtol=1e-5, atol=1e-7)


def test_a_hidden_mask_of_the_wrong_shape_or_kind_says_what_to_pass(setup):
    s = setup
    with pytest.raises(ScorerInputError, match=r"one \(H, W\) mask per image"):
        s["scorer"].score(s["images"], s["poses"], s["candidates"], s["q_now"], s["intr"],
                          hidden=np.zeros((3, 32, 32), bool))
    with pytest.raises(ScorerInputError, match="a bool mask"):
        s["scorer"].score(s["images"], s["poses"], s["candidates"], s["q_now"], s["intr"],
                          hidden=np.full(s["images"].shape[:3], 0.5))


def test_a_renderer_that_takes_no_masks_still_serves_add_image_without_them(setup):
    """The UtilityRenderer protocol's ``hidden`` is asked for only when masks are given."""
    s = setup

    class NoMasks:
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def encode(self, images, poses, intrinsics, scene_center=None, scene_radius=None):
            return self.inner.encode(images, poses, intrinsics, scene_center, scene_radius)

        def encode_more(self, encoded, images, poses):
            return self.inner.encode_more(encoded, images, poses)

    kw = dict(obstacles=s["scene"].obstacles, scene_center=s["hemi"].center, scene_radius=s["hemi"].radius,
              max_references=2, resolution=RES, rays_per_view=RAYS, intrinsics=s["intr"])
    scorer = ReachableViewScorer(s["robot"], renderer=NoMasks(s["renderer"]), **kw)
    for img, pose in zip(s["images"], s["poses"]):
        scorer.add_image(img, pose)
    got = scorer.score_next(s["candidates"], s["q_now"])
    want = ReachableViewScorer(s["robot"], renderer=s["renderer"], **kw).score(s["images"], s["poses"],
                                                                              s["candidates"], s["q_now"])
    assert got.ranking == want.ranking
