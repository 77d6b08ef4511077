"""Ten updates from one seed stay close to the recorded reference code (the speed tolerance).

Speed-ups that change the order of summation (fused kernels, batched heads, another memory
layout) cannot keep ``test_update_equivalence``'s bitwise-level pins. They are held to this
instead: over 10 updates on fixed batches from one seed, every loss stays within a relative
1e-4 of the recorded reference, and the gradient each optimiser steps with keeps a cosine of at
least 0.9999 to the reference's -- or within three times what the reference code itself does
when its weights are perturbed by one float32 ulp, where that is larger.

Why the second clause: the bare figure cannot tell rounding from a change of the maths. The
reference code with its weights multiplied by ``1 + 2**-23 N(0, 1)`` moves DreamerV2's
``ac/critic_loss`` by a relative 1.8e-4 at update 10 (both perturbation seeds; a categorical
sample near a CDF boundary flips at update 3 and the critic's small loss carries it), and so do
the exp-form ELU (1.8e-4) and torch's fused and foreach AdamW (1.8e-4), while a learning rate 1 %
higher misses the tolerance by a factor of 100 (DreamerV2) and 4000 (THICK Dreamer). THICK
Dreamer's floor is ~1e-7.

The reference (``data/update_tolerance.npz``) was recorded from commit e96b2d5, before the
faster numerics of docs/results/floor.md (CPU, torch 2.13, one thread), with
``python tests/test_update_tolerance.py --record`` run on that code. THICK Dreamer runs with
that code's high level (``config.SHARED_HIGH_LEVEL``: F one trunk with linear outputs, a
unit-variance Δτ, the mean over valid rows), not cpu-small's release-layout one that came later. Gradients are stored as count sketches
(``SKETCH`` signed buckets per optimiser): a sketch keeps inner products in expectation, so the
cosine of two sketches estimates the cosine of the gradients (1 - cos to ~10 % at these
sizes), without storing millions of numbers.
"""
import functools
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from test_update_equivalence import ENV, PRE_RELEASE_LAYERS, _optimisers, fixed_batch
from thick_agents import DreamerV2, ThickDreamer
from thick_agents.config import SHARED_HIGH_LEVEL

REFERENCE = Path(__file__).parent / "data" / "update_tolerance.npz"
UPDATES = 10
SKETCH = 256
LOSS_RTOL = 1e-4
MIN_COSINE = 0.9999
FLOOR_FACTOR = 3.0
ULP_SEEDS = (1, 2)
ALGOS = {"dreamer": DreamerV2, "thick-dreamer": functools.partial(ThickDreamer, **SHARED_HIGH_LEVEL)}   # as recorded


def _is_loss(key: str) -> bool:
    """The loss terms among ``train()``'s metrics: every world-model and high-level term, the
    actor's and the critics' losses."""
    group, name = key.split("/", 1)
    if group == "wm":
        return name == "loss" or name.startswith(("pred", "kl")) or name == "sparsity"
    if group == "hl":
        return name in ("loss", "state", "action", "time", "reward", "kl")
    return group == "ac" and name.endswith("loss")


def _sketcher(params: list[torch.Tensor], seed: int):
    """A count sketch of the concatenated ``params``' gradients into ``SKETCH`` buckets: each
    coordinate adds its value times a random sign to a random bucket (both fixed by ``seed``)."""
    gen = torch.Generator().manual_seed(seed)
    n = sum(p.numel() for p in params)
    bucket = torch.randint(0, SKETCH, (n,), generator=gen)
    sign = torch.randint(0, 2, (n,), generator=gen).to(torch.float64) * 2 - 1

    def sketch() -> np.ndarray:
        g = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params])
        return torch.zeros(SKETCH, dtype=torch.float64).index_add_(0, bucket, g.double() * sign).numpy()
    return sketch


def ulp_noise(seed: int):
    """An ``adjust`` for :func:`trajectory`: multiply every weight by ``1 + 2**-23 * N(0, 1)``
    (about one float32 ulp, the size of a rounding difference), drawn with ``seed``."""
    def adjust(agent) -> None:
        gen = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for p in agent.policy.parameters():
                p.mul_(1 + 2.0 ** -23 * torch.randn(p.shape, generator=gen))
    return adjust


def trajectory(algo: str, seed: int = 0, adjust=None) -> dict[str, np.ndarray]:
    """``UPDATES`` updates of a fresh cpu-small agent on the fixed batches ``fixed_batch(agent,
    seed + k)``, one thread: ``{"loss/<metric>": (UPDATES,), "grad/<optimiser>": (UPDATES,
    SKETCH)}``. ``adjust(agent)``, if given, runs first (e.g. :func:`ulp_noise`, or a changed
    optimiser setting)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)             # as recorded
    try:
        return _trajectory(algo, seed, adjust)
    finally:
        torch.set_num_threads(threads)


def _trajectory(algo: str, seed: int, adjust) -> dict[str, np.ndarray]:
    agent = ALGOS[algo](ENV, preset="cpu-small", seed=seed, **PRE_RELEASE_LAYERS)   # the reference's layers
    if adjust is not None:
        adjust(agent)
    out: dict[str, list] = {}

    def hook(key, sketch):
        def record(opt, args, kwargs):
            out.setdefault(f"grad/{key}", []).append(sketch())
        return record

    handles = []
    for i, (key, opt) in enumerate(_optimisers(agent).items()):
        params = [p for group in opt.param_groups for p in group["params"]]
        handles.append(opt.register_step_pre_hook(hook(key, _sketcher(params, 1000 + i))))
    batches = [fixed_batch(agent, seed + k) for k in range(UPDATES)]
    it = iter(batches)
    agent.replay.sample = lambda: next(it)
    torch.manual_seed(seed)
    for _ in range(UPDATES):
        for key, value in agent.train().items():
            if _is_loss(key):
                out.setdefault(f"loss/{key}", []).append(value)
    for h in handles:
        h.remove()
    agent.env.close()
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cosine of two ``(UPDATES, SKETCH)`` arrays (1 where both rows are zero)."""
    num = (a * b).sum(-1)
    den = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)


