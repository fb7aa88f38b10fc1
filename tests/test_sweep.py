"""Sweeps: stable ids, per-mission result files, failures recorded, resume, executors."""

import json
import os
import subprocess
import sys

import pytest

from arm_nbv.sweep import LocalExecutor, MissionSpec, load_results, result_path, run_sweep


def square_mission(spec: MissionSpec) -> dict:
    """A deterministic stand-in mission; fails for the object named 'bad'."""
    if spec.object == "bad":
        raise RuntimeError(f"cannot photograph {spec.object}")
    return {"value": spec.seed**2 + spec.budget, "pid": os.getpid()}


def _specs():
    return [MissionSpec(obj, "ur5", planner, seed, 4, {"views": 3})
            for obj in ("car", "bad") for planner in ("random", "uncertainty") for seed in (0, 1)]


def test_spec_id_is_stable_across_processes_and_sensitive_to_every_field():
    spec = MissionSpec("/tmp/some dir/My Mesh.obj", "ur5", "max-view-distance", 3, 20, {"resolution": [32, 32]})
    code = ("from arm_nbv.sweep import MissionSpec; "
            "print(MissionSpec('/tmp/some dir/My Mesh.obj', 'ur5', 'max-view-distance', 3, 20, {'resolution': [32, 32]}).id)")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONHASHSEED": "123"}).stdout.strip()
    assert other == spec.id
    assert spec.id.startswith("My-Mesh__ur5__max-view-distance__s3__b20__")
    variants = [MissionSpec("/tmp/other/My Mesh.obj", "ur5", "max-view-distance", 3, 20, {"resolution": [32, 32]}),
                MissionSpec(spec.object, "ur10", spec.planner, 3, 20, spec.settings),
                MissionSpec(spec.object, "ur5", "random", 3, 20, spec.settings),
                MissionSpec(spec.object, "ur5", spec.planner, 4, 20, spec.settings),
                MissionSpec(spec.object, "ur5", spec.planner, 3, 21, spec.settings),
                MissionSpec(spec.object, "ur5", spec.planner, 3, 20, {"resolution": [32, 33]})]
    assert len({v.id for v in variants} | {spec.id}) == 7
    assert MissionSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


def test_sweep_writes_each_mission_records_failures_and_resumes(tmp_path):
    specs = _specs()
    report = run_sweep(specs, square_mission, tmp_path)
    assert (report.total, report.skipped, report.succeeded, report.failed) == (8, 0, 4, 4)
    for spec in specs:
        record = json.loads(result_path(tmp_path, spec).read_text())
        assert record["id"] == spec.id and record["spec"] == spec.to_dict()
        if spec.object == "bad":
            assert record["status"] == "failed"
            assert record["error"] == "RuntimeError: cannot photograph bad"
            assert "square_mission" in record["traceback"]
        else:
            assert record["status"] == "ok" and record["result"]["value"] == spec.seed**2 + 4
    ok_files = {s.id: result_path(tmp_path, s).read_bytes() for s in specs if s.object != "bad"}
    # Resume: finished missions are kept untouched, failed ones are tried again.
    calls = []
    report = run_sweep(specs, square_mission, tmp_path, on_outcome=calls.append)
    assert (report.skipped, report.succeeded, report.failed) == (4, 0, 4)
    assert sorted(o.spec.id for o in calls) == sorted(s.id for s in specs if s.object == "bad")
    assert {i: result_path(tmp_path, s).read_bytes() for s in specs if (i := s.id) in ok_files} == ok_files
    report = run_sweep(specs, square_mission, tmp_path, retry_failed=False)
    assert (report.skipped, report.succeeded, report.failed) == (8, 0, 0)
    assert len(load_results(tmp_path)) == 8 and not list(tmp_path.glob(".*.tmp"))


def test_process_pool_gives_the_same_results_as_inline(tmp_path):
    specs = [s for s in _specs() if s.object == "car"]
    run_sweep(specs, square_mission, tmp_path / "inline")
    report = run_sweep(specs, square_mission, tmp_path / "pool", executor=LocalExecutor(processes=2))
    assert report.succeeded == 4
    inline = {r["id"]: r["result"]["value"] for r in load_results(tmp_path / "inline")}
    pool = load_results(tmp_path / "pool")
    assert {r["id"]: r["result"]["value"] for r in pool} == inline
    assert all(r["result"]["pid"] != os.getpid() for r in pool)


def test_ray_executor_runs_a_tiny_sweep_on_a_local_instance(tmp_path):
    ray = pytest.importorskip("ray")
    from arm_nbv.sweep import RayExecutor

    import signal

    from arm_nbv.commands._common import terminate_as_interrupt

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # this test module is not installed
    specs = _specs()
    previous = terminate_as_interrupt()  # as the CLI runs a command
    try:
        ours = signal.getsignal(signal.SIGTERM)
        executor = RayExecutor(num_cpus=1)
        assert signal.getsignal(signal.SIGTERM) is ours  # ray.init's own handler does not replace the CLI's
        try:
            report = run_sweep(specs, square_mission, tmp_path, executor=executor)
        finally:
            executor.close()
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert not ray.is_initialized()
    assert (report.succeeded, report.failed) == (4, 4)
    records = {r["id"]: r for r in load_results(tmp_path)}
    for spec in specs:
        record = records[spec.id]
        if spec.object == "bad":
            assert record["status"] == "failed" and "cannot photograph bad" in record["error"]
        else:
            assert record["result"]["value"] == spec.seed**2 + 4 and record["result"]["pid"] != os.getpid()
    # Resume after Ray: nothing left to do.
    again = run_sweep(specs, square_mission, tmp_path, retry_failed=False)
    assert again.skipped == 8
