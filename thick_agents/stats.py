"""Aggregate statistics as the field reports them (Agarwal et al., NeurIPS 2021, "Deep RL at the
Edge of the Statistical Precipice"), computed with their library ``rliable``.

Score matrix (rliable's convention): ``runs x tasks`` per algorithm. ``thick compare`` has one task,
so it is ``(n_seeds, 1)``, each entry one run's mean evaluation return (the mean over its
deterministic evaluation episodes). Unnormalised: all algorithms share the task.

- ``iqm_intervals``: the interquartile mean (``scipy.stats.trim_mean(x, 0.25)``: drops
  ``floor(n/4)`` runs at each end, so 10 runs keep the middle 6) with a 95 % stratified-bootstrap
  confidence interval (percentile method, ``rliable.library.get_interval_estimates``).
- ``improvement_probabilities``: P(X > Y), the probability that a run of X scores above a run of
  Y (Mann-Whitney U / (n_x n_y), ties count one half; 0.5 when the scores are identical), with a 95 %
  stratified-bootstrap CI (each algorithm's runs resampled independently).

Every estimate is drawn with the bootstrap seeded ``seed`` afresh (rliable 1.2 draws from the global
``np.random``, which is saved and restored around it), so a number does not depend on which other
algorithms are in the table, and the same runs give the same JSON. ``reps`` (2000 by
default) bootstrap replications keep it to about a second per algorithm or pair on one core. With
3 seeds the intervals are wide: that is what 3 seeds support.

rliable is the optional extra ``stats`` (``pip install thick-toolkit[stats]``); ``available()``
says whether it imports, and the functions raise an ImportError naming the extra when it does not.
"""
from __future__ import annotations

from thick_envs.common import install_hint, require

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

REPS = 2000
SEED = 0
CONFIDENCE = 0.95
WHAT = "IQM, its 95% CIs and the probability of improvement (rliable)"
INSTALL_HINT = install_hint("stats", WHAT)
METHOD = ("score: a run's mean evaluation return; score matrix runs x tasks (one task); IQM = 25% trimmed "
          "mean (rliable.metrics.aggregate_iqm); 95% CIs: stratified bootstrap, percentile method "
          "(rliable.library.get_interval_estimates); probability of improvement P(X > Y) = Mann-Whitney U / "
          "(n_X n_Y) (rliable.metrics.probability_of_improvement)")


def _rliable():
    require("rliable", "stats", WHAT)   # the package itself first (its submodules may be cached)
    return require("rliable.library", "stats", WHAT), require("rliable.metrics", "stats", WHAT)


def available() -> bool:
    """Whether rliable (and its arch/pandas stack) imports."""
    try:
        _rliable()
    except ImportError:
        return False
    return True


def version() -> str | None:
    try:
        from importlib.metadata import version as v

        return v("rliable") if available() else None
    except Exception:  # noqa: BLE001 - metadata missing: report unknown, not fail
        return None


def score_matrices(runs: Sequence[Mapping], score: str = "mean_return") -> dict[str, np.ndarray]:
    """``{algo: (n_runs, 1) array}`` of each run's ``score``, algorithms in first-seen order."""
    out: dict[str, list] = {}
    for r in runs:
        out.setdefault(r["algo"], []).append(float(r[score]))
    return {a: np.asarray(v, np.float64).reshape(-1, 1) for a, v in out.items()}


def _interval(scores, func, reps: int, seed: int):
    library, _ = _rliable()
    # rliable 1.2's stratified bootstraps draw their indices from the global np.random (their
    # random_state reaches only arch's own draws): seed it for this estimate, then put it back.
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        with warnings.catch_warnings():   # arch >= 6 deprecates random_state (rliable 1.2 still passes it)
            warnings.simplefilter("ignore", FutureWarning)
            point, ci = library.get_interval_estimates({"x": scores}, func, reps=reps,
                                                       confidence_interval_size=CONFIDENCE,
                                                       random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(state)
    lo, hi = np.asarray(ci["x"], np.float64).reshape(2, -1)[:, 0]
    return float(np.asarray(point["x"]).reshape(-1)[0]), [float(lo), float(hi)]


def iqm_intervals(scores: Mapping[str, np.ndarray], reps: int = REPS, seed: int = SEED) -> dict[str, dict]:
    """``{algo: {"iqm": x, "iqm_ci95": [lo, hi]}}`` for ``runs x tasks`` score matrices."""
    _, metrics = _rliable()
    iqm = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731 - rliable wants a 1-D array
    out = {}
    for algo, s in scores.items():
        point, ci = _interval(np.asarray(s, np.float64).reshape(len(s), -1), iqm, reps, seed)
        out[algo] = {"iqm": point, "iqm_ci95": ci}
    return out


def pair_key(x: str, y: str) -> str:
    """The JSON key of P(x > y)."""
    return f"{x}>{y}"


def improvement_probabilities(scores: Mapping[str, np.ndarray], reps: int = REPS, seed: int = SEED,
                              pairs: Sequence[tuple[str, str]] | None = None) -> dict[str, dict]:
    """``{"X>Y": {"p": P(X > Y), "ci95": [lo, hi]}}`` for every pair X before Y in ``scores``' order
    (``pairs`` to choose others). P(Y > X) = 1 - P(X > Y)."""
    _, metrics = _rliable()
    names = list(scores)
    pairs = pairs if pairs is not None else [(x, y) for i, x in enumerate(names) for y in names[i + 1:]]
    out = {}
    for x, y in pairs:
        sx, sy = (np.asarray(scores[a], np.float64).reshape(len(scores[a]), -1) for a in (x, y))
        p, ci = _interval([sx, sy], metrics.probability_of_improvement, reps, seed)
        out[pair_key(x, y)] = {"p": p, "ci95": ci}
    return out


def success_interval(successes: int, episodes: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % at the default z): ``successes`` of
    ``episodes`` independent episodes. It stays inside [0, 1] and is not empty at 0 or 1 of n,
    where the normal approximation (rate ± z·s.e.) collapses to a point. One formula; no
    extra needed."""
    if episodes <= 0 or not 0 <= successes <= episodes:
        raise ValueError(f"need 0 <= successes <= episodes and episodes > 0, got {successes} of {episodes}")
    p, n = successes / episodes, episodes
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))
