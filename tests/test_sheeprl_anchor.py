"""The SheepRL anchor's orchestration (``make bench-sheeprl``), without SheepRL: the sides
alternate, SheepRL gets our sizes, and the medians and ratio are those of the rounds."""
from __future__ import annotations

import pytest

from thick_agents.benchmarks import sheeprl_anchor


def test_rounds_alternate_and_pass_our_sizes(monkeypatch, tmp_path):
    python = tmp_path / "python"
    python.write_text("")
    calls = []
    ours_s, sheep_s = iter([1.0, 3.0, 2.0]), iter([2.0, 2.0, 8.0])

    def fake_run(cmd, threads):
        calls.append(cmd)
        if cmd[0] == str(python):
            return {"s_per_update": next(sheep_s), "sheeprl": "0.8.4"}
        return {"s_per_update": next(ours_s), "sizes": {"deter": 256, "seq_len": 50}}

    monkeypatch.setattr(sheeprl_anchor, "_run", fake_run)
    out = sheeprl_anchor.bench(rounds=3, updates=2, threads=1, sheeprl_python=str(python), progress=False)
    sides = ["sheeprl" if c[0] == str(python) else "ours" for c in calls]
    assert sides == ["ours", "sheeprl", "sheeprl", "ours", "ours", "sheeprl"]
    first_sheep = calls[1]
    assert "--deter=256" in first_sheep and "--seq-len=50" in first_sheep
    assert [r["ours_s"] for r in out["rounds"]] == [1.0, 3.0, 2.0]
    assert out["ours_s"] == 2.0 and out["sheeprl_s"] == 2.0 and out["ratio"] == 1.0
    assert out["setup"]["sheeprl"] == "0.8.4"


def test_a_missing_sheeprl_environment_says_what_to_do(tmp_path):
    with pytest.raises(FileNotFoundError, match="make bench-sheeprl"):
        sheeprl_anchor.bench(sheeprl_python=str(tmp_path / "nope" / "python"), progress=False)
