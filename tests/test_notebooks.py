"""The notebooks are documentation that must keep working: each one runs end to end in a
Jupyter kernel (nbclient, the kernel named ``python3``), as a user runs it, on a tiny budget,
and is committed without outputs.

Budgets: every notebook reads its budget from environment variables in its first code cell
(``THICK_NOTEBOOK_STEPS`` env steps, ``THICK_NOTEBOOK_UPDATES`` world-model updates,
``THICK_NOTEBOOK_SEEDS`` seeds); unset,
they are the real budgets a user runs with. Here they are set tiny, so what the pictures show
is meaningless; the tests check that every cell runs, the pictures are drawn and the checks
inside the notebooks (asserts on shapes, save/load round trips, JSON keys) hold.
"""
from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK_DIR = Path(__file__).parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
# the notebooks that teach the method
EXPECTED = ("comparison", "inside-the-world-model", "planning", "quickstart", "thick-wrappers")
TINY = {"THICK_NOTEBOOK_STEPS": "60", "THICK_NOTEBOOK_UPDATES": "2", "THICK_NOTEBOOK_SEEDS": "2", "OMP_NUM_THREADS": "1",
        # the wrappers notebook draws a measured comparison from this hand-made horizon.json
        "THICK_HORIZON_JSON": str(Path(__file__).parent / "data" / "wrappers_horizon.json")}
# what each notebook must print (besides at least one picture): its own end-of-notebook check
MUST_PRINT = {
    "quickstart": ["loaded agent acts as the saved one", "THICK agent after"],
    "inside-the-world-model": ["context changes at", "high-level predictions"],
    "planning": ["THICK PlaNet subgoal", "PlaNet plan"],
    "comparison": ["compare.json", "IQM", "95 % CI", "P(thick-dreamer > dreamer)"],   # rliable's numbers
    "thick-wrappers": ["ThickFeatures observation", "ThickSubgoals observation", "PPO on ThickSubgoals",
                       "loaded PPO acts as the saved one", "ppo:subgoals  2 seeds: success 0.20, IQM 0.20"],
}
SENTINEL = "import sys; print('KERNEL-PREFIX', sys.prefix)"


def test_the_notebooks_are_there():
    assert tuple(p.stem for p in NOTEBOOKS) == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.get("outputs", []) == [], f"{path.name}: strip the outputs before committing"
            assert cell.get("execution_count") is None, f"{path.name}: strip the execution counts before committing"
    budget_cell = next(c for c in nb.cells if c.cell_type == "code").source
    assert "THICK_NOTEBOOK_" in budget_cell, f"{path.name}: its first code cell must read its budget"


def _children_cpu() -> float:
    """CPU seconds of the finished child processes (the kernel, once shut down, and its children)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _outputs(nb) -> tuple[str, int]:
    """All stream/text output of an executed notebook and the number of PNG pictures shown."""
    text, pictures = [], 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.output_type == "stream":
                text.append(out.text)
            elif out.output_type in ("execute_result", "display_data"):
                pictures += "image/png" in out.data
                text.append(out.data.get("text/plain", ""))
    return "".join(text), pictures


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_end_to_end_in_a_kernel(path, tmp_path, monkeypatch):
    for key, value in TINY.items():
        monkeypatch.setenv(key, value)                     # the kernel inherits this process's env
    monkeypatch.setenv("TMPDIR", str(tmp_path))             # the notebooks' scratch folders
    nb = nbformat.read(path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(SENTINEL))   # which python ran it
    client = NotebookClient(nb, kernel_name="python3", timeout=300,
                            resources={"metadata": {"path": str(tmp_path)}})  # the kernel's cwd
    start, cpu = time.perf_counter(), _children_cpu()
    client.execute()
    seconds, cpu = time.perf_counter() - start, _children_cpu() - cpu
    text, pictures = _outputs(nb)
    assert f"KERNEL-PREFIX {sys.prefix}" in text, (
        f"the python3 kernel ran another Python than this one ({sys.prefix}): {text[-300:]}")
    for needle in MUST_PRINT[path.stem]:
        assert needle in text, f"{path.name} did not print {needle!r}"
    assert pictures >= 1, f"{path.name} showed no picture"
    print(f"{path.name}: {seconds:.1f} s wall, {cpu:.1f} s CPU (kernel and its children)")
