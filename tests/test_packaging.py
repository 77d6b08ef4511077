"""Packaging: the toolkit's import names clash with nothing a user has."""
from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_thick_agents_registers_every_task_despite_a_foreign_envs_package(tmp_path):
    foreign = tmp_path / "envs"
    foreign.mkdir()
    (foreign / "__init__.py").write_text("raise ImportError('the user\\'s own envs package was imported')\n")
    (tmp_path / "envs.py").write_text("raise ImportError('the user\\'s own envs.py was imported')\n")
    code = ("import sys; sys.path.insert(0, %r)\n"
            "import gymnasium as gym, thick_agents, thick_envs\n"
            "ids = sorted(k for k in gym.registry if k.startswith('thick/'))\n"
            "assert set(ids) == set(thick_envs.ENV_IDS) | set(thick_envs.EXTRA_IDS), ids\n"
            "env = gym.make('thick/Corridor-v0'); print(len(ids), env.reset(seed=0)[0].shape)\n") % str(tmp_path)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[0] == str(12 + 2 + 6) and "(64, 64, 3)" in proc.stdout   # paper, corridors, key corridors


def test_the_package_list_in_pyproject_matches_the_tree():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    mapped = {name: folder for name, folder in config["package-dir"].items()}
    on_disk = set()
    for top in ("thick_agents", *mapped):
        folder = ROOT / mapped.get(top, top)
        for init in folder.rglob("__init__.py"):
            rel = init.parent.relative_to(folder).parts
            on_disk.add(".".join((top, *rel)))
    assert listed == on_disk
