"""NBV strategies: presets load strictly, orders are permutations, scores match hand-computed angles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arm_nbv.camera import Intrinsics
from arm_nbv.errors import ArmNbvError, ConfigError, UnknownNameError
from arm_nbv.planners import (
    Collection,
    MaxViewDistancePlanner,
    PaperMaxViewDistancePlanner,
    PlannerConfig,
    RandomPlanner,
    known_planners,
    load_planner_config,
    make_planner,
)
from arm_nbv.views import Hemisphere, sample_global, view_pose

HEMI = Hemisphere(center=(0.5, 0.0, 0.1), radius=0.4, min_elevation_deg=10.0)
CAM = Intrinsics.from_fov(16, 12, 50.0)


def _candidates(poses):
    from arm_nbv.reach import Reason, ReachResult

    return [ReachResult(index=i, target=p, reason=Reason.REACHABLE, q=np.zeros(6), roll=0.0, camera_to_world=p)
            for i, p in enumerate(poses)]


def _direction(azimuth_deg, elevation_deg):
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _collection(directions):
    col = Collection(CAM)
    for d in directions:
        col.add(np.zeros((12, 16, 3), np.float32), view_pose(HEMI, d))
    return col


PAPER_PRESETS = ("uncertainty", "max-view-distance", "max-view-distance-paper", "random")


def test_shipped_presets_are_the_papers_setting():
    assert set(PAPER_PRESETS) <= set(known_planners())
    for name in PAPER_PRESETS:
        cfg = load_planner_config(name)
        assert cfg.strategy == name and cfg.name == name
        assert (cfg.initial_views, cfg.budget, cfg.candidates, cfg.max_angle_deg, cfg.max_references) == (2, 20, 50, 60.0, 5)
    assert math.radians(load_planner_config("max-view-distance-paper").min_angle_deg) == pytest.approx(0.2, abs=1e-7)
    assert load_planner_config("max-view-distance").min_angle_deg == 0.0


def test_unknown_key_and_wrong_type_name_the_file_and_key(tmp_path):
    bad = tmp_path / "mine.yaml"
    bad.write_text("strategy: random\nbudgte: 4\n")
    with pytest.raises(ConfigError) as err:
        load_planner_config(bad)
    assert err.value.key == "budgte" and str(bad) in str(err.value) and "budget" in str(err.value)
    bad.write_text("strategy: random\nbudget: four\n")
    with pytest.raises(ConfigError, match="budget"):
        load_planner_config(bad)
    bad.write_text("strategy: greedy\n")
    with pytest.raises(ConfigError, match="strategy"):
        load_planner_config(bad)
    with pytest.raises(ConfigError, match="initial_views"):
        load_planner_config("random", budget=1)


def test_unknown_planner_lists_the_known_ones():
    with pytest.raises(UnknownNameError) as err:
        load_planner_config("greedy")
    assert "uncertainty" in str(err.value) and "max-view-distance" in str(err.value)


def test_overrides_replace_preset_values():
    cfg = load_planner_config("uncertainty", budget=4, candidates=8, max_samples=40)
    assert (cfg.budget, cfg.candidates, cfg.max_samples, cfg.strategy) == (4, 8, 40, "uncertainty")


def test_random_is_a_seeded_permutation():
    poses = sample_global(HEMI, 12, np.random.default_rng(0))
    cands = _candidates(poses)
    col = _collection([_direction(0, 45)])
    a = RandomPlanner().select(cands, col, np.random.default_rng(3))
    b = RandomPlanner().select(cands, col, np.random.default_rng(3))
    c = RandomPlanner().select(cands, col, np.random.default_rng(4))
    assert sorted(a.order) == list(range(12))
    assert a.order == b.order and a.order != c.order
    # best first: scores decrease along the order
    assert np.all(np.diff(a.scores[list(a.order)]) <= 0)


def test_max_view_distance_scores_are_the_smallest_angle_to_the_taken_views():
    taken = [_direction(0, 30), _direction(90, 30)]
    col = _collection(taken)
    # candidates on the 30° elevation circle at known azimuths
    azimuths = [10, 45, 200, 300, 115]
    cands = _candidates([view_pose(HEMI, _direction(a, 30)) for a in azimuths])
    ranking = MaxViewDistancePlanner(HEMI).select(cands, col, np.random.default_rng(0))

    def angle(u, v):
        return math.acos(np.clip(np.dot(u, v), -1, 1))

    expected = [min(angle(_direction(a, 30), t) for t in taken) for a in azimuths]
    np.testing.assert_allclose(ranking.scores, expected, atol=1e-9)
    assert ranking.best == 2  # azimuth 200 is farthest from both 0 and 90
    assert list(np.argsort(-np.asarray(expected), kind="stable")) == list(ranking.order)


def test_max_view_distance_breaks_ties_by_the_sum_of_angles():
    col = _collection([_direction(0, 90), _direction(0, 10)])
    # both candidates are 60° from the top view; the second is farther from the other one
    cands = _candidates([view_pose(HEMI, _direction(90, 30)), view_pose(HEMI, _direction(180, 30))])
    ranking = MaxViewDistancePlanner(HEMI).select(cands, col, np.random.default_rng(0))
    np.testing.assert_allclose(ranking.scores, [math.radians(60), math.radians(60)], atol=1e-9)
    assert ranking.order == (1, 0)
    # an exact tie in both keys keeps the given order
    same = view_pose(HEMI, _direction(60, 30))
    cands = _candidates([view_pose(HEMI, _direction(10, 30)), same, same])
    assert MaxViewDistancePlanner(HEMI).select(cands, col, np.random.default_rng(0)).order == (1, 2, 0)


def test_paper_max_view_distance_is_the_mean_cosine_distance_to_the_near_views():
    # on the horizon, so that the angles between directions are differences of azimuth
    col = _collection([_direction(0, 0), _direction(120, 0)])
    azimuths = [55, -57, 20, 240]
    cands = _candidates([view_pose(HEMI, _direction(a, 0)) for a in azimuths])
    ranking = PaperMaxViewDistancePlanner(HEMI).select(cands, col, np.random.default_rng(0))

    def d(deg):
        return 1.0 - math.cos(math.radians(deg))

    # 55: both views within 0.6 (55°, 65°); -57: only the first (57°; 177° is beyond);
    # 20: only the first (20°; 100° is beyond); 240: 120° from both, none near, the farthest
    np.testing.assert_allclose(ranking.scores, [(d(55) + d(65)) / 2, d(57), d(20), 2.0], atol=1e-12)
    assert ranking.order == (3, 0, 1, 2)
    # farthest-point sampling prefers -57 (57° to its nearest view) over 55 (55°); the
    # paper's mean of near distances prefers 55 (0.502 against 0.455)
    mvd = MaxViewDistancePlanner(HEMI).select(cands[:2], col, np.random.default_rng(0))
    paper = PaperMaxViewDistancePlanner(HEMI).select(cands[:2], col, np.random.default_rng(0))
    assert mvd.best == 1 and paper.best == 0
    # several candidates with no near view: the first of them wins, as argmax does
    far = _candidates([view_pose(HEMI, _direction(a, 0)) for a in (20, 240, 250)])
    assert PaperMaxViewDistancePlanner(HEMI).select(far, col, np.random.default_rng(0)).order == (1, 2, 0)


def test_make_planner_needs_a_renderer_for_uncertainty():
    from arm_nbv.errors import ArmNbvError

    cfg = PlannerConfig(strategy="uncertainty")
    with pytest.raises(ArmNbvError, match="renderer"):
        make_planner(cfg, HEMI)
    assert make_planner(PlannerConfig(strategy="random"), HEMI).name == "random"
    assert make_planner(PlannerConfig(strategy="max-view-distance"), HEMI).name == "max-view-distance"
    assert make_planner(PlannerConfig(strategy="max-view-distance-paper"), HEMI).name == "max-view-distance-paper"


def test_collection_refuses_images_of_the_wrong_size():
    col = Collection(CAM)
    with pytest.raises(ValueError, match="does not match"):
        col.add(np.zeros((10, 10, 3)), np.eye(4))


def test_fused_scores_are_the_product_or_the_gate_by_hand():
    from arm_nbv.planners import FusionConfig, fuse_scores

    u = np.array([0.10, 0.20, 0.05, 0.16])
    g = np.array([1.0, 0.5, 0.9, 0.8])  # [rad]
    np.testing.assert_allclose(fuse_scores(u, g, FusionConfig("product", 1.0)), [0.5, 0.5, 0.225, 0.64])
    np.testing.assert_allclose(fuse_scores(u, g, FusionConfig("product", 2.0)), [0.25, 0.5, 0.0625 * 0.9, 0.64 * 0.8])
    # exponent 0 ranks by the gain alone
    np.testing.assert_allclose(fuse_scores(u, g, FusionConfig("product", 0.0)), g)
    # gate 0.8: 1.0, 0.9 and 0.8 rad are within 80 % of the largest gain; among them 0.16 is the most uncertain
    gated = fuse_scores(u, g, FusionConfig("gate", gate=0.8))
    np.testing.assert_allclose(gated, [1.5, 0.5, 1.25, 1.8])
    assert list(np.argsort(-gated)) == [3, 0, 2, 1]
    with pytest.raises(ConfigError, match="gate"):
        load_planner_config("uncertainty-coverage", fusion={"rule": "gate", "gate": 1.5})


class _FixedUtility:
    """A stand-in for the renderer whose utility is a function of the candidate's azimuth."""

    def __init__(self, utility_of):
        self.utility_of = utility_of
        self.calls = 0

    def encode(self, images, poses, intrinsics, scene_center, scene_radius):
        return len(images)

    def utility(self, encoded, poses, **kwargs):
        self.calls += 1
        d = poses[:, :3, 3] - np.asarray(HEMI.center)
        return np.array([self.utility_of(math.degrees(math.atan2(v[1], v[0]))) for v in d])


