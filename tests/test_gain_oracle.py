"""experiments/gain_oracle.py and fit_gain_model.py: the fit recovers a known score, the
rules are judged against the best candidate, and the oracle takes the view of largest gain."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

_ROOT = Path(__file__).resolve().parents[1] / "experiments"


def _module(name):
    spec = importlib.util.spec_from_file_location(name, _ROOT / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


fit = _module("fit_gain_model")


def _steps(rng, n_steps=40, k=8, weights=(0.0, 0.5, 0.0, 0.0, -1.0), noise=0.0):
    steps = []
    for s in range(n_steps):
        x = rng.normal(size=(k, len(fit.FEATURES)))
        gain = x @ np.array(weights) + noise * rng.normal(size=k)
        steps.append({"object": f"o{s % 4}", "n_views": 2 + s % 10, "candidates": [
            {**{f: float(v) for f, v in zip(fit.FEATURES, row)}, "gain_db": float(g)} for row, g in zip(x, gain)]})
    return steps


def test_the_within_step_fit_recovers_a_linear_score_and_picks_the_best():
    steps = _steps(np.random.default_rng(0))
    w = fit.fit(steps, alpha=1e-6)
    # features are standardised within each step, so the weights come back scaled by the
    # spread of each feature in the step; their ratio and signs are those given
    assert w[1] > 0 > w[4] and w[4] / w[1] == pytest.approx(-2.0, rel=0.15)
    assert np.abs(w[[0, 2, 3]]).max() < 0.05 * abs(w[4])
    gain, regret, hit = fit.evaluate(steps, lambda s, x: int(np.argmax(x @ w)))
    spread = np.mean([max(g) - np.mean(g) for g in ([c["gain_db"] for c in s["candidates"]] for s in steps)])
    # the ranking within a step is that of the true score up to each step's own feature spreads
    assert regret < 0.05 * spread and hit >= 0.8
    # the wrong sign takes (nearly) the smallest gain of every step
    worst = fit.evaluate(steps, lambda s, x: int(np.argmin(x @ w)))
    smallest = np.mean([min(c["gain_db"] for c in s["candidates"]) for s in steps])
    assert worst[0] - smallest < 0.05 * spread


def test_the_command_prints_the_rules_then_the_weights(tmp_path, capsys, monkeypatch):
    path = tmp_path / "candidates.jsonl"
    path.write_text("".join(json.dumps(s) + "\n" for s in _steps(np.random.default_rng(1), noise=0.1)))
    monkeypatch.setattr("sys.argv", ["fit_gain_model.py", str(path)])
    fit.main()
    out = capsys.readouterr().out.strip().splitlines()
    last = json.loads(out[-1])
    assert last["features"] == list(fit.FEATURES) and last["gain_best"] >= last["gain_fitted"] > last["gain_mvd_rad"]
    assert any(line.startswith("| elevation |") for line in out)


def test_the_fit_takes_the_features_it_is_given_and_refuses_a_missing_one(tmp_path, capsys, monkeypatch):
    steps = _steps(np.random.default_rng(2), weights=(0.0, 0.0, 0.0, 0.0, 0.0), noise=1.0)  # gains from no feature
    for s in steps:  # but a newer feature that is the gain
        for c in s["candidates"]:
            c["probe_easy_rad"] = c["gain_db"]
    path = tmp_path / "candidates.jsonl"
    path.write_text("".join(json.dumps(s) + "\n" for s in steps))
    monkeypatch.setattr("sys.argv", ["fit_gain_model.py", str(path), "--features", "probe_cov_rad", "probe_easy_rad"])
    fit.main()
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["features"] == ["probe_cov_rad", "probe_easy_rad"]
    assert last["gain_probe_easy_rad"] == pytest.approx(last["gain_best"])
    assert last["gain_best"] > last["gain_probe_cov_rad"] + 0.5
    monkeypatch.setattr("sys.argv", ["fit_gain_model.py", str(path), "--features", "probe_red_rad"])
    with pytest.raises(SystemExit, match="no feature probe_red_rad"):
        fit.main()


@pytest.mark.slow
def test_following_probe_coverage_scores_its_screen_on_its_own_missions(tmp_path, monkeypatch):
    """``--follow probe-coverage``: the mission is that planner's own, view for view, and
    every screened candidate has the network's features beside its gain."""
    from arm_nbv.evaluation.planner_comparison import PlannerMission, mission_specs

    oracle = _module("gain_oracle")
    settings = ["--budget", "4", "--test-views", "4", "--resolution", "12", "12", "--eval-every", "1",
                "--eval-from", "2"]
    out = tmp_path / "follow"
    monkeypatch.setattr("sys.argv", ["gain_oracle.py", "--objects", "random:950", *settings, "--oracle-views", "4",
                                     "--oracle-resolution", "12", "12", "--screen", "2", "--follow", "probe-coverage",
                                     "--out", str(out)])
    oracle.main()
    (followed,) = [json.loads(p.read_text())["result"] for p in (out / "results").glob("*.json")]
    (spec,) = mission_specs(["random:950"], ["ur5"], ["probe-coverage"], [0], 4, test_views=4, resolution=(12, 12),
                            eval_every=1, eval_from=2)
    own = PlannerMission()(spec)
    np.testing.assert_array_equal(followed["collected_camera_to_world"], own["collected_camera_to_world"])
    assert followed["test_views_sha"] == own["test_views_sha"]
    steps = [json.loads(line) for line in (out / "candidates.jsonl").read_text().splitlines()]
    assert [s["n_views"] for s in steps] == [2, 3]
    for s in steps:
        for c in s["candidates"]:
            assert c["probe_easy_rad"] >= 0 and c["probe_red_rad"] >= 0 and np.isfinite(c["gain_db"])
    assert len({c["gain_db"] for s in steps for c in s["candidates"]}) > 2


