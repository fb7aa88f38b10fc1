"""The records of a run directory (:mod:`arm_nbv.records`): a step's line of ``steps.jsonl``
written and read back through the strict config loader, byte for byte the format of
``arm-nbv run``, and a damaged or foreign line refused with its file, line and key."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import step_records
from arm_nbv import config as config_io
from arm_nbv.records import (Candidate, Choice, Execution, Motion, MotionAttempt, StepRecord, StepRecordError, Timings,
                             TrajectoryCheck, finite_or_none, matrix, vector)
from arm_nbv.recorder import RunRecorder
from arm_nbv.viewer.run_data import RunData

LINE = (
    '{"step":3,"kind":"planned","planner":"uncertainty","n_sampled":3,"n_reachable":2,"reasons":{"REACHAB'
    'LE":2,"NO_IK":1},"candidates":[{"index":0,"reason":"REACHABLE","camera_to_world":[[1.0,0.0,0.0,0.5],'
    '[0.0,1.0,0.0,-0.25],[0.0,0.0,1.0,0.375],[0.0,0.0,0.0,1.0]],"q":[0.1,-1.5708,1.5708,-1.5708,-1.5708,0'
    '.3333333333333333],"roll":4.71238898038469,"score":0.042100001126527786,"arm_hidden":0.0,"arm_in_ima'
    'ge":0.125},{"index":1,"reason":"NO_IK","camera_to_world":[[1.0,0.0,0.0,0.0],[0.0,1.0,0.0,0.0],[0.0,0'
    '.0,1.0,0.0],[0.0,0.0,0.0,1.0]]},{"index":2,"reason":"REACHABLE","camera_to_world":[[1.0,0.0,0.0,0.5]'
    ',[0.0,1.0,0.0,-0.25],[0.0,0.0,1.0,0.375],[0.0,0.0,0.0,1.0]],"q":[0.1,-1.5708,1.5708,-1.5708,-1.5708,'
    '0.3333333333333333],"roll":0.0,"score":null,"arm_hidden":0.5,"arm_in_image":0.25}],"score_name":"uti'
    'lity","ranking":[2,1,0],"choice":{"candidate":0,"rank":2,"score":0.042100001126527786,"utility":0.04'
    '2100001126527786,"utility_without_arm":null,"camera_to_world":[[1.0,0.0,0.0,0.5],[0.0,1.0,0.0,-0.25]'
    ',[0.0,0.0,1.0,0.375],[0.0,0.0,0.0,1.0]],"q":[0.1,-1.5708,1.5708,-1.5708,-1.5708,0.3333333333333333],'
    '"roll":4.71238898038469},"motion":{"attempts":[{"candidate":2,"rank":0,"status":"NO_PATH","plan_s":1'
    '.0000123,"simplify_s":0.0,"message":"no exact solution","waypoints":0},{"candidate":1,"rank":1,"stat'
    'us":"SUCCESS","plan_s":0.01,"simplify_s":0.002,"message":"direct","waypoints":2,"duration_s":0.96374'
    '1194580801,"check":{"ok":false,"summary":"collision at t=0.500 s: wrist_3_link-object:car","failures'
    '":["collision at t=0.500 s: wrist_3_link-object:car","velocity of shoulder_pan_joint 3.2 rad/s excee'
    'ds its limit 3.14 rad/s at t=0.100 s"]}},{"candidate":0,"rank":2,"status":"SUCCESS","plan_s":0.125,"'
    'simplify_s":0.0625,"message":"rrt","waypoints":5,"duration_s":2.5,"check":{"ok":true,"summary":"ok: '
    '2.500 s","failures":[]},"execution":{"ok":true,"status":"SUCCESS","tracking_error":0.0012,"tracking_'
    'error_m":0.0003,"object_distance":null,"goal_error":1e-05,"simulated_time":2.533333333333333,"wall_t'
    'ime":0.3,"mode":"physics","message":"reached the goal","contacts":[],"n_contacts":0}}],"duration_s":'
    '2.5},"q_start":[0.0,0.0,0.0,0.0,0.0,0.0],"q_final":[0.1,-1.5708,1.5708,-1.5708,-1.5708,0.33333333333'
    '33333],"camera_to_world":[[1.0,0.0,0.0,0.5],[0.0,1.0,0.0,-0.25],[0.0,0.0,1.0,0.375],[0.0,0.0,0.0,1.0'
    ']],"pose_error_m":1.2596237300537486e-08,"pose_error_rad":8.940696716308596e-08,"reached":true,"arm_'
    'fraction":0.10000000149011612,"camera_path":[[0.5,-0.25,0.375],[0.25,0.0,0.5]],"image":"images/003.p'
    'ng","depth":"depth/003.png","mask":"masks/003.png","trajectory":"trajectories/003.npz","uncertainty"'
    ':"uncertainty/003.npy","third_person":"third_person/003.png","motion_frames":["frames/003_00.png","f'
    'rames/003_01.png"],"timings":{"sample_s":0.001,"reach_s":0.25,"score_s":0.5,"motion_s":1.25,"execute'
    '_s":0.3,"capture_s":0.125,"map_s":0.0,"frames_s":0.0,"record_s":0.0625,"plan_step_s":2.001}}'
)
"""Step 3 as ``Mission.step`` wrote it before its record was typed (a dict literal through
the same writer): every optional key of a candidate and a motion attempt, in both states."""


def _fixed() -> StepRecord:
    """The step of :data:`LINE`, built as ``Mission.step`` builds it (numpy values in)."""
    T = np.eye(4)
    T[:3, 3] = (0.5, -0.25, 0.375)
    q = np.array([0.1, -1.5708, 1.5708, -1.5708, -1.5708, 1 / 3])
    score = finite_or_none(np.float32(0.0421))
    roll = float(np.float64(4.71238898038469))
    return StepRecord(
        step=3, kind="planned", planner="uncertainty", n_sampled=3, n_reachable=2,
        reasons={"REACHABLE": 2, "NO_IK": 1},
        candidates=(
            Candidate(index=0, reason="REACHABLE", camera_to_world=matrix(T), q=vector(q), roll=roll, score=score,
                      arm_hidden=0.0, arm_in_image=finite_or_none(np.float32(0.125))),
            Candidate(index=1, reason="NO_IK", camera_to_world=matrix(np.eye(4))),
            Candidate(index=2, reason="REACHABLE", camera_to_world=matrix(T), q=vector(q), roll=0.0, score=None,
                      arm_hidden=0.5, arm_in_image=0.25)),
        score_name="utility", ranking=(2, 1, 0),
        choice=Choice(candidate=0, rank=2, score=score, utility=score, utility_without_arm=None,
                      camera_to_world=matrix(T), q=vector(q), roll=roll),
        motion=Motion(attempts=(
            MotionAttempt(candidate=2, rank=0, status="NO_PATH", plan_s=1.0000123, simplify_s=0.0,
                          message="no exact solution", waypoints=0),
            MotionAttempt(candidate=1, rank=1, status="SUCCESS", plan_s=0.01, simplify_s=0.002, message="direct",
                          waypoints=2, duration_s=0.963741194580801, check=TrajectoryCheck(
                              ok=False, summary="collision at t=0.500 s: wrist_3_link-object:car",
                              failures=("collision at t=0.500 s: wrist_3_link-object:car",
                                        "velocity of shoulder_pan_joint 3.2 rad/s exceeds its limit 3.14 rad/s at "
                                        "t=0.100 s"))),
            MotionAttempt(candidate=0, rank=2, status="SUCCESS", plan_s=0.125, simplify_s=0.0625, message="rrt",
                          waypoints=5, duration_s=2.5, check=TrajectoryCheck(ok=True, summary="ok: 2.500 s", failures=()),
                          execution=Execution(ok=True, status="SUCCESS", tracking_error=0.0012, tracking_error_m=0.0003,
                                              object_distance=finite_or_none(math.inf), goal_error=1e-05,
                                              simulated_time=2.5333333333333334, wall_time=0.3, mode="physics",
                                              message="reached the goal", contacts=(), n_contacts=0))),
            duration_s=2.5),
        q_start=vector(np.zeros(6)), q_final=vector(q), camera_to_world=matrix(T),
        pose_error_m=1.2596237300537486e-08, pose_error_rad=8.940696716308596e-08, reached=True,
        arm_fraction=float(np.float32(0.1)), camera_path=((0.5, -0.25, 0.375), (0.25, 0.0, 0.5)),
        image="images/003.png", depth="depth/003.png", mask="masks/003.png", trajectory="trajectories/003.npz",
        uncertainty="uncertainty/003.npy", third_person="third_person/003.png",
        motion_frames=("frames/003_00.png", "frames/003_01.png"),
        timings=Timings(sample_s=0.001, reach_s=0.25, score_s=0.5, motion_s=1.25, execute_s=0.3, capture_s=0.125,
                        map_s=0.0, frames_s=0.0, record_s=0.0625, plan_step_s=2.001))


def _run_with(tmp_path: Path, *records: StepRecord) -> RunRecorder:
    rec = RunRecorder(tmp_path)
    for r in records:
        rec.append_step(r)
    return rec


def test_a_step_record_is_written_as_before_and_reads_back_equal(tmp_path):
    fixed = _fixed()
    rec = _run_with(tmp_path, *[step_records.step(k) for k in range(3)], fixed)
    lines = (tmp_path / "steps.jsonl").read_text().splitlines()
    assert len(lines) == 4 and lines[3] == LINE
    back = rec.read_steps()
    assert back[3] == fixed and back[:3] == [step_records.step(k) for k in range(3)]
    assert back[3].candidates[2].score is None and back[3].motion.attempts[2].execution.object_distance is None
    # the keys a line holds only sometimes
    no_path, failed_check, executed = back[3].motion.attempts
    assert (no_path.duration_s, no_path.check, no_path.execution) == (None, None, None)
    assert failed_check.check.ok is False and failed_check.execution is None
    assert no_path.failure == "candidate 2: planning NO_PATH"
    assert failed_check.failure == "candidate 1: trajectory check failed (collision at t=0.500 s: wrist_3_link-object:car)"
    assert executed.failure == ""
    assert '"q"' not in json.dumps(json.loads(LINE)["candidates"][1])
    plain = step_records.step(0)
    assert plain.uncertainty is None and plain.motion_frames is None and plain.candidates[0].arm_hidden is None
    assert not {"uncertainty", "third_person", "motion_frames"} & set(json.loads(lines[0]))
    assert "arm_hidden" not in json.loads(lines[0])["candidates"][0]


def test_a_step_record_is_loaded_by_the_strict_config_loader():
    data = json.loads(LINE)
    assert config_io.from_dict(StepRecord, data, source="x") == _fixed()
    assert json.loads(json.dumps(config_io.to_dict(_fixed()))) == {**data, "motion": {**data["motion"], "attempts": [
        {**a, **({"execution": {**a["execution"], "object_distance": None}} if "execution" in a else {})}
        for a in data["motion"]["attempts"]]}}


def _refused(tmp_path: Path, edit) -> StepRecordError:
    """The error of a run whose second line is :data:`LINE` changed by ``edit``."""
    data = json.loads(LINE)
    data["step"] = 1
    edit(data)
    (tmp_path / "steps.jsonl").write_text(json.dumps(step_records_line(0)) + "\n" + json.dumps(data) + "\n")
    with pytest.raises(StepRecordError) as info:
        RunRecorder(tmp_path, create=False).read_steps()
    assert info.value.line == 2 and str(tmp_path / "steps.jsonl") in str(info.value)
    return info.value


def step_records_line(k: int) -> dict:
    return config_io.to_dict(step_records.step(k))


@pytest.mark.parametrize("edit, key, what", [
    (lambda d: d.update(colour="red"), "colour", "unknown key"),
    (lambda d: d["candidates"][1].update(seen=True), "candidates[1].seen", "unknown key"),
    (lambda d: d["motion"]["attempts"][2]["execution"].update(speed=1.0), "motion.attempts[2].execution.speed",
     "unknown key"),
    (lambda d: d.pop("q_final"), "q_final", "required key is missing"),
    (lambda d: d["choice"].pop("roll"), "choice.roll", "required key is missing"),
    (lambda d: d["timings"].pop("plan_step_s"), "timings.plan_step_s", "required key is missing"),
    (lambda d: d.update(reached="yes"), "reached", "expected true or false"),
    (lambda d: d.update(kind="extra"), "kind", "must be one of"),
    (lambda d: d["camera_to_world"].pop(), "camera_to_world", "expected 4 values"),
    (lambda d: d["q_final"].__setitem__(2, None), "q_final[2]", "expected a number"),
    (lambda d: [d["candidates"][0].pop(k) for k in ("q", "roll")], "candidates[0]", "needs its q and roll"),
])
def test_a_foreign_or_damaged_line_is_refused_naming_file_line_and_key(tmp_path, edit, key, what):
    err = _refused(tmp_path, edit)
    assert err.key == key and f"line 2, key '{key}'" in str(err) and what in str(err)


def test_a_line_that_is_no_object_is_refused(tmp_path):
    (tmp_path / "steps.jsonl").write_text("[1, 2]\n" + json.dumps(step_records_line(1)) + "\n")
    with pytest.raises(StepRecordError, match="line 1: a JSON list, not an object"):
        RunRecorder(tmp_path, create=False).read_steps()


def test_the_viewer_refuses_a_foreign_line_with_its_line_and_key(tmp_path):
    import yaml

    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"mission": {}, "robot": {}, "scene": {}, "hemisphere": {},
                                                          "intrinsics": {}}))
    good = json.dumps(step_records_line(0))
    (tmp_path / "steps.jsonl").write_text(good + "\n" + good.replace('"step":0', '"step":1').replace(
        '"arm_fraction"', '"arm_share"') + "\n")
    with pytest.raises(StepRecordError, match="line 2, key 'arm_share': unknown key"):
        RunData(tmp_path)
    (tmp_path / "steps.jsonl").write_text(good + "\n")
    assert [s.step for s in RunData(tmp_path).steps] == [0]


def test_only_a_step_record_is_appended(tmp_path):
    with pytest.raises(TypeError, match="StepRecord"):
        RunRecorder(tmp_path).append_step({"step": 0})
    assert not (tmp_path / "steps.jsonl").exists()
