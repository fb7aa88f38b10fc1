"""``arm-nbv run`` end to end: the run directory, safe executed motion, reached views,
repeatability, resume after an interruption, clear errors; and the recorder/export pieces."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import step_records
from arm_nbv import cli
from arm_nbv.export import OPENCV_TO_OPENGL, transforms_json
from arm_nbv.camera import Intrinsics
from arm_nbv.recorder import MASK_ARM, MASK_OBJECT, MASK_REST, RunRecorder, quantize, read_image, read_mask
from arm_nbv.records import vector

BUDGET = 4
MODEL: str | None = os.environ.get("ARM_NBV_TEST_MODEL")  # None: the shipped model

SMALL = """\
strategy: uncertainty
initial_views: 2
budget: 4
candidates: 8
max_angle_deg: 60.0
max_references: 3
resolution: [16, 16]
rays_per_view: 36
prescreen_rays: 9
refine_top: 4
map_resolution: [12, 12]
max_samples: 40
motion_attempts: 5
"""


def _run(out: Path, *extra: str, planner: Path) -> int:
    argv = ["run", "--robot", "ur5", "--object", "car", "--planner", str(planner), "--seed", "3", "--out", str(out),
            "--noise-std", "0.01", "--no-progress", *extra]  # with camera noise: seeded per step too
    if MODEL is not None:
        argv += ["--model", MODEL]
    return cli.main(argv)


def _steps(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def planner_yaml(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("planner") / "small.yaml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, planner_yaml) -> Path:
    out = tmp_path_factory.mktemp("runs") / "full"
    assert _run(out, planner=planner_yaml) == 0
    return out


def test_run_writes_every_artefact(full_run: Path):
    import imageio.v2 as imageio
    import yaml

    d = full_run
    cfg = yaml.safe_load((d / "config.yaml").read_text())
    assert cfg["mission"]["robot"] == "ur5" and cfg["mission"]["object"] == "car" and cfg["mission"]["seed"] == 3
    assert cfg["mission"]["planner"]["budget"] == BUDGET and cfg["motion"] and cfg["camera"]["width"] > 0
    steps = _steps(d)
    assert [s["step"] for s in steps] == list(range(BUDGET))
    assert [s["kind"] for s in steps] == ["initial", "initial", "planned", "planned"]
    for k, s in enumerate(steps):
        for key in ("image", "depth", "mask", "trajectory", "third_person"):
            assert (d / s[key]).is_file(), key
        mask = read_mask(d / s["mask"])  # 0 arm, 128 the rest, 255 object
        assert mask.shape == (cfg["camera"]["height"], cfg["camera"]["width"]) and set(np.unique(mask)) <= {0, 128, 255}
        assert (mask == 255).mean() > 0.02 and s["arm_fraction"] == pytest.approx((mask == 0).mean())
        img = read_image(d / s["image"])
        assert img.shape == (cfg["camera"]["height"], cfg["camera"]["width"], 3) and img.std() > 0.01
        assert set(s["timings"]) >= {"sample_s", "reach_s", "score_s", "motion_s", "execute_s", "plan_step_s"}
        assert s["n_reachable"] >= 1 and len(s["candidates"]) == s["n_sampled"]
        assert sum(s["reasons"].values()) == s["n_sampled"]
        if k >= 1:  # the chosen view's predicted uncertainty, from the images before it
            u = np.load(d / s["uncertainty"])
            assert u.shape == (12, 12) and np.all((u >= 0) & (u <= 0.25))
    # planned steps ranked by utility, the choice is the best one that could be reached
    for s in steps[2:]:
        assert s["score_name"] == "utility"
        scores = {c["index"]: c["score"] for c in s["candidates"] if c["reason"] == "REACHABLE" and c["score"] is not None}
        ranked = [scores[i] for i in s["ranking"]]
        fine, coarse = ranked[:4], ranked[4:]  # the pre-screen's 4 best, re-scored finely, come first
        assert fine == sorted(fine, reverse=True) and coarse == sorted(coarse, reverse=True)
        assert s["choice"]["candidate"] == s["ranking"][s["choice"]["rank"]]
        assert s["choice"]["utility"] == pytest.approx(scores[s["choice"]["candidate"]])
    # transforms.json: every image, OpenGL axes
    tj = json.loads((d / "transforms.json").read_text())
    assert len(tj["frames"]) == BUDGET and tj["w"] == cfg["camera"]["width"]
    for f, s in zip(tj["frames"], steps):
        assert f["file_path"] == s["image"] and (d / f["file_path"]).is_file()
        assert f["mask_path"] == s["mask"] and (d / f["mask_path"]).is_file()
        np.testing.assert_allclose(f["transform_matrix"], np.asarray(s["camera_to_world"]) @ OPENCV_TO_OPENGL)
    assert imageio.imread(d / "summary.png").ndim == 3
    gif = imageio.mimread(d / "mission.gif")
    assert len(gif) == BUDGET * 9  # eight frames along each motion, then the view


def test_each_line_of_a_run_reads_as_a_step_record_and_writes_back_the_same_bytes(full_run: Path):
    from arm_nbv.mission import PLAN_STAGES
    from arm_nbv.recorder import step_line

    lines = (full_run / "steps.jsonl").read_text().splitlines()
    steps = RunRecorder(full_run, create=False).read_steps()
    assert [step_line(s) for s in steps] == lines
    for s in steps:
        assert s.motion.attempts[-1].execution.ok and s.motion.attempts[-1].execution.status == "SUCCESS"
        assert s.timings.plan_step_s == pytest.approx(sum(s.timings.stage(st) for st in PLAN_STAGES), abs=1e-12)
        assert s.choice.candidate == s.ranking[s.choice.rank] and len(s.candidates) == s.n_sampled


def test_every_executed_trajectory_passed_the_check_and_touched_nothing(full_run: Path):
    from arm_nbv import motion
    from arm_nbv.robot import Robot
    from arm_nbv.scene import load_scene

    robot = Robot("ur5")
    obstacles = load_scene("car").obstacles
    for s in _steps(full_run):
        last = s["motion"]["attempts"][-1]
        assert last["status"] == "SUCCESS" and last["check"]["ok"]
        assert last["execution"]["ok"] and last["execution"]["n_contacts"] == 0
        traj = motion.Trajectory.load(full_run / s["trajectory"])
        np.testing.assert_allclose(traj.q_start, s["q_start"], atol=1e-9)
        np.testing.assert_allclose(traj.q_end, s["q_final"], atol=1e-6)
        report = motion.check(traj, robot, obstacles)  # re-checked from disk, independently of the run
        assert report.ok, report.summary()


def test_the_chosen_view_was_reachable_and_reached(full_run: Path):
    from arm_nbv.geometry import angle_between_rotations
    from arm_nbv.robot import Robot

    robot = Robot("ur5")
    for s in _steps(full_run):
        chosen = next(c for c in s["candidates"] if c["index"] == s["choice"]["candidate"])
        assert chosen["reason"] == "REACHABLE"
        target = np.asarray(s["choice"]["camera_to_world"])
        taken = np.asarray(s["camera_to_world"])
        assert np.linalg.norm(taken[:3, 3] - target[:3, 3]) < 5e-3
        assert angle_between_rotations(taken[:3, :3], target[:3, :3]) < 0.02
        assert s["reached"]
        # the simulator's camera is where the model's forward kinematics puts it
        np.testing.assert_allclose(robot.camera_pose(s["q_final"]), taken, atol=1e-4)


def test_same_seed_same_views(tmp_path: Path, full_run: Path, planner_yaml: Path):
    assert _run(tmp_path / "again", "--no-gif", "--no-summary", planner=planner_yaml) == 0
    a, b = _steps(full_run), _steps(tmp_path / "again")
    assert [s["choice"]["candidate"] for s in a] == [s["choice"]["candidate"] for s in b]
    for sa, sb in zip(a, b):
        np.testing.assert_allclose(sa["camera_to_world"], sb["camera_to_world"], atol=1e-9)
        np.testing.assert_allclose(sa["q_final"], sb["q_final"], atol=1e-9)
    np.testing.assert_array_equal(read_image(full_run / a[-1]["image"]), read_image(tmp_path / "again" / b[-1]["image"]))


def test_resume_after_an_interruption_ends_like_an_uninterrupted_run(tmp_path: Path, full_run: Path,
                                                                     planner_yaml: Path, monkeypatch, capsys):
    from arm_nbv import mission

    out = tmp_path / "cut"
    real_step = mission.Mission.step
    calls = {"n": 0}

    def interrupted_step(self):  # Ctrl-C during the third view
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(mission.Mission, "step", interrupted_step)
    assert _run(out, planner=planner_yaml) == 130
    assert "--resume" in capsys.readouterr().err
    monkeypatch.setattr(mission.Mission, "step", real_step)
    assert len(_steps(out)) == 2 and not (out / "summary.png").exists()
    with open(out / "steps.jsonl", "a") as f:  # and a torn line, as if killed while appending
        f.write('{"step": 2, "kind": "pla')
    assert cli.main(["run", "--resume", str(out), "--no-progress"]) == 0
    a, b = _steps(full_run), _steps(out)
    assert len(b) == BUDGET
    assert [s["choice"]["candidate"] for s in a] == [s["choice"]["candidate"] for s in b]
    for sa, sb in zip(a, b):
        np.testing.assert_allclose(sa["camera_to_world"], sb["camera_to_world"], atol=1e-9)
        assert sa["choice"]["utility"] == sb["choice"]["utility"] or (sa["choice"]["utility"] is None is sb["choice"]["utility"])
    assert (out / "summary.png").is_file() and (out / "mission.gif").is_file()


def test_unknown_names_list_the_known_ones(tmp_path: Path, capsys):
    for flag, value, known in (("--robot", "ur55", "ur5"), ("--object", "carr", "teddy"), ("--planner", "greedy", "max-view-distance")):
        assert cli.main(["run", flag, value, "--out", str(tmp_path / flag.strip("-")), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert value in err and known in err, err
        assert not (tmp_path / flag.strip("-")).exists()  # nothing written for a bad request


def test_refuses_to_overwrite_a_run(full_run: Path, capsys):
    assert cli.main(["run", "--out", str(full_run), "--no-progress"]) == 2
    assert "--resume" in capsys.readouterr().err


def test_help_names_every_option(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = capsys.readouterr().out
    for opt in ("--robot", "--object", "--planner", "--budget", "--candidates", "--seed", "--out", "--gui", "--device",
                "--resume", "--model", "--execution", "--object-up", "--object-size", "--max-arm-fraction",
                "--max-arm-image-fraction"):
        assert opt in text


# ----------------------------------------------------------------------- pieces
def test_transforms_json_uses_opengl_axes_and_centres_the_object_for_instant_ngp():
    K = Intrinsics.from_fov(40, 30, 50.0)
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.2, 0.3]
    doc = transforms_json(K, [{"file_path": "images/000.png", "camera_to_world": T}], object_center=(0.5, 0, 0.1),
                          object_radius=0.1)
    M = np.asarray(doc["frames"][0]["transform_matrix"])
    # OpenGL camera: looks along −z, y up: the OpenCV forward axis is −z of the exported pose
    np.testing.assert_allclose(M[:3, 2], -T[:3, 2])
    np.testing.assert_allclose(M[:3, 1], -T[:3, 1])
    np.testing.assert_allclose(M[:3, 0], T[:3, 0])
    np.testing.assert_allclose(M[:3, 3], T[:3, 3])
    assert doc["fl_x"] == pytest.approx(K.fx) and doc["w"] == 40 and doc["h"] == 30
    assert doc["camera_angle_x"] == pytest.approx(2 * math.atan(20 / K.fx))
    c = np.array([0.5, 0, 0.1]) * doc["scale"] + np.asarray(doc["offset"])
    np.testing.assert_allclose(c, [0.5, 0.5, 0.5])
    assert 0.1 * doc["scale"] == pytest.approx(0.4)


def test_masks_are_nerfstudio_masks_zero_on_the_arm(tmp_path: Path):
    obj = np.zeros((6, 8), bool)
    arm = np.zeros((6, 8), bool)
    obj[1:3, 1:4] = True
    arm[4:, 5:] = True
    rel = RunRecorder(tmp_path).write_mask(7, obj, arm)
    assert rel == "masks/007.png"
    m = read_mask(tmp_path / rel)
    assert m.dtype == np.uint8 and m.ndim == 2  # one channel, as nerfstudio wants
    np.testing.assert_array_equal(m == MASK_ARM, arm)
    np.testing.assert_array_equal(m == MASK_OBJECT, obj)
    assert ((m == MASK_REST) == (~obj & ~arm)).all()
    # nerfstudio trains on mask != 0: everything but the arm
    np.testing.assert_array_equal(m.astype(bool), ~arm)
    K = Intrinsics.from_fov(8, 6, 50.0)
    doc = transforms_json(K, [{"file_path": "images/007.png", "mask_path": rel, "camera_to_world": np.eye(4)},
                              {"file_path": "images/008.png", "camera_to_world": np.eye(4)}])
    assert doc["frames"][0]["mask_path"] == rel and "mask_path" not in doc["frames"][1]


def test_recorder_repairs_a_torn_last_line_and_images_round_trip(tmp_path: Path):
    rec = RunRecorder(tmp_path)
    rng = np.random.default_rng(0)
    img = rng.random((5, 7, 3)).astype(np.float32)
    path = rec.write_image(0, img)
    np.testing.assert_array_equal(read_image(tmp_path / path), quantize(img))
    rec.append_step(step_records.step(0, q_final=vector(np.arange(6))))
    rec.append_step(step_records.step(1))
    size = (tmp_path / "steps.jsonl").stat().st_size
    with open(tmp_path / "steps.jsonl", "a") as f:
        f.write('{"step": 2')
    assert [s.step for s in rec.read_steps()] == [0, 1]
    assert (tmp_path / "steps.jsonl").stat().st_size > size  # read alone does not touch the file
    assert [s.step for s in rec.read_steps(repair=True)] == [0, 1]
    assert (tmp_path / "steps.jsonl").stat().st_size == size
    rec.append_step(step_records.step(2))
    assert [s.step for s in rec.read_steps()] == [0, 1, 2]
    assert rec.read_steps()[0].q_final == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    depth = np.array([[0.5, 1.2345], [np.nan, 3.0]])
    from arm_nbv.recorder import read_depth

    np.testing.assert_allclose(read_depth(tmp_path / rec.write_depth(0, depth)), [[0.5, 1.234], [0.0, 3.0]], atol=1e-3)
    assert not list(tmp_path.rglob("*.tmp"))  # no temporary file left behind


def test_the_readme_scorer_example_runs_on_a_run_directory(full_run: Path, capsys):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Using the scorer"):]
    code = section[section.index("```python") + len("```python"):]
    code = code[: code.index("```")]
    assert 'run = "runs/demo"' in code
    code = code.replace('run = "runs/demo"', f"run = {str(full_run)!r}")
    if MODEL is not None:
        code = code.replace('ReachableViewScorer("ur5", ', f'ReachableViewScorer("ur5", model={MODEL!r}, ')
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    result = namespace["result"]
    assert result.n_reachable > 0 and len(result.views) == 50
    assert result.best.reachable and "reachable" in capsys.readouterr().out


def test_max_arm_fraction_drops_the_views_where_the_arm_hides_the_object(tmp_path: Path):
    planner = tmp_path / "masked.yaml"
    planner.write_text(SMALL.replace("budget: 4", "budget: 3") + "max_arm_fraction: 0.0\n")
    out = tmp_path / "run"
    assert _run(out, "--no-gif", "--no-summary", "--max-arm-image-fraction", "0.0", planner=planner) == 0
    for s in _steps(out):
        seen = {c["index"]: (c["arm_hidden"], c["arm_in_image"]) for c in s["candidates"] if "arm_hidden" in c}
        assert seen and set(seen) <= {c["index"] for c in s["candidates"] if c["reason"] == "REACHABLE"}
        free = [i for i, (h, a) in seen.items() if h <= 0.0 and a <= 0.0]
        kept = free or [min(seen, key=seen.get)]
        # the choice is among the views without the arm, or the least covered one when none is
        assert s["choice"]["candidate"] in kept and set(s["ranking"]) <= set(kept)
        if free:  # the estimate held: (next to) no arm in the captured image
            assert s["arm_fraction"] <= 0.01


def test_a_step_that_cannot_take_a_view_fails_clearly_and_keeps_the_run(tmp_path: Path, planner_yaml: Path, capsys):
    far = tmp_path / "far.yaml"  # the duck 2.5 m in front of a UR5 (reach ~0.85 m): no view is reachable
    far.write_text("objects:\n  - source: pybullet_data:duck_vhacd.urdf\nobject_xy: [2.5, 0.0]\ntable: null\n")
    out = tmp_path / "run"
    argv = ["run", "--object", str(far), "--planner", str(planner_yaml), "--out", str(out), "--no-progress"]
    assert cli.main(argv + ([] if MODEL is None else ["--model", MODEL])) == 2
    err = capsys.readouterr().err
    assert "step 0" in err and "reachable" in err and f"--resume {out}" in err
    assert (out / "config.yaml").is_file() and RunRecorder(out).read_steps() == []


def test_no_path_to_the_best_view_takes_the_next_ranked_one(tmp_path: Path, planner_yaml: Path, monkeypatch):
    """The planner's verdict for the winner of step 2 is forced to NO_PATH (as if OMPL ran out
    of time); every other call is the real planner."""
    from arm_nbv import mission, motion

    real_plan = motion.plan
    refused = []

    def plan(robot, q_start, q_goal, *args, **kwargs):
        if len(calls) == 2 and not refused:  # the third step's first attempt
            refused.append(np.asarray(q_goal))
            return motion.PlanResult(motion.PlanStatus.NO_PATH, np.zeros((0, robot.nq)), 1.0, 0.0, "refused in a test")
        return real_plan(robot, q_start, q_goal, *args, **kwargs)

    calls = []
    real_step = mission.Mission.step

    def step(self):
        out = real_step(self)
        calls.append(out)
        return out

    monkeypatch.setattr(motion, "plan", plan)
    monkeypatch.setattr(mission.Mission, "step", step)
    assert _run(tmp_path / "run", "--budget", "3", "--no-gif", "--no-summary", planner=planner_yaml) == 0
    s = _steps(tmp_path / "run")[2]
    first, second = s["motion"]["attempts"][:2]
    assert first["status"] == "NO_PATH" and first["rank"] == 0 and first["candidate"] == s["ranking"][0]
    assert second["status"] == "SUCCESS" and second["rank"] == 1
    assert s["choice"]["rank"] == 1 and s["choice"]["candidate"] == s["ranking"][1] and s["reached"]
    np.testing.assert_allclose(refused[0], next(c["q"] for c in s["candidates"] if c["index"] == s["ranking"][0]))


def test_bench_mission_prints_a_table_then_its_figures_as_the_last_line(capsys):
    argv = ["bench", "mission", "--budget", "3", "--candidates", "6", "--threads", "1"]
    assert cli.main(argv + ([] if MODEL is None else ["--model", MODEL])) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    assert {"plan_step_s", "mission_s", "reached_fraction", "sample_s", "reach_s", "score_s", "motion_s"} <= set(figures)
    assert figures["views"] == 3 and figures["planned_views"] == 1 and figures["reached_fraction"] == 1.0
    assert 0 < figures["plan_step_s"] < figures["mission_s"] and figures["mission_cpu_s"] > 0
    assert figures["plan_step_s"] == pytest.approx(sum(figures[f"{s}_s"] for s in ("sample", "reach", "score", "motion")),
                                                   rel=1e-3, abs=1e-5)
    assert any(line.startswith("plan_step") for line in lines[:-1])  # the table came first


def test_a_step_without_executable_path_says_why_each_attempt_failed():
    import dataclasses

    from arm_nbv.records import TrajectoryCheck

    no_path = dataclasses.replace(step_records.NO_PATH, candidate=1)
    assert no_path.failure == "candidate 1: planning NO_PATH"
    planned = dataclasses.replace(step_records.EXECUTED, candidate=3, execution=None)
    bad_check = dataclasses.replace(planned, check=TrajectoryCheck(ok=False, summary="jerk of joint 2 exceeds its limit",
                                                                   failures=()))
    assert bad_check.failure == "candidate 3: trajectory check failed (jerk of joint 2 exceeds its limit)"
    touched = dataclasses.replace(step_records.EXECUTED, candidate=3, execution=dataclasses.replace(
        step_records.EXECUTED.execution, ok=False, status="CONTACT", message="contact: forearm_link touched table_top",
        n_contacts=1))
    assert touched.failure == "candidate 3: execution failed (contact: forearm_link touched table_top)"


# ------------------------------------------------------------ faults and bad input
def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("out", ["a_file", "/proc/arm-nbv-test", "/sys/arm-nbv-test", "/dev/null"])
def test_an_output_path_that_cannot_hold_a_run_is_refused_before_anything_is_written(tmp_path: Path, planner_yaml: Path,
                                                                                    out: str, capsys):
    if out == "a_file":
        out = str(tmp_path / "a_file")
        Path(out).write_text("not a directory")
    before = sorted(tmp_path.rglob("*"))
    assert cli.main(["run", "--planner", str(planner_yaml), "--out", out, "--no-progress"]) == 2
    err = _err(capsys)
    assert err.startswith("arm-nbv: error: --out: ") and out in err
    assert sorted(tmp_path.rglob("*")) == before and not Path(out).is_dir()


def test_a_negative_seed_is_refused_before_a_run_directory_exists(tmp_path: Path, planner_yaml: Path, capsys):
    out = tmp_path / "neg"
    assert cli.main(["run", "--planner", str(planner_yaml), "--seed", "-1", "--out", str(out), "--no-progress"]) == 2
    assert _err(capsys) == "arm-nbv: error: --seed: a seed is an integer >= 0, got -1"
    assert not out.exists()


@pytest.mark.parametrize("flags, message", [
    (["--budget", "0"], "--budget: must be an integer >= 1, got 0"),
    (["--budget", "1"], "--budget: must be at least the 2 initial views"),
    (["--candidates", "0"], "--candidates: must be an integer >= 1, got 0"),
    (["--initial-views", "-2"], "--initial-views: must be an integer >= 1, got -2"),
    (["--noise-std", "nan"], "--noise-std: a standard deviation on the 0-1 scale is >= 0, got nan"),
])
def test_counts_out_of_range_blame_the_flag(tmp_path: Path, planner_yaml: Path, flags, message, capsys):
    assert cli.main(["run", "--planner", str(planner_yaml), *flags, "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert message in _err(capsys)
    assert not (tmp_path / "r").exists()


def test_a_text_file_as_model_is_named_for_what_it_is(tmp_path: Path, planner_yaml: Path, capsys):
    text = tmp_path / "text.pt"
    text.write_text("hello\n")
    assert cli.main(["run", "--planner", str(planner_yaml), "--model", str(text), "--out", str(tmp_path / "r"),
                     "--no-progress"]) == 2
    err = _err(capsys)
    assert f"--model: {text} is not a torch checkpoint (it starts with text)" in err
    assert not (tmp_path / "r").exists()


def test_resume_refuses_what_is_not_a_run_and_creates_nothing(tmp_path: Path, full_run: Path, capsys):
    missing = tmp_path / "no" / "such"
    assert cli.main(["run", "--resume", str(missing), "--no-progress"]) == 2
    assert "--resume" in _err(capsys) and not (tmp_path / "no").exists()
    assert cli.main(["run", "--resume", str(full_run / "steps.jsonl"), "--no-progress"]) == 2
    assert f"is a file, not a run directory; pass the run directory ({full_run})" in _err(capsys)
    (tmp_path / "empty").mkdir()
    assert cli.main(["run", "--resume", str(tmp_path / "empty"), "--no-progress"]) == 2
    assert "has no config.yaml" in _err(capsys) and list((tmp_path / "empty").iterdir()) == []


@pytest.mark.parametrize("flags, flag", [
    (["--robot", "panda"], "--robot"), (["--object", "teddy"], "--object"), (["--seed", "4"], "--seed"),
    (["--execution", "physics"], "--execution"), (["--planner", "random"], "--planner"),
    (["--noise-std", "0.2"], "--noise-std"), (["--candidates", "3"], "--candidates"),
])
def test_resume_refuses_flags_that_conflict_with_the_run(full_run: Path, flags, flag, capsys):
    before = (full_run / "config.yaml").read_bytes()
    assert cli.main(["run", "--resume", str(full_run), *flags, "--no-progress"]) == 2
    err = _err(capsys)
    assert err.startswith(f"arm-nbv: error: {flag}: ") and "conflicts with the run's config.yaml" in err
    assert (full_run / "config.yaml").read_bytes() == before


def test_resuming_a_finished_run_says_so_and_honours_the_output_flags(tmp_path: Path, full_run: Path, capsys):
    import shutil

    import yaml

    run = tmp_path / "copy"
    shutil.copytree(full_run, run)
    (run / "mission.gif").unlink()
    (run / "summary.png").unlink()
    # the same values as the run's own are no conflict
    assert cli.main(["run", "--resume", str(run), "--robot", "ur5", "--seed", "3", "--no-gif", "--no-progress"]) == 0
    out = capsys.readouterr()
    assert "all 4 views already taken" in out.err
    assert out.out.startswith("arm-nbv run: no new views: all 4 were taken before this resume")
    assert (run / "summary.png").is_file() and not (run / "mission.gif").exists()
    assert yaml.safe_load((run / "config.yaml").read_text())["mission"]["gif"] is False


def test_resume_checks_the_step_indices(tmp_path: Path, full_run: Path, capsys):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(full_run, run)
    lines = (run / "steps.jsonl").read_text().splitlines(keepends=True)
    (run / "steps.jsonl").write_text(lines[0] + lines[1] + lines[1])  # a duplicated line
    assert cli.main(["run", "--resume", str(run), "--no-progress"]) == 2
    assert "line 3 holds step 1, expected step 2: a duplicated or out-of-order line" in _err(capsys)
    (run / "steps.jsonl").write_text(lines[0] + lines[2])  # a missing one
    assert cli.main(["run", "--resume", str(run), "--no-progress"]) == 2
    assert "line 2 holds step 2, expected step 1: a missing line" in _err(capsys)
    (run / "steps.jsonl").write_text(lines[0] + '{"step": 1, "ki\n' + lines[2])  # garbled, with steps after it
    assert cli.main(["run", "--resume", str(run), "--no-progress"]) == 2
    assert "line 2 is not JSON, and finished steps follow it" in _err(capsys)
    assert (run / "steps.jsonl").read_text() == lines[0] + '{"step": 1, "ki\n' + lines[2]  # nothing cut off


def test_a_full_disk_ends_with_one_line_and_resume_continues(tmp_path: Path, planner_yaml: Path, monkeypatch, capsys):
    import errno

    from arm_nbv import recorder

    real = recorder.atomic_write_bytes
    writes = {"n": 0}

    def full(path, data):
        if Path(path).parent.name == "depth":  # the first step's depth image: the disk is full
            writes["n"] += 1
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(recorder, "atomic_write_bytes", full)
    out = tmp_path / "full"
    assert _run(out, "--budget", "2", "--no-gif", "--no-summary", planner=planner_yaml) == 2
    err = _err(capsys)
    assert "No space left on device" in err and f"arm-nbv run --resume {out}" in err and writes["n"] == 1
    assert RunRecorder(out).read_steps() == [] and not list(out.rglob("*.tmp"))
    monkeypatch.setattr(recorder, "atomic_write_bytes", real)
    assert cli.main(["run", "--resume", str(out), "--no-progress"]) == 0
    assert [s["step"] for s in _steps(out)] == [0, 1]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_run_files_follow_the_umask(tmp_path: Path, umask: int, mode: int):
    old = os.umask(umask)
    try:
        rec = RunRecorder(tmp_path / "run")
        rec.write_config({"mission": {"seed": 0}})
        rec.write_image(0, np.zeros((4, 5, 3), np.float32))
        rec.write_json("transforms.json", {"frames": []})
        rec.append_step(step_records.step(0))
        files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
        assert len(files) == 4
        assert {p.name: oct(p.stat().st_mode & 0o777) for p in files} == {p.name: oct(mode) for p in files}
    finally:
        os.umask(old)


def test_physics_execution_plans_with_the_object_clearance_widened_by_the_tracking_margin():
    from arm_nbv.mission import planning_obstacles
    from arm_nbv.scene import load_scene

    obstacles = load_scene("car").obstacles
    assert planning_obstacles(obstacles, "kinematic", 0.01) == tuple(obstacles)
    widened = planning_obstacles(obstacles, "physics", 0.01)
    for a, b in zip(obstacles, widened):
        assert a.name == b.name
        assert b.clearance == pytest.approx(a.clearance + (0.01 if a.name.startswith("object:") else 0.0))
    assert sum(o.name.startswith("object:") for o in widened) >= 1


def test_a_run_whose_config_holds_a_negative_seed_is_refused_on_resume(tmp_path: Path, capsys):
    import yaml

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"mission": {"robot": "ur5", "object": "car", "seed": -1}}))
    assert cli.main(["run", "--resume", str(run), "--no-progress"]) == 2
    err = _err(capsys)
    assert "config.yaml" in err and "seed must be an integer >= 0, got -1" in err
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml"]


@pytest.mark.slow
def test_physics_execution_that_leaves_the_tube_stops_and_replans_from_where_the_arm_stopped(
        tmp_path: Path, planner_yaml: Path, monkeypatch):
    """Under --execution physics the third step's first motion is run with a 0.5 mm tube, so
    it stops early; the step then plans its next attempt from where the arm stood."""
    import dataclasses

    from arm_nbv.sim.world import ExecutionStatus, World

    real = World.execute
    calls = {"n": 0}

    def execute(self, trajectory, mode="kinematic", verify=True):
        calls["n"] += 1
        if calls["n"] != 3:
            return real(self, trajectory, mode, verify)
        settings = self.settings
        self.settings = dataclasses.replace(settings, tracking_margin=0.0005)
        try:
            return real(self, trajectory, mode, verify)
        finally:
            self.settings = settings

    monkeypatch.setattr(World, "execute", execute)
    out = tmp_path / "run"
    assert _run(out, "--budget", "3", "--execution", "physics", "--no-gif", "--no-summary", planner=planner_yaml) == 0
    steps = _steps(out)
    first, *rest = steps[2]["motion"]["attempts"]
    assert first["execution"]["status"] == ExecutionStatus.LEFT_TUBE.name
    assert first["execution"]["tracking_error_m"] > 0.0005
    assert rest and rest[-1]["execution"]["ok"]
    from arm_nbv.motion import Trajectory

    stopped = np.asarray(steps[2]["q_start"])  # where the cut motion left the arm
    assert np.abs(stopped - np.asarray(steps[1]["q_final"])).max() > 1e-3
    np.testing.assert_allclose(Trajectory.load(out / steps[2]["trajectory"]).q_start, stopped, atol=1e-9)
    for s in steps:
        for a in s["motion"]["attempts"]:
            if a.get("execution", {}).get("ok"):
                assert a["execution"]["tracking_error_m"] <= 0.01  # within the widened clearance


def test_reachable_probes_are_drawn_once_per_mission_from_its_seed_and_the_arm_reaches_them(tmp_path: Path):
    from arm_nbv import reach
    from arm_nbv.mission import Mission, MissionConfig
    from arm_nbv.planners import load_planner_config, probe_gains, reachable_probe_poses
    from arm_nbv.views import view_direction

    planner = load_planner_config("probe-coverage", budget=3, candidates=8, max_samples=40,
                                  save_uncertainty=False, fusion={"probes": 12, "probe_set": "reachable"})
    a = Mission(MissionConfig(planner=planner, seed=5, gif=False, summary=False), tmp_path / "a")
    b = Mission(MissionConfig(planner=planner, seed=5, gif=False, summary=False), tmp_path / "b")
    probes = a.planner.probe_poses
    assert probes.shape == (12, 4, 4) and np.array_equal(probes, b.planner.probe_poses)
    other = reachable_probe_poses(a.robot, a.hemisphere, 12, 6, a.obstacles)  # another seed, other probes
    assert other.shape == (12, 4, 4) and not np.allclose(probes, other)
    verdicts = reach.filter(a.robot, probes, a.robot.home, a.obstacles)
    assert all(v.reachable for v in verdicts)
    summary = a.run()
    assert len(summary.steps) == 3 and a.planner.probe_poses is probes
    planned = summary.steps[-1]
    assert planned.kind == "planned" and planned.choice.candidate == planned.ranking[planned.choice.rank]
    # its score is the probe objective of the chosen view against the two views taken
    taken = np.stack([np.asarray(s.camera_to_world) for s in summary.steps[:2]])
    h = a.hemisphere
    expected = probe_gains(view_direction(np.asarray(planned.choice.camera_to_world)[None], h),
                           view_direction(taken, h), view_direction(probes, h), np.ones(len(probes)))
    assert planned.choice.score == pytest.approx(float(expected[0]), rel=1e-9) and planned.choice.score > 0


def test_references_without_arm_give_the_renderer_each_images_arm_pixels_and_resume_alike(tmp_path: Path,
                                                                                             monkeypatch, capsys):
    """The masks the renderer is given are the run's own segmentation, when a view is taken
    and again when a run is resumed; the resumed run chooses and scores as the whole one."""
    from arm_nbv import mission
    from arm_nbv.recorder import read_arm_pixels
    from arm_nbv.nn import Renderer

    planner = tmp_path / "hidden.yaml"
    planner.write_text(SMALL + "references_without_arm: true\n")
    given: list[np.ndarray] = []
    real_encode = Renderer.encode

    def spy(self, images, poses, intrinsics, center=None, radius=None, hidden=None):
        given.extend([None] * len(images) if hidden is None else list(hidden))
        return real_encode(self, images, poses, intrinsics, center, radius, hidden=hidden)

    monkeypatch.setattr(Renderer, "encode", spy)
    def run(out):
        return cli.main(["run", "--robot", "ur5", "--object", "random:951", "--planner", str(planner), "--seed", "2",
                         "--out", str(out), "--no-progress", "--no-gif", "--no-summary"]
                        + ([] if MODEL is None else ["--model", MODEL]))

    whole = tmp_path / "whole"
    assert run(whole) == 0
    steps = _steps(whole)
    def same(mask, path):  # None: the renderer was told of no arm pixel in that image
        want = read_arm_pixels(path)
        return not want.any() if mask is None else np.array_equal(mask, want)

    assert len(given) >= BUDGET - 1
    assert given[2].mean() > 0.3  # the arm fills much of the third image (50 % at full size)
    assert all(same(m, whole / s["mask"]) for m, s in zip(given, steps))  # encoded in the order taken

    real_step = mission.Mission.step
    calls = {"n": 0}

    def interrupted_step(self):
        calls["n"] += 1
        if calls["n"] == 4:  # after the third view, whose image is half arm
            raise KeyboardInterrupt
        return real_step(self)

    cut = tmp_path / "cut"
    monkeypatch.setattr(mission.Mission, "step", interrupted_step)
    assert run(cut) == 130
    monkeypatch.setattr(mission.Mission, "step", real_step)
    given.clear()
    assert cli.main(["run", "--resume", str(cut), "--no-progress"]) == 0
    assert all(same(m, cut / s["mask"]) for m, s in zip(given, _steps(cut)))
    assert len(given) >= 3 and given[2].mean() > 0.3  # re-read from the run's masks
    assert [s["choice"]["candidate"] for s in _steps(cut)] == [s["choice"]["candidate"] for s in steps]
    assert [s["choice"]["utility"] for s in _steps(cut)] == [s["choice"]["utility"] for s in steps]


PER_SECOND = """\
strategy: probe-coverage
initial_views: 2
budget: 3
candidates: 8
max_angle_deg: 60.0
max_samples: 40
motion_attempts: 5
save_uncertainty: false
"""


def test_motion_cost_ranks_the_candidates_by_score_per_second_of_the_move(tmp_path: Path):
    """The first planned step of the same mission, by score and by score per second: the
    candidates and their scores are the same, each divided by ``1 s + d``, ``d`` the Ruckig
    duration of the straight move to it, and the ranking follows the quotient."""
    from arm_nbv.motion import straight_durations
    from arm_nbv.robot import Robot

    plain, timed = tmp_path / "plain.yaml", tmp_path / "timed.yaml"
    plain.write_text(PER_SECOND)
    timed.write_text(PER_SECOND + "motion_cost_s: 1.0\n")
    for name, planner in (("a", plain), ("b", timed)):
        assert _run(tmp_path / name, "--no-gif", "--no-summary", planner=planner) == 0
    a, b = _steps(tmp_path / "a")[2], _steps(tmp_path / "b")[2]
    assert a["q_start"] == b["q_start"] and b["score_name"].endswith("_per_s")
    cands_a = {c["index"]: c for c in a["candidates"] if c.get("score") is not None}
    cands_b = {c["index"]: c for c in b["candidates"] if c.get("score") is not None}
    assert set(cands_a) == set(cands_b) and len(cands_a) >= 2
    index = sorted(cands_b)
    d = straight_durations(np.array(b["q_start"]), np.array([cands_b[i]["q"] for i in index]), Robot("ur5"))
    assert (d > 0).all() and np.ptp(d) > 0.1  # the moves differ
    raw = np.array([cands_a[i]["score"] for i in index])
    np.testing.assert_allclose([cands_b[i]["score"] for i in index], raw / (1.0 + d), rtol=1e-5, atol=1e-9)
    rates = {i: cands_b[i]["score"] for i in index}
    ranked = [rates[i] for i in b["ranking"] if i in rates]
    assert ranked == sorted(ranked, reverse=True)
    # the executed move is no quicker than the straight one to the same candidate
    pick = index.index(b["choice"]["candidate"])
    assert b["motion"]["duration_s"] >= d[pick] - 1e-6
