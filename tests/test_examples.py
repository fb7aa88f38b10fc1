"""Every numbered example runs at tiny settings and produces what it says."""

from __future__ import annotations

import json
import os
import runpy
from pathlib import Path

import numpy as np
import pytest

from arm_nbv import cli
from arm_nbv.demo import known_examples

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MODEL = os.environ.get("ARM_NBV_TEST_MODEL")  # None: the shipped model


def _main(name: str):
    return runpy.run_path(str(EXAMPLES / name), run_name="example")["main"]


def _model_args() -> list[str]:
    return [] if MODEL is None else ["--model", MODEL]


def test_every_example_is_numbered_and_known_to_the_demo_command():
    assert sorted(known_examples()) == [1, 2, 3]
    assert {p.name for p in EXAMPLES.glob("*.py")} == {p.name for p in known_examples().values()}


def test_01_score_views(tmp_path: Path, capsys):
    rc = _main("01_score_views.py")(["--candidates", "8", "--resolution", "12", "--out", str(tmp_path), *_model_args()])
    assert rc == 0
    text = capsys.readouterr().out
    assert "8 candidates" in text and "next best view" in text
    assert (tmp_path / "best_and_worst.png").is_file()


@pytest.mark.parametrize("robot, nq", [("ur5", 6), ("panda", 7)])
def test_02_inspect_the_car(tmp_path: Path, capsys, robot, nq):
    rc = _main("02_inspect_car.py")(["--robot", robot, "--budget", "3", "--candidates", "6", "--out", str(tmp_path),
                                     *_model_args()])
    assert rc == 0
    assert "3 views" in capsys.readouterr().out
    steps = [json.loads(line) for line in (tmp_path / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == 3 and all(s["reached"] for s in steps)
    assert all(len(s["q_final"]) == nq for s in steps)
    import yaml

    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["mission"]["robot"] == robot
    assert (tmp_path / "summary.png").is_file() and (tmp_path / "mission.gif").is_file()


def test_03_compare_planners(tmp_path: Path, capsys):
    rc = _main("03_compare_planners.py")(["--budget", "4", "--candidates", "6", "--test-views", "3", "--resolution", "12",
                                          "--out", str(tmp_path), *_model_args()])
    assert rc == 0
    text = capsys.readouterr().out
    for name in ("uncertainty", "max-view-distance", "random"):
        assert name in text
        assert len((tmp_path / name / "steps.jsonl").read_text().splitlines()) == 4
    assert (tmp_path / "psnr_vs_views.png").is_file()
    # same seed, same initial views for every planner
    first = [json.loads((tmp_path / n / "steps.jsonl").read_text().splitlines()[0]) for n in ("uncertainty", "random")]
    np.testing.assert_allclose(first[0]["camera_to_world"], first[1]["camera_to_world"])


def test_demo_runs_an_example_with_its_arguments(tmp_path: Path, capsys):
    assert cli.main(["demo", "2", "--robot", "panda", "--budget", "2", "--candidates", "4", "--out", str(tmp_path),
                     *_model_args()]) == 0
    assert "2 views" in capsys.readouterr().out
    assert cli.main(["demo", "9"]) == 2
    assert "known examples: 1, 2, 3" in capsys.readouterr().err