@pytest.mark.slow
@pytest.mark.parametrize("without_arm", [False, True])
def test_the_oracle_takes_the_candidate_whose_image_raises_the_test_views_most(tmp_path, monkeypatch, without_arm):
    """Also when the arm is left out of the references: the oracle's renders and the
    evaluation's must leave it out alike for its gain to be the measured one."""
    oracle = _module("gain_oracle")
    out = tmp_path / "oracle"
    monkeypatch.setattr("sys.argv", ["gain_oracle.py", "--objects", "random:950", "--budget", "4", "--test-views", "6",
                                     "--resolution", "12", "12", "--eval-every", "1", "--eval-from", "2",
                                     "--screen", "2", "--on-test-views", "--out", str(out)]
                        + (["--references-without-arm"] if without_arm else []))
    oracle.main()
    steps = [json.loads(line) for line in (out / "candidates.jsonl").read_text().splitlines()]
    assert [s["n_views"] for s in steps] == [2, 3]
    for s in steps:
        gains = [c["gain_db"] for c in s["candidates"]]
        assert 2 <= len(gains) <= 4 and s["mvd_choice_in_screen"]
    (result,) = [json.loads(p.read_text()) for p in (out / "results").glob("*.json")]
    assert result["spec"]["settings"].get("references_without_arm", False) is without_arm
    psnr = [float(np.mean(v)) for v in result["result"]["psnr"]]
    assert result["result"]["n_views"] == [2, 3, 4]
    # on the test views themselves, the step's best gain is what the evaluation measured
    # from 2 to 3 views (the capture noise of the mission's image aside)
    # the oracle renders the test views as the evaluation does (with the arm left out alike)
    assert steps[0]["base_psnr"] == pytest.approx(float(np.nanmean(result["result"]["psnr"][0])), abs=1e-3)
    best = max(c["gain_db"] for c in steps[0]["candidates"])
    assert psnr[1] - psnr[0] == pytest.approx(best, abs=0.25)


def test_the_report_pairs_the_oracle_with_the_reference_on_the_same_test_views(tmp_path, capsys):
    oracle = _module("gain_oracle")

    def write(folder, planner, obj, sha, psnr):
        (folder / "results").mkdir(parents=True, exist_ok=True)
        record = {"spec": {"object": obj, "seed": 0, "planner": planner}, "status": "ok",
                  "result": {"n_views": [2, 4, 6], "test_views_sha": sha, "psnr": [[p, p] for p in psnr]}}
        (folder / "results" / f"{obj}-{Path(planner).stem}.json").write_text(json.dumps(record))

    ours, ref = tmp_path / "oracle", tmp_path / "reference"
    for obj, up in (("a", (1.0, 2.0, 3.0)), ("b", (0.0, 1.0, 1.0))):
        write(ours, "experiments/planner_variants/gain_oracle.yaml", obj, obj, [20 + u for u in up])
        write(ref, "max-view-distance", obj, obj, [20.0, 20.0, 20.0])
    write(ref, "max-view-distance-paper", "a", "a", [0.0, 0.0, 0.0])  # another planner: not the reference
    write(ours, "experiments/planner_variants/gain_oracle.yaml", "c", "c", [30.0, 30.0, 30.0])  # no pair
    write(ref, "max-view-distance", "c", "other test views", [20.0, 20.0, 20.0])
    # a test view the arm fills has no PSNR: it is left out of its mission's mean, as eval planners does
    record = json.loads((ref / "results" / "b-max-view-distance.json").read_text())
    record["result"]["psnr"][2] = [20.0, float("nan")]
    (ref / "results" / "b-max-view-distance.json").write_text(json.dumps(record))
    rows = oracle.report(ours, ref)
    assert rows["2"]["mean"] == pytest.approx(0.5) and rows["2"]["pairs"] == 2
    assert rows["6"]["mean"] == pytest.approx(2.0) and rows["6"]["wins"] == 2
    # over the mission: the numbers of views from 4, (2.5 + 1.0) / 2
    assert rows["mission"]["mean"] == pytest.approx(1.75)
    assert "2 pairs" in capsys.readouterr().out
    # against another planner, its missions spread over two outputs
    other = tmp_path / "more"
    write(other, "max-view-distance-paper", "b", "b", [21.0, 21.0, 21.0])
    rows = oracle.report(ours, [ref, other], "max-view-distance-paper")
    assert rows["2"]["pairs"] == 2 and rows["2"]["mean"] == pytest.approx((21.0 + (-1.0)) / 2)
    assert rows["6"]["mean"] == pytest.approx((23.0 + 0.0) / 2)
    with pytest.raises(SystemExit, match="uncertainty missions"):
        oracle.report(ours, [ref, other], "uncertainty")
    # the oracle's missions spread over two outputs as well: c pairs now
    later = tmp_path / "oracle_c"
    write(later, "experiments/planner_variants/gain_oracle.yaml", "c", "other test views", [30.0, 30.0, 30.0])
    rows = oracle.report([ours, later], ref)
    assert rows["2"]["pairs"] == 3 and rows["2"]["mean"] == pytest.approx((1.0 + 0.0 + 10.0) / 3)