def test_uncertainty_coverage_multiplies_utility_and_gain_and_hands_over():
    from arm_nbv.planners import UncertaintyCoveragePlanner, strategy_needs

    col = _collection([_direction(0, 0), _direction(120, 0)])
    azimuths = [60, -100, -60]  # gains 60°, 100°, 60°
    cands = _candidates([view_pose(HEMI, _direction(a, 0)) for a in azimuths])
    renderer = _FixedUtility(lambda az: {60: 0.2, -100: 0.05, -60: 0.1}[round(az)])
    cfg = load_planner_config("uncertainty-coverage")
    planner = make_planner(cfg, HEMI, renderer)
    assert isinstance(planner, UncertaintyCoveragePlanner) and strategy_needs(cfg.strategy) == {"renderer"}
    ranking = planner.select(cands, col, np.random.default_rng(0))
    np.testing.assert_allclose(ranking.scores, [1.0 * 0.6, 0.25 * 1.0, 0.5 * 0.6], atol=1e-9)
    assert ranking.order == (0, 2, 1) and renderer.calls == 1
    # from 2 views on, the gain alone: the -100° candidate, and the network is not run
    handed = make_planner(load_planner_config("uncertainty-coverage", fusion={"handover_views": 2}), HEMI, renderer)
    ranking = handed.select(cands, col, np.random.default_rng(0))
    assert ranking.best == 1 and ranking.score_name == "view_distance_rad" and renderer.calls == 1
    assert strategy_needs("max-view-distance") == frozenset() and strategy_needs("uncertainty") == {"renderer"}
    with pytest.raises(ArmNbvError, match="needs the renderer"):
        make_planner(cfg, HEMI)


