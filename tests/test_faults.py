"""Fault injection: a mission SIGKILLed at random points, then resumed, ends with the views
of an uninterrupted run, and its directory holds no torn file.

Each kill happens in a separate interpreter that patches one stage to kill itself at its
n-th call (n drawn from a seeded generator): right after a capture, half-way through a
file write (temporary file written in part), half-way through appending a step's line,
and in the middle of a motion (during the sample-by-sample execution).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PLANNER = """\
strategy: uncertainty
initial_views: 2
budget: 4
candidates: 6
max_angle_deg: 60.0
max_references: 3
resolution: [12, 12]
rays_per_view: 16
prescreen_rays: null
map_resolution: [8, 8]
max_samples: 30
motion_attempts: 5
"""

# Run in the killed interpreter: patch one stage to SIGKILL this process at its n-th call.
DRIVER = r"""
import os, signal, sys, tempfile
stage, n = sys.argv[1], int(sys.argv[2])
argv = sys.argv[3:]
count = {"n": 0}
def due():
    count["n"] += 1
    return count["n"] == n
def die():
    os.kill(os.getpid(), signal.SIGKILL)
from arm_nbv import recorder
from arm_nbv.sim import world
if stage == "capture":
    real = world.World.capture
    def capture(self, rng=None):
        out = real(self, rng)
        if due():
            die()
        return out
    world.World.capture = capture
elif stage == "write":
    real = recorder.atomic_write_bytes
    def write(path, data):
        if due():
            os.makedirs(os.path.dirname(path), exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), prefix="." + os.path.basename(path) + ".", suffix=".tmp")
            os.write(fd, data[: len(data) // 2])
            os.fsync(fd)
            die()
        return real(path, data)
    recorder.atomic_write_bytes = write
elif stage == "append":
    real = recorder.RunRecorder.append_step
    def append(self, record):
        if due():
            line = recorder.step_line(record)
            with open(self.root / recorder.STEPS, "a") as f:
                f.write(line[: len(line) // 2])
                f.flush()
                os.fsync(f.fileno())
            die()
        return real(self, record)
    recorder.RunRecorder.append_step = append
elif stage == "motion":
    real = world.World.set_configuration
    def set_configuration(self, q, qd=None):
        if due():
            die()
        return real(self, q, qd)
    world.World.set_configuration = set_configuration
from arm_nbv.cli import main
sys.exit(main(argv))
"""


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*argv: str, stage: str | None = None, n: int = 0) -> subprocess.CompletedProcess:
    prefix = ["-c", DRIVER, stage, str(n)] if stage else ["-c", "import sys; from arm_nbv.cli import main; "
                                                                 "sys.exit(main(sys.argv[1:]))"]
    return subprocess.run([sys.executable, *prefix, *argv], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=900)


def _args(planner: Path, out: Path) -> list[str]:
    argv = ["run", "--planner", str(planner), "--seed", "5", "--out", str(out), "--noise-std", "0.01", "--no-progress",
            "--no-gif", "--threads", "1"]
    if os.environ.get("ARM_NBV_TEST_MODEL"):
        argv += ["--model", os.environ["ARM_NBV_TEST_MODEL"]]
    return argv


def _steps(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]


def _assert_whole(run: Path) -> None:
    """Every file a finished run lists reads back whole; nothing temporary is left."""
    from arm_nbv.motion import Trajectory
    from arm_nbv.recorder import read_depth, read_image

    assert not [p for p in run.rglob("*") if p.name.startswith(".")], "temporary files left"
    raw = (run / "steps.jsonl").read_bytes()
    assert raw.endswith(b"\n")
    json.loads((run / "transforms.json").read_text())
    import yaml

    assert yaml.safe_load((run / "config.yaml").read_text())["mission"]["seed"] == 5
    for s in _steps(run):
        assert read_image(run / s["image"]).shape[2] == 3
        assert read_depth(run / s["depth"]).ndim == 2
        assert Trajectory.load(run / s["trajectory"]).duration > 0
        if s.get("uncertainty"):
            assert np.load(run / s["uncertainty"]).ndim == 2


@pytest.mark.slow
def test_a_mission_killed_anywhere_resumes_to_the_uninterrupted_views(tmp_path: Path):
    from arm_nbv.recorder import read_image

    planner = tmp_path / "small.yaml"
    planner.write_text(PLANNER)
    reference = tmp_path / "reference"
    done = _cli(*_args(planner, reference))
    assert done.returncode == 0, done.stderr
    ref = _steps(reference)
    calls = {"capture": 4 * 3, "write": 4 * 6, "append": 4, "motion": 4 * 200}  # roughly how often each runs
    rng = random.Random(28)
    for stage, total in calls.items():
        out = tmp_path / stage
        n = rng.randint(2, total - 1)
        killed = _cli(*_args(planner, out), stage=stage, n=n)
        assert killed.returncode == -signal.SIGKILL, (stage, n, killed.returncode, killed.stderr[-2000:])
        finished = (out / "steps.jsonl").read_bytes().count(b"\n") if (out / "steps.jsonl").is_file() else 0
        assert finished < len(ref), (stage, n)
        resumed = _cli("run", "--resume", str(out), "--no-progress", "--threads", "1")
        assert resumed.returncode == 0, (stage, n, resumed.stderr[-2000:])
        got = _steps(out)
        assert [s["step"] for s in got] == list(range(len(ref))), (stage, n)
        assert [s["choice"]["candidate"] for s in got] == [s["choice"]["candidate"] for s in ref], (stage, n)
        for a, b in zip(ref, got):
            np.testing.assert_allclose(a["camera_to_world"], b["camera_to_world"], atol=1e-9)
            np.testing.assert_array_equal(read_image(reference / a["image"]), read_image(out / b["image"]))
        _assert_whole(out)
