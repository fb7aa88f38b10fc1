"""SIGTERM (``timeout``, a job scheduler, ``kill``) ends a command as Ctrl-C does: the
``finally`` blocks run, so a sweep's missions remove their temporary folders, and the
command exits with 143."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A sweep driver as `arm-nbv eval planners` runs one: missions in a spawn pool, each with a
# temporary folder it removes in `finally`, the driver under the CLI's SIGTERM handling.
DRIVER = r'''
import os, shutil, sys, tempfile, time
from pathlib import Path

from arm_nbv.commands._common import run_command
from arm_nbv.sweep import LocalExecutor, MissionSpec, run_sweep


def mission(spec):
    with open(os.environ["STARTED"], "a") as f:
        f.write(f"{spec.seed}\n")
    folder = tempfile.mkdtemp(prefix="mission-", dir=os.environ["SCRATCH"])
    try:
        time.sleep(float(os.environ["MISSION_S"]))
    finally:
        shutil.rmtree(folder)
    return {"seed": spec.seed}


def sweep(args):
    specs = [MissionSpec("car", "ur5", "random", seed, 4, {}) for seed in range(6)]
    run_sweep(specs, mission, Path(sys.argv[1]), executor=LocalExecutor(processes=2))


if __name__ == "__main__":
    sys.exit(run_command(sweep, None))  # as the CLI runs a command
'''


def _start(tmp_path: Path, mission_s: float) -> tuple[subprocess.Popen, Path, Path]:
    script, scratch, results = tmp_path / "driver.py", tmp_path / "scratch", tmp_path / "results"
    script.write_text(DRIVER)
    scratch.mkdir()
    env = {**os.environ, "SCRATCH": str(scratch), "MISSION_S": str(mission_s), "STARTED": str(tmp_path / "started"),
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    proc = subprocess.Popen([sys.executable, str(script), str(results)], env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list(scratch.iterdir())) < 2:  # both workers inside a mission
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the sweep did not start two missions: {proc.communicate()}")
        time.sleep(0.1)
    return proc, scratch, results


def _stderr_at_exit(proc: subprocess.Popen, timeout_s: float = 60) -> str:
    """The driver's stderr once it has exited (its group killed if it has not by then)."""
    try:
        return proc.communicate(timeout=timeout_s)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def test_sigterm_to_the_process_group_removes_the_running_missions_folders(tmp_path: Path):
    # `timeout` and a terminal's job control signal the whole group: driver and workers.
    proc, scratch, results = _start(tmp_path, mission_s=600)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGTERM)
    err = _stderr_at_exit(proc)
    assert proc.returncode == 143, err
    assert time.monotonic() - t0 < 60  # the 600 s missions were cut short
    assert list(scratch.iterdir()) == []  # without the workers' handler both folders stay
    assert "Traceback" not in err, err


def test_sigterm_to_the_driver_alone_starts_no_new_mission(tmp_path: Path):
    # `kill PID` of the driver: the running missions end, the four waiting never start.
    proc, scratch, results = _start(tmp_path, mission_s=3)
    proc.send_signal(signal.SIGTERM)
    err = _stderr_at_exit(proc)
    assert proc.returncode == 143, err
    assert list(scratch.iterdir()) == []
    started = (tmp_path / "started").read_text().split()
    # the two running and at most the one the pool had queued ahead; without the
    # cancellation the pool's shutdown would run all six
    assert 2 <= len(started) <= 3, started
    assert not results.exists() or len(list(results.glob("*.json"))) == 0  # nothing after the signal


def test_workers_whose_driver_was_killed_end_their_missions_and_exit(tmp_path: Path):
    # SIGKILL gives the driver no chance to stop its pool: the workers notice on their own.
    proc, scratch, results = _start(tmp_path, mission_s=600)
    workers = _pool_workers(proc.pid)
    assert len(workers) == 2
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.monotonic() + 30
    try:
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers)
        assert list(scratch.iterdir()) == []
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the resource tracker, and anything left
        except ProcessLookupError:
            pass


def _pool_workers(parent: int) -> list[int]:
    """The spawn workers among ``parent``'s children, from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().split(")")[-1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == parent and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie has exited
        return f.read().split(")")[-1].split()[0] != "Z"


def test_sigterm_ends_a_run_as_ctrl_c_does_and_it_resumes(tmp_path: Path):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "arm_nbv.cli", "run", "--robot", "ur5", "--object", "car", "--planner", "random",
            "--budget", "10", "--seed", "2", "--out", str(out), "--no-progress", "--no-gif", "--no-summary"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    steps = out / "steps.jsonl"
    deadline = time.monotonic() + 180
    while not (steps.exists() and len(steps.read_text().splitlines()) >= 3):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the run did not take three views: {proc.communicate()}")
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    taken = len(steps.read_text().splitlines())
    assert 3 <= taken < 10
    assert f"interrupted after {taken} finished views" in err and f"arm-nbv run --resume {out}" in err, err
    assert "Traceback" not in err, err
    # what it captured is whole: the resume takes it up and ends the mission
    done = subprocess.run([sys.executable, "-m", "arm_nbv.cli", "run", "--resume", str(out), "--no-progress"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert [json.loads(line)["step"] for line in steps.read_text().splitlines()] == list(range(10))