def test_probe_error_reduction_weighs_the_angle_taken_off_each_probe_by_its_utility():
    from arm_nbv.planners import probe_directions, probe_gains

    def flat(deg):
        return _direction(deg, 0)

    # one view taken at 0°; probes at 90° (utility 3) and 40° (utility 1); candidates at 80° and 30°
    got = probe_gains(np.stack([flat(80), flat(30)]), np.stack([flat(0)]), np.stack([flat(90), flat(40)]),
                      np.array([3.0, 1.0]))
    # 80°: 90 → 10 (80° off), 40 stays (the candidate is 40° from it, no nearer); 30°: 90 → 60, 40 → 10
    np.testing.assert_allclose(got, np.radians([(3 * 80 + 1 * 0) / 4, (3 * 30 + 1 * 30) / 4]), atol=1e-12)
    probes = probe_directions(HEMI, 200)
    elevations = np.degrees(np.arcsin(probes[:, 2]))
    assert elevations.min() >= HEMI.min_elevation_deg and elevations.max() <= 90.0
    # uniform in area: half the band's area lies below the elevation whose sine is the middle one
    mid = np.degrees(np.arcsin((math.sin(math.radians(HEMI.min_elevation_deg)) + 1) / 2))
    assert np.mean(elevations < mid) == pytest.approx(0.5, abs=0.01)


