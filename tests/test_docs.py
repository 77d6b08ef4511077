"""The documentation site builds in strict mode, offline.

``mkdocs build --strict`` (mkdocs.yml at the repository root) into a temporary folder, with every
socket connection refused, so the build needs no network. Strict mode with the link validation of
mkdocs.yml turns a broken link, a missing anchor or a page missing from ``docs/`` into a failure;
the second test checks that it does, on a copy of the site with one of each broken.
"""
from __future__ import annotations

import logging
import shutil
import socket
from pathlib import Path

import pytest

# mkdocs, mkdocs-material and mkdocstrings[python]: the docs extra, part of [test]
from mkdocs.commands.build import build
from mkdocs.config import load_config
from mkdocs.exceptions import Abort

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def offline(monkeypatch):
    """Refuse every network connection made in this process."""
    def refuse(*args, **kwargs):
        raise OSError("test_docs: no network during the docs build")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)
    monkeypatch.setenv("NO_MKDOCS_2_WARNING", "1")


def _build(root: Path, site: Path) -> None:
    cfg = load_config(config_file=str(root / "mkdocs.yml"), strict=True, site_dir=str(site))
    build(cfg)


def test_site_builds_strict_offline(tmp_path, offline, caplog):
    site = tmp_path / "site"
    with caplog.at_level(logging.WARNING, logger="mkdocs"):
        _build(ROOT, site)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING], caplog.text
    for page in ("index.html", "getting-started/index.html", "reference/configuration/index.html",
                 "reference/cli/index.html", "reference/api/index.html", "results/contexts/index.html"):
        assert (site / page).is_file(), page
    # the generated references hold what the code defines
    assert "sparsity_scale" in (site / "reference/configuration/index.html").read_text()
    assert "thick bench zero-shot" in (site / "reference/cli/index.html").read_text()
    assert "fonts.googleapis.com" not in (site / "index.html").read_text()


def _copy_site_sources(dest: Path) -> Path:
    shutil.copy(ROOT / "mkdocs.yml", dest / "mkdocs.yml")
    shutil.copytree(ROOT / "docs", dest / "docs")
    for name in ("thick_agents", "envs", "CHANGELOG.md"):
        (dest / name).symlink_to(ROOT / name)
    return dest


@pytest.mark.parametrize("breakage", ["broken link", "missing page"])
def test_strict_build_fails_on_broken_docs(tmp_path, offline, breakage):
    (tmp_path / "src").mkdir()
    src = _copy_site_sources(tmp_path / "src")
    if breakage == "broken link":
        index = src / "docs" / "index.md"
        index.write_text(index.read_text() + "\nSee [nothing](no-such-page.md).\n")
    else:
        (src / "docs" / "planning.md").unlink()
    with pytest.raises(Abort):
        _build(src, tmp_path / "site")
