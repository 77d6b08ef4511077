"""The toolkit's warning classes, importable without torch (the command line formats them).

``MissingExtra``, the error of an optional dependency that is not installed, lives with the
optional imports in ``thick_envs.common``.
"""
from __future__ import annotations


class RunWarning(UserWarning):
    """Something about a run folder worth knowing; the run goes on: settings that differ from the
    run being resumed (it keeps its own), a run folder from before ``run.json``, an unreadable
    evaluation history. ``thick`` prints each as one ``warning:`` line."""