def test_probe_gains_over_the_nearest_views_take_the_angle_off_their_weighted_mean():
    from arm_nbv.planners import probe_gains

    def flat(deg):
        return _direction(deg, 0)

    taken = np.stack([flat(10), flat(30), flat(50)])  # 10°, 30° and 50° from the probe at 0°
    probe, one = np.stack([flat(0)]), np.ones(1)
    cand = np.stack([flat(20), flat(60)])

    def gains(k, decay=1.0):
        return np.degrees(probe_gains(cand, taken, probe, one, k, decay))

    # the nearest alone: nothing nearer than 10°
    np.testing.assert_allclose(gains(1), [0.0, 0.0], atol=1e-9)
    # mean of 2: (10 + 30) / 2 -> (10 + 20) / 2; the candidate at 60° changes neither
    np.testing.assert_allclose(gains(2), [5.0, 0.0], atol=1e-9)
    # weights 1, 0.5, 0.25: (10 + 15 + 12.5) / 1.75 -> (10 + 10 + 7.5) / 1.75
    np.testing.assert_allclose(gains(3, 0.5), [10.0 / 1.75, 0.0], atol=1e-9)
    # five of three taken: the two missing count as 180°; 20° replaces one of them, 60° too
    np.testing.assert_allclose(gains(5), [(180 - 20) / 5, (180 - 60) / 5], atol=1e-9)
    with pytest.raises(ValueError, match="probe_neighbours"):
        load_planner_config("probe-coverage", fusion={"probe_neighbours": 0})
    with pytest.raises(ValueError, match="neighbour_decay"):
        load_planner_config("probe-coverage", fusion={"neighbour_decay": 0.0})
    # the planner passes them through: with 5 neighbours the nearer candidate of two wins
    col = _collection([flat(10), flat(30), flat(50)])
    planner = make_planner(load_planner_config("probe-coverage", fusion={"probe_neighbours": 5}), HEMI)
    planner.probe_dirs, planner.probe_poses = probe, None
    ranking = planner.select(_candidates([view_pose(HEMI, flat(60)), view_pose(HEMI, flat(20))]), col,
                             np.random.default_rng(0))
    assert ranking.best == 1
    np.testing.assert_allclose(np.degrees(ranking.scores), [24.0, 32.0], atol=1e-9)


def test_elevation_screen_takes_the_highest_of_the_best_by_probe_score_and_by_view_distance():
    col = _collection([_direction(0, 30)])
    # candidates: two low ones 60° and 170° of azimuth away, one high near the view taken, one high far
    dirs = [(60, 25), (170, 20), (10, 75), (120, 60)]
    cands = _candidates([view_pose(HEMI, _direction(a, e)) for a, e in dirs])
    plain = make_planner(load_planner_config("probe-coverage"), HEMI).select(cands, col, np.random.default_rng(0))
    screened = {}
    for k in (1, 2, 4):
        planner = make_planner(load_planner_config("probe-coverage", fusion={"elevation_screen": k}), HEMI)
        screened[k] = planner.select(cands, col, np.random.default_rng(0))
        np.testing.assert_array_equal(screened[k].scores, plain.scores)  # the scores stay the probe scores
    by_probe = list(plain.order)
    by_distance = list(MaxViewDistancePlanner(HEMI).select(cands, col, np.random.default_rng(0)).order)
    for k, ranking in screened.items():
        pool = set(by_probe[:k]) | set(by_distance[:k])
        height = {i: dirs[i][1] for i in pool}
        assert ranking.best == max(pool, key=height.get)
        assert sorted(ranking.order) == [0, 1, 2, 3]
        # after the screened ones, by the probe score
        assert [i for i in ranking.order if i not in pool] == [i for i in by_probe if i not in pool]
    assert screened[4].best == 2  # every candidate screened: the highest of all
    assert by_distance[0] == 1  # the farthest is low: the screen of 1 weighs it against the probe score's best
    with pytest.raises(ValueError, match="elevation_screen"):
        load_planner_config("probe-coverage", fusion={"elevation_screen": 0})


