"""Issue #31's numerics, old against new, in one process (docs/results/floor.md).

    python docs/ab_numerics.py time PRESET ROUNDS [VARIANT ...]   # seconds per update, side by side
    python docs/ab_numerics.py tolerance VARIANT                  # worst deviation / allowed, 10 updates

``time``: the same agents (DreamerV2 and THICK Dreamer, ``PRESET``, filled as ``thick bench floor``
fills them) run their updates with the code's numerics swapped in turn, the order alternating
each round; it prints the median seconds per update of each variant and its ratio to the first.
A variant is ``new`` or a ``+``-joined set of ``oldsample`` (the comparison-count sample),
``oldmse`` (``0.5 * (m - t) ** 2``), ``oldelu`` (torch's ELU), ``oldadam`` (the for-loop AdamW);
default: all four old against new.

``tolerance``: ``tests/test_update_tolerance.py``'s ten updates with ``fused`` (this code),
``foreach`` or ``loop`` AdamW, or ``lr`` (the learning rates 1 % higher), against its reference.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

import thick_agents.nn.activation as activation
import thick_agents.nn.distributions as distributions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_update_tolerance as tol  # noqa: E402
from test_update_equivalence import _optimisers  # noqa: E402


def old_onehot_st(logits, sample=True):
    """``onehot_st`` of e96b2d5: the class by counting CDF entries below u."""
    probs = logits.softmax(-1)
    if sample:
        cdf = probs.cumsum(-1)
        u = (1.0 - torch.rand(cdf.shape[:-1] + (1,), dtype=cdf.dtype, device=cdf.device)) * cdf[..., -1:]
        idx = (cdf < u).sum(-1, keepdim=True)
    else:
        idx = probs.argmax(-1, keepdim=True)
    onehot = torch.zeros_like(probs).scatter_(-1, idx, 1.0)
    if not (probs.requires_grad and torch.is_grad_enabled()):
        return onehot
    return onehot + (probs - probs.detach())


def old_mse_nll(mean, target, event_dims=0):
    """``mse_nll`` of e96b2d5."""
    sq = 0.5 * (mean - target) ** 2
    return sq.sum(tuple(range(-event_dims, 0))) if event_dims else sq


NEW = {"onehot_st": distributions.onehot_st, "mse_nll": distributions.mse_nll, "elu": activation.elu}
OLD = {"onehot_st": old_onehot_st, "mse_nll": old_mse_nll, "elu": F.elu}


def set_variant(variant: str, agents) -> None:
    """Patch the numerics of ``variant`` into every module that imported them, and set each
    optimiser's ``fused`` flag."""
    parts = set(variant.split("+"))
    for name, flag in (("onehot_st", "oldsample"), ("mse_nll", "oldmse")):
        fn = OLD[name] if flag in parts else NEW[name]
        for mod in list(sys.modules.values()):
            if getattr(mod, "__name__", "").startswith("thick_agents") and getattr(mod, name, None) in (NEW[name], OLD[name]):
                setattr(mod, name, fn)
    activation.elu = OLD["elu"] if "oldelu" in parts else NEW["elu"]      # ELU.forward looks it up per call
    for agent in agents:
        for opt in _optimisers(agent).values():
            for group in opt.param_groups:
                group["fused"] = "oldadam" not in parts


def time_variants(preset: str, rounds: int, variants: list[str]) -> dict:
    from thick_agents.benchmarks.update_bench import ready_agents

    agents = ready_agents(["dreamer", "thick-dreamer"], "thick/KeyRoom-Fixed-S5-v0", preset, 0, "cpu", {})
    for v in variants:                                                   # a warm-up update each
        set_variant(v, agents.values())
        for agent in agents.values():
            agent.train()
    times = {(a, v): [] for a in agents for v in variants}
    for r in range(rounds):
        for v in variants if r % 2 == 0 else variants[::-1]:
            set_variant(v, agents.values())
            for a, agent in agents.items():
                start = time.perf_counter()
                agent.train()
                times[(a, v)].append(time.perf_counter() - start)
    out = {f"{a}/{v}": round(statistics.median(t), 4) for (a, v), t in times.items()}
    for a in agents:
        for v in variants[1:]:
            out[f"{a}/{v}/ratio"] = round(out[f"{a}/{v}"] / out[f"{a}/{variants[0]}"], 4)
    return {"preset": preset, "rounds": rounds, "threads": torch.get_num_threads(), **out}


def tolerance(variant: str) -> dict:
    def adjust(agent) -> None:
        for opt in _optimisers(agent).values():
            for group in opt.param_groups:
                if variant in ("foreach", "loop"):
                    group["fused"], group["foreach"] = False, variant == "foreach"
                elif variant == "lr":
                    group["lr"] *= 1.01

    ref, floor = tol._reference()
    out = {}
    for algo in sorted(tol.ALGOS):
        dev, lim = tol.deviations(tol.trajectory(algo, adjust=adjust), ref[algo]), tol.allowed(floor[algo])
        worst = max(dev, key=lambda k: (dev[k] / lim[k]).max())
        r = dev[worst] / lim[worst]
        out[algo] = {"worst": worst, "deviation_over_allowed": round(float(r.max()), 3), "update": int(r.argmax()) + 1}
    return {"variant": variant, **out}


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    if mode == "time":
        res = time_variants(args[0], int(args[1]), args[2:] or ["oldsample+oldmse+oldelu+oldadam", "new"])
    elif mode == "tolerance":
        res = tolerance(args[0])
    else:
        raise SystemExit(__doc__)
    print(json.dumps(res, indent=1))