def deviations(got: dict, want: dict) -> dict[str, np.ndarray]:
    """Per key and update ``(UPDATES,)``: the relative error of each loss, 1 - cosine of each
    gradient."""
    assert set(got) == set(want), (sorted(set(got) - set(want)), sorted(set(want) - set(got)))
    return {k: (np.abs(got[k] - w) / np.maximum(np.abs(w), 1e-8) if k.startswith("loss/") else 1 - cosines(got[k], w))
            for k, w in want.items()}


def allowed(floor: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The deviation allowed per key and update: the issue's figure (relative 1e-4 of a loss,
    1 - cosine 1e-4 of a gradient), or ``FLOOR_FACTOR`` times the largest deviation that a one-ulp
    perturbation of the reference's weights causes in that key over the ten updates (``floor``),
    whichever is larger. The largest over the updates, not the one at each: where rounding
    flips a categorical sample is chance (DreamerV2's critic loss jumps at update 3 under every
    perturbation tried), so another machine's rounding may flip one at another update."""
    return {k: np.full_like(v, max(LOSS_RTOL if k.startswith("loss/") else 1 - MIN_COSINE, FLOOR_FACTOR * v.max()))
            for k, v in floor.items()}


def compare(got: dict, want: dict, floor: dict) -> dict:
    """What breaks the tolerance: ``{key: (worst deviation / allowed, its update)}``."""
    dev, lim = deviations(got, want), allowed(floor)
    bad = {}
    for k, d in dev.items():
        r = d / lim[k]
        if r.max() > 1:
            bad[k] = (float(r.max()), int(r.argmax()) + 1)
    return bad


def _reference() -> tuple[dict, dict]:
    """``(reference, floor)``, each ``{algo: {key: array}}``."""
    data = np.load(REFERENCE)          # sketches stored as float32, losses and floors as float64
    out: dict[str, dict[str, dict[str, np.ndarray]]] = {"ref": {}, "floor": {}}
    for name in data.files:
        if name == "meta":
            continue
        kind, algo, key = name.split(":", 2)
        out[kind].setdefault(algo, {})[key] = data[name].astype(np.float64)
    return out["ref"], out["floor"]


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_ten_updates_within_tolerance(algo):
    got = trajectory(algo)
    ref, floor = _reference()
    bad = compare(got, ref[algo], floor[algo])
    assert not bad, f"beyond the tolerance (worst deviation / allowed, update): {bad}"


def test_the_tolerance_can_fail():
    """A loss 3e-4 off at one update, and a gradient turned by 5 % of its length at another,
    are caught: the comparison is not blind."""
    ref, floor = _reference()
    want = ref["dreamer"]
    got = {k: v.copy() for k, v in want.items()}
    got["loss/wm/loss"][3] *= 1 + 3 * LOSS_RTOL
    rng = np.random.default_rng(0)
    g = got["grad/actor"]
    g[5] = g[5] + 0.05 * np.linalg.norm(g[5]) * rng.standard_normal(SKETCH) / np.sqrt(SKETCH)
    bad = compare(got, want, floor["dreamer"])
    assert set(bad) == {"loss/wm/loss", "grad/actor"} and bad["loss/wm/loss"][1] == 4 and bad["grad/actor"][1] == 6


def test_a_changed_learning_rate_is_caught():
    """A change of the maths, the world model's learning rate 1 % higher, breaks the tolerance
    within the ten updates."""
    def faster(agent) -> None:
        for group in agent.world_model.opt_low.param_groups:
            group["lr"] *= 1.01
    got = trajectory("dreamer", adjust=faster)
    ref, floor = _reference()
    assert compare(got, ref["dreamer"], floor["dreamer"])


def record() -> None:
    """Write the reference: one run as it is and two with one-ulp weight perturbations, whose
    larger deviation per key and update is the floor."""
    arrays = {}
    for algo in sorted(ALGOS):
        ref = trajectory(algo)
        floors = [deviations(trajectory(algo, adjust=ulp_noise(s)), ref) for s in ULP_SEEDS]
        for k, v in ref.items():
            arrays[f"ref:{algo}:{k}"] = v.astype(np.float32) if k.startswith("grad/") else v
            arrays[f"floor:{algo}:{k}"] = np.maximum.reduce([f[k] for f in floors])
    meta = {"torch": torch.__version__, "threads": 1, "updates": UPDATES, "sketch": SKETCH,
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "ulp_seeds": list(ULP_SEEDS)}
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, meta=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes, {len(arrays)} arrays)")


if __name__ == "__main__" and "--record" in sys.argv:
    record()