def test_elevation_weight_adds_the_standardised_elevation_to_the_standardised_probe_score():
    col = _collection([_direction(0, 30), _direction(120, 30)])
    dirs = [_direction(a, e) for a, e in ((60, 30), (-120, 40), (0, 80), (200, 15))]
    cands = _candidates([view_pose(HEMI, d) for d in dirs])
    plain = make_planner(load_planner_config("probe-coverage"), HEMI).select(cands, col, np.random.default_rng(0))

    def z(v):
        v = np.asarray(v, float)
        return (v - v.mean()) / v.std()

    height = np.array([d[2] for d in dirs])
    for w in (0.0, 0.5, 3.4):
        got = make_planner(load_planner_config("probe-coverage", fusion={"elevation_weight": w}), HEMI)
        ranking = got.select(cands, col, np.random.default_rng(0))
        np.testing.assert_allclose(ranking.scores, z(plain.scores) + w * z(height), atol=1e-12)
        assert list(ranking.order) == list(np.argsort(-(z(plain.scores) + w * z(height)), kind="stable"))
    assert list(make_planner(load_planner_config("probe-coverage", fusion={"elevation_weight": 0.0}), HEMI)
                .select(cands, col, np.random.default_rng(0)).order) == list(plain.order)  # a monotone change
    assert ranking.best == 2  # weighted 3.4, the view at 80° wins; by the probe score alone it does not
    assert plain.best != 2


def test_probe_coverage_is_uncertainty_probes_with_every_probe_alike_and_no_network():
    from arm_nbv.planners import strategy_needs

    col = _collection([_direction(0, 30), _direction(120, 30)])
    cands = _candidates([view_pose(HEMI, _direction(a, e)) for a, e in ((60, 30), (-120, 40), (0, 80), (200, 15))])
    control = make_planner(load_planner_config("probe-coverage"), HEMI)
    assert strategy_needs("probe-coverage") == frozenset() and control.name == "probe-coverage"
    uniform = make_planner(load_planner_config("uncertainty-probes", fusion={"probe_weights": "uniform"}), HEMI,
                           _FixedUtility(lambda az: 1.0))
    a = control.select(cands, col, np.random.default_rng(0))
    b = uniform.select(cands, col, np.random.default_rng(0))
    assert a.order == b.order and np.array_equal(a.scores, b.scores) and uniform.renderer.calls == 0
    # weighted by a utility that is high only near azimuth 180°, the candidate there wins
    weighted = make_planner(load_planner_config("uncertainty-probes"), HEMI, _FixedUtility(lambda az: 0.0))
    weighted.renderer.utility_of = lambda az: 1.0 if abs(abs(az) - 180) < 40 else 1e-6
    assert weighted.select(cands, col, np.random.default_rng(0)).best == 3


