"""Lint as a test: ``ruff check`` over the library, the environments and the tests.

The rule set lives in pyproject.toml ([tool.ruff]); a finding fails this test with ruff's own
report (file, line, rule), so ``ruff check thick_agents envs tests`` reproduces it.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name("ruff")
    if exe.exists():
        return [str(exe)]
    if shutil.which("ruff"):
        return [shutil.which("ruff")]
    pytest.fail("ruff not found: it is in the lint extra, part of [test] (pip install -e '.[test]')")


def test_ruff_check_passes():
    proc = subprocess.run([*_ruff(), "check", "--no-cache", "thick_agents", "envs", "tests"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"ruff check found problems:\n{proc.stdout}{proc.stderr}"


def test_code_speaks_of_behaviour_not_history():
    """No issue numbers or dates in the library's, the environments' or the tests' source: what
    changed and when belongs in CHANGELOG.md, a figure's date on its results page."""
    import re

    history = re.compile(r"issue\s*#\d+|\bissues?\s+\d+\b|\b20\d\d-\d\d-\d\d\b", re.IGNORECASE)
    found = [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
             for folder in ("thick_agents", "envs", "tests") for path in sorted((ROOT / folder).rglob("*.py"))
             for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1) if history.search(line)]
    assert not found, "history in the code (move it to CHANGELOG.md or a results page):\n" + "\n".join(found)
