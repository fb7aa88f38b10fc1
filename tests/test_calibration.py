"""Calibration metrics: sparsification curves, AUSE, test-set drawing."""

from __future__ import annotations

import numpy as np
import pytest

from arm_nbv.evaluation.calibration import FRACTIONS, ause, draw_test_sets, sparsification_curve


def test_sparsification_curve_endpoints_and_hand_computed_values():
    err = np.array([4.0, 3.0, 2.0, 1.0])
    f = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    oracle = sparsification_curve(err, np.argsort(-err), f)
    np.testing.assert_allclose(oracle, [1.0, 0.8, 0.6, 0.4, 0.0])
    worst = sparsification_curve(err, np.argsort(err), f)
    np.testing.assert_allclose(worst, [1.0, 1.2, 1.4, 1.6, 0.0])


def test_ause_hand_computed():
    err = np.array([4.0, 3.0, 2.0, 1.0])
    f = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    # uncertainty ranks the pixels backwards: area of (worst − oracle) = 0.25 · (0.4 + 0.8 + 1.2)
    assert ause(-err, err, f) == pytest.approx(0.6)
    assert ause(err, err, f) == pytest.approx(0.0)
    assert ause(2 * err + 1, err, f) == pytest.approx(0.0)  # only the order matters


def test_ause_orders_good_random_and_bad_uncertainty():
    rng = np.random.default_rng(0)
    err = rng.gamma(0.5, size=(32, 32))
    noisy = err + rng.normal(0, 0.3, err.shape)
    random = rng.random(err.shape)
    a_perfect, a_noisy, a_random, a_bad = (ause(u, err) for u in (err, noisy, random, -err))
    assert a_perfect == pytest.approx(0.0, abs=1e-12)
    assert 0 < a_noisy < a_random < a_bad
    assert len(FRACTIONS) == 101 and FRACTIONS[1] == pytest.approx(0.01)


def test_zero_error_gives_zero_area():
    assert ause(np.random.default_rng(1).random(50), np.zeros(50)) == 0.0


def test_test_sets_are_distinct_views():
    sets = draw_test_sets(10, 100, 3, np.random.default_rng(0))
    assert sets.shape == (100, 4)
    assert all(len(set(row)) == 4 for row in sets)
    assert sets.min() >= 0 and sets.max() < 10
    np.testing.assert_array_equal(sets, draw_test_sets(10, 100, 3, np.random.default_rng(0)))
    with pytest.raises(ValueError, match="at least 4 views"):
        draw_test_sets(3, 1, 3, np.random.default_rng(0))


def test_both_calibration_writers_write_their_rows_table_and_figures(tmp_path):
    import csv
    import json

    from arm_nbv.evaluation.calibration import write_calibration
    from arm_nbv.evaluation.calibration_methods import write_methods

    rows = [{"object": "a", "srcc": 0.5, "ause": 0.1, "psnr": 20.0, "ssim": 0.7, "srcc_distance": 0.3,
             "psnr_nearest": 19.0, "views": 10}]
    write_calibration(tmp_path / "c", rows, {"srcc_mean": 0.5})
    with open(tmp_path / "c" / "calibration.csv") as f:
        assert list(csv.DictReader(f)) == [{k: str(v) for k, v in rows[0].items()}]
    assert json.loads((tmp_path / "c" / "calibration.json").read_text()) == {"srcc_mean": 0.5}
    assert "| a |" in (tmp_path / "c" / "calibration.md").read_text()
    methods = [{"object": "a", "srcc_ours": 0.8, "ause_ours": 0.2, "psnr_ours": 21.0}]
    write_methods(tmp_path / "m", methods, {"srcc_ours": 0.8}, {"ours": None})
    with open(tmp_path / "m" / "calibration_methods.csv") as f:
        assert next(csv.reader(f)) == ["object", "srcc_ours", "ause_ours", "psnr_ours"]
    assert json.loads((tmp_path / "m" / "calibration_methods.json").read_text()) == {"srcc_ours": 0.8,
                                                                                      "models": {"ours": None}}
    assert "| a | 0.80 | 0.20 | 21.00 |" in (tmp_path / "m" / "calibration_methods.md").read_text()