def test_probe_exponent_sharpens_the_probe_weights_towards_the_hardest_probes():
    from arm_nbv.planners import probe_weights

    np.testing.assert_allclose(probe_weights(np.array([0.1, 0.2, 0.4]), 2.0), [1 / 16, 1 / 4, 1.0], rtol=1e-12)
    np.testing.assert_allclose(probe_weights(np.array([0.1, 0.2, 0.4]), 0.0), [1.0, 1.0, 1.0])
    np.testing.assert_allclose(probe_weights(np.array([-0.3, 0.5]), 1.0), [0.0, 1.0])  # negatives count as 0
    np.testing.assert_allclose(probe_weights(np.zeros(3), 4.0), [1.0, 1.0, 1.0])  # nothing to weigh by
    # one view taken at 0°; probes at 90° (utility 1) and 40° (utility 4); candidates at 80° and 30°:
    # 80° takes 80° off the 90° probe and nothing off the 40° one, 30° takes 30° off each;
    # weighted by the utility the 30° candidate wins, with every probe alike (exponent 0) the 80° one
    def flat(deg):
        return _direction(deg, 0)

    from arm_nbv.planners import probe_gains

    cands, taken, probes = np.stack([flat(80), flat(30)]), np.stack([flat(0)]), np.stack([flat(90), flat(40)])
    u = np.array([1.0, 4.0])
    np.testing.assert_allclose(probe_gains(cands, taken, probes, probe_weights(u, 1.0)),
                               np.radians([80 / 5, (30 + 4 * 30) / 5]), atol=1e-12)
    np.testing.assert_allclose(probe_gains(cands, taken, probes, probe_weights(u, 0.0)),
                               np.radians([80 / 2, 60 / 2]), atol=1e-12)
    # a negative exponent weighs the easiest probes most: 1/u for -1, the floor bounds a zero utility
    np.testing.assert_allclose(probe_weights(np.array([0.1, 0.2, 0.4]), -1.0), [4.0, 2.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(probe_weights(np.array([0.0, 0.4]), -1.0), [1e6, 1.0], rtol=1e-12)
    np.testing.assert_allclose(probe_gains(cands, taken, probes, probe_weights(u, -1.0)),
                               np.radians([80 * 1.0 / 1.25, (30 + 0.25 * 30) / 1.25]), atol=1e-12)
    with pytest.raises(ValueError, match="probe_exponent"):
        load_planner_config("uncertainty-probes", fusion={"probe_exponent": float("nan")})


def test_reachable_probe_set_scores_over_the_given_probe_views():
    from arm_nbv.planners import planner_needs, probe_gains
    from arm_nbv.views import view_direction

    config = load_planner_config("probe-coverage", fusion={"probe_set": "reachable"})
    assert planner_needs(config) == frozenset({"reachable_probes"})
    assert planner_needs(load_planner_config("probe-coverage")) == frozenset()
    assert planner_needs(load_planner_config("uncertainty-probes", fusion={"probe_set": "reachable"})) == \
        frozenset({"renderer", "reachable_probes"})
    with pytest.raises(ArmNbvError, match="reachable probe views"):
        make_planner(config, HEMI)
    # every probe on one side (azimuth 150–210°): the candidate there wins, though the one
    # at azimuth -60° is as far from the views taken
    probes = np.stack([view_pose(HEMI, _direction(a, 30)) for a in (150, 170, 190, 210)])
    planner = make_planner(config, HEMI, probe_poses=probes)
    np.testing.assert_allclose(planner.probe_dirs, view_direction(probes, HEMI), atol=1e-12)
    col = _collection([_direction(60, 30), _direction(60, 60)])
    cands = _candidates([view_pose(HEMI, _direction(a, 30)) for a in (-60, 180)])
    ranking = planner.select(cands, col, np.random.default_rng(0))
    assert ranking.best == 1
    expected = probe_gains(view_direction(_poses_of_list(cands), HEMI), view_direction(col.pose_array, HEMI),
                           planner.probe_dirs, np.ones(4))
    np.testing.assert_allclose(ranking.scores, expected, atol=1e-12)
    assert ranking.scores[1] > 2 * ranking.scores[0] > 0


def _poses_of_list(cands):
    return np.stack([c.camera_to_world for c in cands])


def test_per_second_ranks_by_score_over_the_time_a_view_costs():
    from arm_nbv.planners import Ranking, per_second

    # scores 1, 2, 0, 0, nan; moves 0, 3, 1, 0, 0 s; 1 s a view: 1, 0.5, 0, 0 and no score
    ranking = Ranking((3, 1, 0, 2, 4), np.array([1.0, 2.0, 0.0, 0.0, np.nan]), "g")
    got = per_second(ranking, np.array([0.0, 3.0, 1.0, 0.0, 0.0]), 1.0)
    np.testing.assert_allclose(got.scores[:4], [1.0, 0.5, 0.0, 0.0])
    assert got.scores[4] == -np.inf and got.score_name == "g_per_s"
    assert got.order == (0, 1, 3, 2, 4)  # the two zeros keep the ranking's order, the unscored one is last
    # a large cost per view ranks by the score alone again
    assert per_second(ranking, np.array([0.0, 3.0, 1.0, 0.0, 0.0]), 1e9).order[:2] == (1, 0)
    with pytest.raises(ValueError, match="one duration per candidate"):
        per_second(ranking, np.zeros(4), 1.0)
    with pytest.raises(ValueError, match="motion_cost_s"):
        load_planner_config("probe-coverage", motion_cost_s=0.0)
