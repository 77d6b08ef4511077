"""``make bench-gpu`` never depends on a GPU: without one it says so and exits 0; its summary
reads pytest's counts."""
import json

import pytest
import torch

from thick_agents.benchmarks import gpu_check


def test_without_a_gpu_it_says_so_and_exits_0(monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu_check.main() == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["gpu"] is None and "no CUDA device" in summary["note"]
    assert "tests" not in summary and "floor" not in summary


@pytest.mark.parametrize("line, want", [
    ("5 passed, 2 skipped in 3.1s", {"passed": 5, "failed": 0, "skipped": 2, "errors": 0}),
    ("1 failed, 4 passed, 1 error in 9s", {"passed": 4, "failed": 1, "skipped": 0, "errors": 1}),
])
def test_pytest_counts(line, want):
    assert gpu_check._pytest_counts(line) == want


def test_a_failing_gpu_test_run_fails_the_check(monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i: "fake GPU")
    monkeypatch.setattr(gpu_check, "run_tests", lambda timeout_s: {"rc": 1, "failed": 1})
    monkeypatch.setattr(gpu_check, "run_floor", lambda: {"error": "not run"})
    assert gpu_check.main() == 1
    assert json.loads(capsys.readouterr().out)["gpu"] == "fake GPU"
