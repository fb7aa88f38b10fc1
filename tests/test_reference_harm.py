"""experiments/reference_harm.py: the test views it redraws are the comparison's own, so a
test view whose 5 nearest images did not change keeps its PSNR exactly."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np

from tiny_model import save_tiny_model

_SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "reference_harm.py"


def _module():
    spec = importlib.util.spec_from_file_location("reference_harm", _SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_only_test_views_whose_nearest_images_changed_move(tmp_path, capsys):
    from arm_nbv.cli import main

    model = save_tiny_model(tmp_path / "tiny.pt", steps=4)
    out = tmp_path / "eval"
    assert main(["eval", "planners", "--objects", "random:900", "--seeds", "1", "--budget", "9", "--test-views", "8",
                 "--resolution", "16", "16", "--candidates", "8", "--eval-every", "2", "--eval-from", "3",
                 "--planners", "max-view-distance", "--model", str(model), "--out", str(out),
                 "--processes", "1"]) == 0
    capsys.readouterr()
    harm = _module()
    (result,) = sorted((out / "results").glob("*.json"))
    n_views = json.loads(result.read_text())["result"]["n_views"]
    assert n_views[:2] == [3, 5]
    # from 3 to 5 views every test view's 5 nearest grow by the 2 new views
    early = harm.changes(str(result), (3, 5))
    assert len(early) == 8 and all(r["changed"] and len(r["entered"]) == 2 for r in early)
    assert all(np.isnan(r["higher_deg"]) for r in early)  # nothing displaced
    # from 7 to 9 views, the sets that stay the same keep their PSNR to the last digit
    later = harm.changes(str(result), (7, 9))
    same = [r for r in later if not r["changed"]]
    moved = [r for r in later if r["changed"]]
    assert same and moved
    assert all(r["delta"] == 0.0 for r in same)
    assert any(r["delta"] != 0.0 for r in moved)
    assert all(np.isfinite(r["higher_deg"]) for r in moved) and all(np.isnan(r["higher_deg"]) for r in same)
