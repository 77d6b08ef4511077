"""rliable statistics in ``thick compare``: IQM with stratified-bootstrap 95 %
CIs and the probability of improvement, checked against hand-computed numbers; the figure and the
printed table from a fixed results dict; compare without rliable."""
from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from thick_agents import stats
from thick_agents.commands.compare import format_report
from thick_agents.compare import plot_comparison, report

# 10 runs (not divisible by 4): scipy.stats.trim_mean cuts int(0.25 * 10) = 2 runs at each end.
TEN = [0.9, 0.0, 0.35, 1.0, 0.1, 0.6, 0.3, 0.7, 0.5, 0.4]
TEN_IQM = (0.3 + 0.35 + 0.4 + 0.5 + 0.6 + 0.7) / 6            # sorted: drop 0.0, 0.1 and 0.9, 1.0
EIGHT = [5.0, 1.0, 2.0, 8.0, 3.0, 4.0, 7.0, 6.0]
EIGHT_IQM = (3.0 + 4.0 + 5.0 + 6.0) / 4                      # drop 1, 2 and 7, 8


def _runs(algo, returns):
    return [{"algo": algo, "seed": i, "train_s": 1.0, "mean_return": r, "success_rate": float(r > 0.45),
             "returns": [r]} for i, r in enumerate(returns)]


def test_iqm_is_the_hand_computed_interquartile_mean_and_its_ci_contains_it():
    est = stats.iqm_intervals(stats.score_matrices(_runs("a", TEN) + _runs("b", EIGHT)))
    assert list(est) == ["a", "b"]
    for algo, iqm in (("a", TEN_IQM), ("b", EIGHT_IQM)):
        lo, hi = est[algo]["iqm_ci95"]
        assert est[algo]["iqm"] == pytest.approx(iqm)
        assert lo < iqm < hi                                  # varied scores: a proper interval around it
    assert est["a"]["iqm_ci95"][0] > min(TEN) and est["a"]["iqm_ci95"][1] < max(TEN)
    assert stats.iqm_intervals({"a": np.array([[0.7]] * 3)})["a"] == {"iqm": pytest.approx(0.7),
                                                                      "iqm_ci95": [pytest.approx(0.7)] * 2}
    # a fixed bootstrap seed: the same runs give the same JSON, whatever else is in the table
    again = stats.iqm_intervals(stats.score_matrices(_runs("a", TEN)))
    assert again["a"] == est["a"]


def test_probability_of_improvement_hand_computed_clear_and_identical():
    m = stats.score_matrices(_runs("x", [1.0, 2.0, 3.0]) + _runs("y", [2.0, 2.0, 0.0]) + _runs("same", [1.0, 2.0, 3.0])
                             + _runs("better", [11.0, 12.0, 13.0]))
    poi = stats.improvement_probabilities(m, reps=500,        # fewer reps: the point estimates do not depend on them
                                          pairs=[("x", "y"), ("x", "same"), ("better", "x"), ("x", "better")])
    assert list(poi) == ["x>y", "x>same", "better>x", "x>better"]
    # P(x > y): x=1 beats 0 (1); x=2 ties 2, 2 and beats 0 (0.5+0.5+1); x=3 beats all (3): 6 of 9 pairs
    assert poi["x>y"]["p"] == pytest.approx(6 / 9)
    assert poi["x>same"]["p"] == 0.5
    assert poi["better>x"]["p"] > 0.9 and poi["better>x"]["ci95"] == [1.0, 1.0]
    assert poi["x>better"]["p"] == 0.0
    for v in poi.values():
        assert v["ci95"][0] <= v["p"] <= v["ci95"][1]
    default = stats.improvement_probabilities({k: m[k] for k in ("x", "y", "same")}, reps=200)
    assert list(default) == ["x>y", "x>same", "y>same"]       # every pair, first-listed algorithm first


def test_report_keeps_mean_se_adds_iqm_and_poi_and_the_figure_and_table_show_them(tmp_path):
    runs = _runs("dreamer", TEN) + _runs("random", [0.0] * 5 + [1.0] * 5)
    doc = report({"env": "thick/Corridor-v0", "steps": 200, "episodes": 20}, runs)
    a, b = doc["summary"]
    assert set(a) >= {"algo", "n_seeds", "mean_return", "stderr", "success_rate", "success_stderr", "train_s",
                      "iqm", "iqm_ci95"}
    assert a["mean_return"] == pytest.approx(np.mean(TEN)) and a["stderr"] == pytest.approx(np.std(TEN, ddof=1) / 10 ** .5)
    assert a["iqm"] == pytest.approx(TEN_IQM) and b["iqm"] == pytest.approx(0.5)   # 2 of 0, 3 of 0, 3 of 1, 2 of 1 kept
    assert list(doc["probability_of_improvement"]) == ["dreamer>random"]
    assert doc["statistics"]["reps"] == stats.REPS and doc["statistics"]["rliable"]
    png = plot_comparison(doc["summary"], tmp_path / "compare.png", "fixed numbers")
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] == 1000                 # two panels, 10 in at 100 dpi
    # the interval panel draws the dreamer CI bar in its colour (tab10's first, BGR ~ (180, 119, 31) at alpha 0.6)
    right = img[:, 500:].astype(int)
    assert (np.abs(right - np.array([0x1f, 0x77, 0xb4])[::-1] * 0.6 - 255 * 0.4).sum(-1) < 30).sum() > 200
    text = format_report({**doc, "json": "compare.json", "png": str(png)})
    assert "return IQM [95% CI]" in text
    lo, hi = a["iqm_ci95"]
    assert f"{TEN_IQM:.2f} [{lo:.2f}, {hi:.2f}]" in text
    p = doc["probability_of_improvement"]["dreamer>random"]
    assert f"P(dreamer > random) = {p['p']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}]" in text


def test_without_rliable_compare_reports_mean_se_and_says_how_to_get_the_intervals(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rliable", None)              # import rliable -> ImportError
    assert not stats.available()
    with pytest.raises(ImportError, match=r"thick-toolkit\[stats\]"):
        stats.iqm_intervals({"a": np.ones((3, 1))})
    doc = report({"env": "e", "steps": 1, "episodes": 1}, _runs("a", EIGHT))
    assert doc["summary"][0]["mean_return"] == pytest.approx(4.5)
    assert doc["summary"][0]["iqm"] is None and doc["summary"][0]["iqm_ci95"] is None
    assert doc["probability_of_improvement"] is None and "pip install thick-toolkit[stats]" in doc["statistics"]["note"]
    assert cv2.imread(str(plot_comparison(doc["summary"], tmp_path / "c.png", "t"))) is not None
    text = format_report({**doc, "json": "j", "png": "p"})
    assert "pip install thick-toolkit[stats]" in text and "4.50 ±" in text


def test_success_interval_is_wilsons():
    """Hand-computed: 17 of 20 -> centre (0.85 + 1.96²/40) / (1 + 1.96²/20) = 0.7936, half-width
    1.96 / 1.192 * sqrt(0.85 * 0.15 / 20 + 1.96² / 1600) = 0.1540; 0 of 20 keeps a band above 0."""
    from thick_agents.stats import success_interval

    low, high = success_interval(17, 20)
    assert abs(low - 0.6396) < 1e-4 and abs(high - 0.9476) < 1e-4
    assert success_interval(0, 20) == (0.0, pytest.approx(0.1611, abs=1e-4))
    assert success_interval(20, 20) == (pytest.approx(0.8389, abs=1e-4), 1.0)
    with pytest.raises(ValueError, match="successes"):
        success_interval(3, 2)
