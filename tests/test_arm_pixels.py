"""experiments/arm_pixels.py on a short run: the figures it prints are those of their definitions."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from arm_nbv import cli

_SPEC = importlib.util.spec_from_file_location(
    "arm_pixels", Path(__file__).resolve().parents[1] / "experiments" / "arm_pixels.py")
arm_pixels = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(arm_pixels)


@pytest.mark.slow
def test_arm_pixels_on_a_short_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["run", "--robot", "ur5", "--object", "car", "--planner", "random", "--budget", "3",
                     "--out", str(out), "--no-gif", "--no-summary", "--no-progress"]) == 0
    capsys.readouterr()
    assert arm_pixels.main(["--run", str(out), "--test-views", "8", "--resolution", "16"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["views"] == 3 and res["test_views"] == 8 and 0 <= res["views_with_arm"] <= 8
    assert 10 < res["psnr_all"] < 40 and 0 < res["ssim_all"] <= 1
    if res["views_with_arm"] == 0:  # nothing to leave out: the same figures
        assert res["psnr_masked"] == pytest.approx(res["psnr_all"]) and res["srcc_masked"] == pytest.approx(res["srcc_all"])
    assert arm_pixels.main(["--run", str(out), "--test-views", "8", "--resolution", "16", "--arm-free-references"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["references_cleaned"] == sum(
        1 for line in (out / "steps.jsonl").read_text().splitlines() if json.loads(line)["arm_fraction"] > 0)
