"""Planner presets whose strategy asks the network: the mission loads the renderer for
them (with its saved maps off too), and without a usable checkpoint they fail at once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arm_nbv import cli
from arm_nbv.planners import known_planners, load_planner_config, strategy_needs
from tiny_model import save_tiny_model

SMALL_FUSION = """\
strategy: uncertainty-coverage
initial_views: 2
budget: 3
candidates: 6
max_references: 2
resolution: [8, 8]
rays_per_view: 9
max_samples: 30
save_uncertainty: false
fusion:
  rule: product
  utility_exponent: 1.0
"""


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return save_tiny_model(tmp_path_factory.mktemp("model") / "tiny.pt", steps=2)


def test_every_network_preset_declares_the_renderer():
    network = [p for p in known_planners() if "renderer" in strategy_needs(load_planner_config(p).strategy)]
    assert {"uncertainty", "uncertainty-coverage", "uncertainty-probes"} <= set(network)
    assert "max-view-distance-paper" not in network


@pytest.mark.slow
def test_a_fusion_mission_without_saved_maps_still_scores_with_the_network(tmp_path: Path, tiny_model: str):
    planner = tmp_path / "fusion.yaml"
    planner.write_text(SMALL_FUSION)
    out = tmp_path / "run"
    assert cli.main(["run", "--object", "car", "--planner", str(planner), "--model", tiny_model, "--out", str(out),
                     "--no-progress", "--no-gif", "--no-summary"]) == 0
    steps = [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]
    planned = steps[-1]
    assert planned["kind"] == "planned" and planned["score_name"] == "utility_product_gain"
    scores = [c["score"] for c in planned["candidates"] if c.get("score") is not None]
    assert len(scores) >= 2 and 0 < max(scores) <= 1.0 + 1e-9 and max(scores) == planned["choice"]["score"]
    assert np.isfinite(scores).all() and "uncertainty" not in planned  # no map saved, yet the network scored


def test_a_network_preset_without_a_usable_checkpoint_fails_clearly(tmp_path: Path, capsys):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    argv = ["run", "--object", "car", "--planner", "uncertainty-coverage", "--no-progress"]
    assert cli.main(argv + ["--model", str(bad), "--out", str(tmp_path / "a")]) == 2
    assert "broken.pt is not a torch checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()  # nothing written
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.evaluation.planner_comparison import mission_specs

    with pytest.raises(ArmNbvError, match="no such model checkpoint"):
        mission_specs(["car"], ["ur5"], ["uncertainty-probes"], [0], 4, model=str(tmp_path / "missing.pt"))
