"""The planner comparison: fixed reachable test views, aggregation, a tiny sweep that
writes the CSV, the table and the plots and resumes without changing anything."""

import json
import math

import numpy as np
import pytest

from arm_nbv.evaluation.planner_comparison import (ALL, aggregate, capture_test_views, evaluation_points,
                                                   final_figures, markdown_table, mission_specs, write_outputs)
from arm_nbv.sweep import MissionSpec, result_path
from tiny_model import save_tiny_model


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A small, randomly initialised renderer: the plumbing under test does not depend on
    what the network learned, and it keeps the sweep quick."""
    return save_tiny_model(tmp_path_factory.mktemp("model") / "tiny.pt", steps=4)


def test_evaluation_points_every_two_views_up_to_the_budget():
    assert evaluation_points(20, 2) == [2, 4, 6, 8, 10, 12, 14, 16, 18, 20]
    assert evaluation_points(5, 2) == [2, 4, 5]
    assert evaluation_points(4, 3) == [2, 4]
    assert evaluation_points(20, 4, start=4) == [4, 8, 12, 16, 20]


def test_test_views_are_reachable_captured_where_the_arm_puts_the_camera_and_seeded():
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_camera_config, load_scene

    robot, scene, camera = Robot("ur5"), load_scene("random:900"), load_camera_config()
    a = capture_test_views(robot, scene, camera, seed=3, count=4, resolution=(12, 16))
    assert a.rgb.shape == (4, 12, 16, 3) and a.rgb.dtype == np.float32 and a.sampled >= 4
    assert 0.0 <= a.rgb.min() and a.rgb.max() <= 1.0 and a.rgb.std() > 0.01  # a real image, not blank
    checker = robot.collision_checker(scene.obstacles)
    h = scene.hemisphere
    for T, q in zip(a.camera_to_world, a.q):
        assert checker.is_valid(q)
        assert np.allclose(robot.camera_pose(q), T, atol=2e-3)  # the image is taken at FK(q)
        assert np.linalg.norm(T[:3, 3] - np.asarray(h.center)) == pytest.approx(h.radius, abs=3e-3)
        to_center = (np.asarray(h.center) - T[:3, 3]) / h.radius
        assert float(to_center @ T[:3, 2]) > 0.999  # looking at the centre
    b = capture_test_views(robot, scene, camera, seed=3, count=4, resolution=(12, 16))
    assert b.digest == a.digest and np.array_equal(a.rgb, b.rgb)
    assert a.arm_mask.shape == (4, 12, 16) and a.arm_mask.dtype == bool  # arm pixels, left out of the metrics
    assert capture_test_views(robot, scene, camera, seed=4, count=4, resolution=(12, 16)).digest != a.digest


def _fake_results(tmp_path):
    """Result files with known numbers: PSNR = 20 + planner offset + n + test view."""
    specs = [MissionSpec(o, "ur5", p, s, 4, {"k": 1}) for o in ("a", "b") for p in ("uncertainty", "random")
             for s in (0, 1)]
    offset = {"uncertainty": 2.0, "random": 0.0}
    for spec in specs:
        res = {"n_views": [2, 4], "test_views_sha": f"{spec.object}{spec.seed}",
               "psnr": [[20 + offset[spec.planner] + n + t + (spec.object == "b") for t in range(3)] for n in (2, 4)],
               "ssim": [[0.5 + 0.01 * n] * 3 for n in (2, 4)]}
        record = {"id": spec.id, "spec": spec.to_dict(), "status": "ok", "result": res}
        path = result_path(tmp_path, spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record))
    return specs


def test_aggregation_statistics_match_the_numbers_written(tmp_path):
    specs = _fake_results(tmp_path)
    missing = MissionSpec("c", "ur5", "random", 0, 4, {"k": 1})
    comp = aggregate(specs + [missing], tmp_path)
    assert comp.points == [2, 4] and comp.groups == ["a", "b", "c"] and len(comp.rows) == 8 * 2 * 3
    mean, std, ssim_mean, _, count, missions = comp.stats["a"]["uncertainty"][4]
    assert mean == pytest.approx(20 + 2 + 4 + 1) and std == pytest.approx(np.std([0, 1, 2, 0, 1, 2]))
    assert ssim_mean == pytest.approx(0.54) and count == 6 and missions == 2
    assert comp.stats[ALL]["random"][2][0] == pytest.approx(np.mean([22, 23, 24, 23, 24, 25]))
    figures = final_figures(comp)
    assert figures["psnr_uncertainty"] == pytest.approx((27 + 28) / 2)
    assert figures["psnr_random"] == pytest.approx((25 + 26) / 2) and figures["ssim_random"] == pytest.approx(0.54)
    assert [f["object"] for f in comp.failures] == ["c"] and comp.failures[0]["error"] == "not run"
    text = markdown_table(comp, {"seeds": 2})
    assert "| a | uncertainty | 2 | 27.00 ± 0.82 | 0.540 ± 0.000 |" in text and "1 missions failed" in text
    # planners of one seed evaluated on different test views: refused
    bad = json.loads(result_path(tmp_path, specs[0]).read_text())
    bad["result"]["test_views_sha"] = "other"
    result_path(tmp_path, specs[0]).write_text(json.dumps(bad))
    from arm_nbv.errors import ArmNbvError

    with pytest.raises(ArmNbvError, match="different test views"):
        aggregate(specs, tmp_path)


def test_a_test_view_without_ssim_is_left_out_of_the_ssim_means_only(tmp_path):
    # a view whose free pixels hold no whole SSIM window has a PSNR but no SSIM
    specs = _fake_results(tmp_path)
    spec = next(s for s in specs if (s.object, s.planner, s.seed) == ("a", "uncertainty", 0))
    record = json.loads(result_path(tmp_path, spec).read_text())
    record["result"]["ssim"][1] = [float("nan"), 0.9, 0.6]
    result_path(tmp_path, spec).write_text(json.dumps(record))
    comp = aggregate(specs, tmp_path)
    psnr, _, ssim, _, count, _ = comp.stats["a"]["uncertainty"][4]
    assert ssim == pytest.approx(np.mean([0.9, 0.6, 0.54, 0.54, 0.54])) and count == 6
    assert psnr == pytest.approx(20 + 2 + 4 + 1)  # every view still has its PSNR
    assert comp.per_mission[("a", "ur5", 0)]["uncertainty"][4][1] == pytest.approx(0.75)
    assert math.isfinite(final_figures(comp)["ssim_uncertainty"])


def test_outputs_are_rewritten_only_when_they_change(tmp_path):
    specs = _fake_results(tmp_path / "results")
    comp = aggregate(specs, tmp_path / "results")
    paths = write_outputs(comp, tmp_path, {"seeds": 2})
    assert {"csv", "table", "plot:a", "plot:b", f"plot:{ALL}"} <= set(paths)
    stamps = {k: p.stat().st_mtime_ns for k, p in paths.items()}
    write_outputs(aggregate(specs, tmp_path / "results"), tmp_path, {"seeds": 2})
    assert {k: p.stat().st_mtime_ns for k, p in paths.items()} == stamps
    lines = paths["csv"].read_text().splitlines()
    assert lines[0] == "object,robot,planner,seed,n_views,test_view,psnr,ssim" and len(lines) == 1 + 48


@pytest.mark.slow
def test_tiny_sweep_writes_csv_table_plots_and_resumes_without_changes(tmp_path, tiny_model, capsys):
    from arm_nbv.cli import main

    out = tmp_path / "eval"
    argv = ["eval", "planners", "--objects", "random:900,random:901", "--seeds", "2", "--budget", "4",
            "--test-views", "3", "--resolution", "16", "16", "--candidates", "8", "--model", tiny_model,
            "--out", str(out), "--processes", "2"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    figures = json.loads(text.strip().splitlines()[-1])
    for planner in ("uncertainty", "max_view_distance", "random"):
        assert math.isfinite(figures[f"psnr_{planner}"]) and 0 < figures[f"ssim_{planner}"] <= 1
    assert figures["missions"] == 12 and figures["failed"] == 0 and figures["views"] == 4
    rows = (out / "measurements.csv").read_text().splitlines()
    assert len(rows) == 1 + 12 * 2 * 3  # missions × evaluation points (2, 4) × test views
    table = (out / "table.md").read_text()
    assert all(p in table for p in ("uncertainty", "max-view-distance", "random", "random:901"))
    plots = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert plots == ["all_objects.png", "paired.png", "random_900.png", "random_901.png"]
    for planner in ("uncertainty", "random"):  # paired against max-view-distance, the default reference
        assert figures[f"pairs_{planner}"] == 4 and 0 <= figures[f"dpsnr_wins_{planner}"] <= 4
        assert figures[f"dpsnr_lo_{planner}"] <= figures[f"dpsnr_{planner}"] <= figures[f"dpsnr_hi_{planner}"]
        assert -1 <= figures[f"dcov_{planner}"] <= 1 and 0 < figures[f"cov_{planner}"] <= 1
    results = sorted((out / "results").glob("*.json"))
    assert len(results) == 12
    records = [json.loads(p.read_text()) for p in results]
    shas = {}
    for r in records:
        assert r["status"] == "ok" and len(r["result"]["collected_camera_to_world"]) == 4
        key = (r["spec"]["object"], r["spec"]["seed"])
        shas.setdefault(key, set()).add(r["result"]["test_views_sha"])
    assert all(len(s) == 1 for s in shas.values())  # every planner saw the same test views
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file() and "runs" not in p.parts}
    assert main(argv) == 0
    again = capsys.readouterr().out
    assert "12 already done, 0 ran" in again and again.strip().splitlines()[-1] == text.strip().splitlines()[-1]
    after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file() and "runs" not in p.parts}
    assert after == before


def test_the_offline_fields_seeds_are_not_the_missions_seeds():
    specs = mission_specs(["car"], ["ur5"], ["random", "max-view-distance"], [0, 1, 2], 4, offline_field=True,
                          field_seeds=1)
    assert sorted((s.planner, s.seed) for s in specs) == [(p, k) for p in ("max-view-distance", "random")
                                                          for k in (0, 1, 2)]
    assert all(s.settings_dict["offline_field"]["seeds"] == [0] for s in specs)
    (one,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4, offline_field=True)
    assert one.settings_dict["offline_field"]["seeds"] == [0, 1]


def test_an_edited_planner_preset_gets_new_mission_ids_and_a_comment_does_not(tmp_path):
    from pathlib import Path

    import arm_nbv

    shipped = (Path(arm_nbv.__file__).resolve().parents[1] / "planners" / "probe-coverage.yaml").read_text()
    same, edited = tmp_path / "same.yaml", tmp_path / "edited.yaml"
    same.write_text("# another comment\n" + shipped)
    edited.write_text(shipped.replace("candidates: 50", "candidates: 40"))
    assert "candidates: 40" in edited.read_text()

    def spec_of(planner):
        (spec,) = mission_specs(["car"], ["ur5"], [planner], [0], 4)
        return spec

    base, renamed, changed = spec_of("probe-coverage"), spec_of(str(same)), spec_of(str(edited))
    assert base.settings_dict["planner_sha"] == renamed.settings_dict["planner_sha"]
    assert changed.settings_dict["planner_sha"] != base.settings_dict["planner_sha"]
    # the same file, edited between two sweeps: the missions of the second are new ones
    preset = tmp_path / "mine.yaml"
    preset.write_text(shipped)
    before = spec_of(str(preset)).id
    preset.write_text(shipped.replace("candidates: 50", "candidates: 40"))
    assert spec_of(str(preset)).id != before


def test_mission_specs_refuse_a_missing_model(tmp_path):
    from arm_nbv.errors import ArmNbvError

    with pytest.raises(ArmNbvError, match="no such model checkpoint"):
        mission_specs(["car"], ["ur5"], ["random"], [0], 4, model=str(tmp_path / "nope.pt"))


DELTA = {("a", 0): 1.0, ("a", 1): 0.5, ("b", 0): -0.5, ("b", 1): 2.0}
"""The PSNR lead [dB] of ``fancy`` over the reference, per object × seed pair, after the initial views."""


def _paired_results(tmp_path):
    specs = [MissionSpec(o, "ur5", p, s, 6, {"k": 2}) for o in ("a", "b") for p in ("max-view-distance", "fancy")
             for s in (0, 1)]
    for spec in specs:
        lead = spec.planner == "fancy"
        delta = DELTA[(spec.object, spec.seed)] if lead else 0.0
        res = {"n_views": [2, 4, 6], "test_views_sha": f"{spec.object}{spec.seed}",
               "psnr": [[20 + n + t + (delta if n > 2 else 0.0) for t in range(3)] for n in (2, 4, 6)],
               "ssim": [[0.5 + 0.01 * n + (0.002 * delta if n > 2 else 0.0)] * 3 for n in (2, 4, 6)],
               "coverage": [0.1 * n + (0.01 if lead and n > 2 else 0.0) for n in (2, 4, 6)],
               "plan_step_median_s": 0.5 if lead else 0.01}
        path = result_path(tmp_path, spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"id": spec.id, "spec": spec.to_dict(), "status": "ok", "result": res}))
    return specs


def test_paired_differences_against_the_reference_match_the_pairs_written(tmp_path):
    from scipy import stats

    from arm_nbv.evaluation.planner_comparison import paired_against, paired_figures

    specs = _paired_results(tmp_path)
    comp = aggregate(specs, tmp_path)
    paired = paired_against(comp, "max-view-distance")
    assert list(paired) == ["fancy"]
    d = np.array(list(DELTA.values()))
    se = d.std(ddof=1) / 2
    at4 = paired["fancy"]["psnr"][4]
    assert (at4.pairs, at4.wins) == (4, 3) and at4.mean == pytest.approx(0.75) and at4.se == pytest.approx(se)
    assert at4.lo == pytest.approx(0.75 - stats.t.ppf(0.975, 3) * se)
    assert paired["fancy"]["psnr"][2].mean == 0.0 and paired["fancy"]["psnr"][2].wins == 0  # the same initial views
    assert paired["fancy"]["psnr"]["mission"].mean == pytest.approx(0.75)  # the mission: 4 and 6 views
    assert paired["fancy"]["ssim"][6].mean == pytest.approx(0.002 * 0.75)
    assert paired["fancy"]["cov"][6].mean == pytest.approx(0.01) and paired["fancy"]["cov"][6].wins == 4
    figures = paired_figures(paired, 6)
    assert figures["dpsnr_fancy"] == pytest.approx(0.75) and figures["dpsnr_se_fancy"] == pytest.approx(se)
    assert figures["dpsnr_lo_fancy"] == pytest.approx(at4.lo) and figures["dpsnr_mean_fancy"] == pytest.approx(0.75)
    assert figures["dpsnr_mean_lo_fancy"] == pytest.approx(at4.lo) and figures["dcov_fancy"] == pytest.approx(0.01)
    assert figures["dssim_fancy"] == pytest.approx(0.0015)
    final = final_figures(comp)
    assert final["cov_fancy"] == pytest.approx(0.61) and final["plan_step_s_fancy"] == 0.5
    text = markdown_table(comp, {"seeds": 2}, "max-view-distance")
    assert "Paired against `max-view-distance`" in text
    half = stats.t.ppf(0.975, 3) * se
    assert f"| fancy | +0.75 [{0.75 - half:+.2f}, {0.75 + half:+.2f}] (3/4) |" in text
    paths = write_outputs(comp, tmp_path / "out", {"seeds": 2}, "max-view-distance")
    assert paths["plot:paired"].read_bytes()[:4] == b"\x89PNG"
    lines = paths["missions"].read_text().splitlines()
    assert lines[0] == "object,robot,planner,seed,n_views,psnr_mean,ssim_mean,coverage" and len(lines) == 1 + 8 * 3
    assert "a,ur5,fancy,0,4,26.0000,0.54200,0.41000" in lines  # 20 + 4 + mean(0, 1, 2) + 1.0


def test_unknown_protocol_and_reference_list_the_known_ones(capsys):
    from arm_nbv.cli import main

    assert main(["eval", "planners", "--protocol", "huge"]) == 2
    err = capsys.readouterr().err
    assert "unknown protocol 'huge'" in err and "paper, quick, standard" in err
    assert main(["eval", "planners", "--protocol", "quick", "--reference", "random"]) == 2
    err = capsys.readouterr().err
    assert "unknown reference 'random'" in err and "max-view-distance-paper" in err


def test_an_object_range_stands_for_every_random_object_in_it(capsys):
    from arm_nbv.cli import main
    from arm_nbv.evaluation.planner_comparison import expand_objects

    assert expand_objects(["random:950..952", "car", "random:7..7"]) == \
        ["random:950", "random:951", "random:952", "car", "random:007"]
    assert len(expand_objects(["held-out"])) == 100 and expand_objects(["random:950"]) == ["random:950"]
    assert main(["eval", "planners", "--objects", "random:960..950", "--planners", "random"]) == 2
    err = capsys.readouterr().err.strip()
    assert "object range 'random:960..950' runs backwards" in err and "random:950..960" in err
    assert len(err.splitlines()) == 1


def test_the_standard_protocol_holds_forty_held_out_pairs_at_budget_twenty():
    from arm_nbv.evaluation.planner_comparison import PROTOCOLS

    p = PROTOCOLS["standard"]
    held_out = [o for o in p.objects if o.startswith("random:")]
    assert len(p.objects) * p.seeds >= 40 and p.budget == 20 and {"car", "indoor"} <= set(p.objects)
    assert all(900 <= int(o.split(":")[1]) <= 949 for o in held_out)
    assert "max-view-distance" in p.planners and "max-view-distance-paper" in p.planners
    assert evaluation_points(p.budget, p.eval_every, start=p.eval_from)[-1] == 20


def test_the_judge_can_leave_the_arm_out_of_the_references_and_the_missions_say_so():
    from arm_nbv.evaluation.planner_comparison import draw_test_views, evaluate_collection
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_camera_config, load_scene
    from arm_nbv.sim import World

    robot, scene, camera = Robot("ur5"), load_scene("random:900"), load_camera_config()
    test = capture_test_views(robot, scene, camera, seed=3, count=4, resolution=(16, 16))
    chosen, _ = draw_test_views(robot, scene, seed=5, count=4)
    with World(robot, scene, camera=camera, noise_std=0.0, seed=0) as world:
        caps = []
        for v in chosen:
            world.set_configuration(v.q)
            caps.append(world.capture())
    images = np.stack([c.rgb for c in caps]).astype(np.float32)
    poses = np.stack([c.camera_to_world for c in caps])
    renderer = Renderer(load_model())

    def judge(hidden=None):
        return evaluate_collection(renderer, images, poses, camera.intrinsics, scene.hemisphere, test, [4], 3,
                                   hidden=hidden)

    plain = judge()
    assert judge(np.zeros(images.shape[:3], bool)) == plain  # nothing hidden: the same judge
    half = np.zeros(images.shape[:3], bool)
    half[:, : images.shape[1] // 2] = True
    assert not np.allclose(judge(half)["psnr"], plain["psnr"], atol=1e-3)  # the masks reach the renders

    (a,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4)
    (b,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4, references_without_arm=True)
    assert "references_without_arm" not in a.settings_dict and b.settings_dict["references_without_arm"] is True
    assert a.id != b.id  # results judged otherwise are never reused
