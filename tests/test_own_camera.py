"""A wrist camera of one's own (``--camera FILE.yaml``): the mission, its run directory,
its resume and the planner comparison take its image size and field of view; a bad file
is one line and exit code 2."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from arm_nbv import cli
from arm_nbv.recorder import read_depth, read_image
from arm_nbv.scene import CameraConfig, load_camera_config

SMALL = """\
strategy: uncertainty
initial_views: 2
budget: 3
candidates: 8
resolution: [12, 16]
rays_per_view: 36
prescreen_rays: 9
refine_top: 4
map_resolution: [9, 12]
max_samples: 40
motion_attempts: 5
"""

# 4:3, narrower than the shipped 200 x 200 at 50 degrees; near and far left to the shipped camera's
OWN = "width: 96\nheight: 72\nfov_deg: 45.0\n"


@pytest.fixture
def captured(monkeypatch) -> list:
    """The cameras the test views are captured with: the real capture, its camera noted."""
    import arm_nbv.evaluation.planner_comparison as comparison

    cameras, real = [], comparison.capture_test_views

    def spy(robot, scene, cam, *args, **kwargs):
        cameras.append(cam)
        return real(robot, scene, cam, *args, **kwargs)

    monkeypatch.setattr(comparison, "capture_test_views", spy)
    return cameras


def test_the_camera_configs_defaults_are_the_shipped_camera():
    # so a camera file need only give the keys that differ
    shipped = dataclasses.replace(load_camera_config(), source="")
    assert shipped == CameraConfig()


def test_a_run_takes_its_images_with_the_camera_given_and_resumes_with_it(tmp_path: Path):
    camera, planner, out = tmp_path / "wide.yaml", tmp_path / "small.yaml", tmp_path / "run"
    camera.write_text(OWN)
    planner.write_text(SMALL)
    argv = ["run", "--robot", "ur5", "--object", "car", "--planner", str(planner), "--camera", str(camera),
            "--seed", "1", "--out", str(out), "--no-progress", "--no-gif", "--no-summary"]
    assert cli.main(argv) == 0
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == 3
    for s in steps:
        assert read_image(out / s["image"]).shape == (72, 96, 3)
        assert read_depth(out / s["depth"]).shape == (72, 96)
    assert steps[-1]["kind"] == "planned"  # the network scored candidates from 96 x 72 images
    frames = json.loads((out / "transforms.json").read_text())
    assert (frames["w"], frames["h"]) == (96, 72)
    assert frames["fl_y"] == pytest.approx(36.0 / math.tan(math.radians(22.5)))
    assert frames["fl_x"] == pytest.approx(frames["fl_y"])  # square pixels
    # resume takes the camera the run recorded, even where its file has changed since
    camera.write_text(OWN.replace("45.0", "70.0"))
    assert cli.main(["run", "--resume", str(out), "--budget", "4", "--no-progress"]) == 0
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    assert len(steps) == 4 and read_image(out / steps[-1]["image"]).shape == (72, 96, 3)
    resumed = json.loads((out / "transforms.json").read_text())
    assert resumed["fl_y"] == pytest.approx(frames["fl_y"])  # still 45 degrees


@pytest.mark.parametrize("content, says", [
    ("width: 96\nfov: 45\n", "key 'fov': unknown key"),
    ("fov_deg: 200\n", "fov_deg must be in (0, 180)"),
    ("width: 0\n", "image size must be positive"),
    (None, "cannot read file"),
])
def test_a_bad_camera_file_is_one_line_and_exit_code_2(tmp_path: Path, capsys, content, says):
    camera, out = tmp_path / "cam.yaml", tmp_path / "run"
    if content is not None:
        camera.write_text(content)
    assert cli.main(["run", "--camera", str(camera), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err and str(camera) in err, err
    assert not out.exists()  # refused before anything is written


def test_an_unknown_camera_name_lists_the_known_ones(tmp_path: Path, capsys):
    assert cli.main(["run", "--camera", "kinect", "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "unknown camera 'kinect'; known cameras: camera" in capsys.readouterr().err


def test_the_comparison_records_a_camera_by_its_values_and_refuses_an_edited_one(tmp_path: Path):
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.evaluation.planner_comparison import mission_camera, mission_specs

    camera = tmp_path / "wide.yaml"
    camera.write_text(OWN)
    (shipped,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4)
    (own,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4, camera=str(camera))
    assert "camera" not in shipped.settings_dict  # the shipped camera's missions keep their ids
    recorded = own.settings_dict["camera"]
    assert (recorded["width"], recorded["height"], recorded["fov_deg"]) == (96, 72, 45.0)
    assert recorded["near"] == load_camera_config().near
    assert own.id != shipped.id
    assert mission_camera(own.settings_dict).intrinsics.width == 96
    assert mission_camera(shipped.settings_dict) == load_camera_config()
    camera.write_text(OWN.replace("45.0", "40.0"))
    (edited,) = mission_specs(["car"], ["ur5"], ["random"], [0], 4, camera=str(camera))
    assert edited.id != own.id  # an edited camera lists new missions
    with pytest.raises(ArmNbvError, match="changed after its missions were listed"):
        mission_camera(own.settings_dict)


def test_the_comparison_judges_with_the_camera_given(tmp_path: Path, captured):
    """One mission of the comparison, end to end, with a 4:3 camera: its test views and
    its collection are that camera's, and the judge's renders take its intrinsics."""
    from arm_nbv.evaluation.planner_comparison import PlannerMission, mission_specs

    camera = tmp_path / "wide.yaml"
    camera.write_text(OWN)
    (spec,) = mission_specs(["car"], ["ur5"], ["max-view-distance"], [0], 3, test_views=3, resolution=(9, 12),
                            eval_every=1, camera=str(camera))
    result = PlannerMission(str(tmp_path / "runs"))(spec)
    assert result["n_views"] == [2, 3] and result["test_views"] == 3
    psnr = np.asarray(result["psnr"], float)
    assert psnr.shape == (2, 3) and np.all(np.isfinite(psnr)) and 5.0 < psnr.mean() < 40.0
    assert [(c.width, c.height, c.fov_deg) for c in captured] == [(96, 72, 45.0)]  # the test views' camera
    (run,) = (tmp_path / "runs").iterdir()
    steps = [json.loads(line) for line in (run / "steps.jsonl").read_text().splitlines()]
    assert read_image(run / steps[0]["image"]).shape == (72, 96, 3)


def test_the_offline_field_is_scored_on_views_of_the_runs_own_camera(tmp_path: Path, captured):
    from arm_nbv.field.config import FieldConfig
    from arm_nbv.field.runs import fit_run, load_run

    camera, out = tmp_path / "wide.yaml", tmp_path / "run"
    camera.write_text(OWN)
    assert cli.main(["run", "--planner", "random", "--budget", "3", "--camera", str(camera), "--out", str(out),
                     "--no-progress", "--no-gif", "--no-summary"]) == 0
    run = load_run(out)
    assert (run.camera.width, run.camera.height, run.camera.fov_deg) == (96, 72, 45.0)
    assert run.intrinsics == run.camera.intrinsics
    config = FieldConfig(iterations=3, rays_per_batch=256, inner_samples=16, outer_samples=4, resolutions=(16,),
                         grow_at=())
    report = fit_run(out, run, config, test_views=2, test_resolution=(9, 12), gif=False)
    assert [c.intrinsics for c in captured] == [run.intrinsics]  # not the shipped 200 x 200 at 50 degrees
    assert np.isfinite(report.figures["psnr"])
