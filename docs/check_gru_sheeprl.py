"""An outside check of the flat RSSM's cell (issue #43): this toolkit's ``gru: release`` cell with
LayerNorm (``thick_agents.nn.gru.ReleaseGRUCell(norm=True)``) against SheepRL 0.8.4's DreamerV2
cell (``sheeprl.models.models.LayerNormGRUCell`` with ``nn.LayerNorm(eps=LAYER_NORM_EPS)``, as its
``dreamer_v2/agent.py`` builds it), given the same weights and inputs.

    .venv/bin/python docs/check_gru_sheeprl.py [--sheeprl-python .venv-sheeprl/bin/python] [--steps 20]

``make bench-sheeprl`` (or its first step, ``make .venv-sheeprl/.sheeprl-installed``) builds the
SheepRL environment. This side draws the weights (Glorot, as ``init: tf``; a random LayerNorm
scale and shift, so that those count too), a batch of inputs and runs the cell ``--steps`` times,
feeding its own state back; the other side, in SheepRL's Python (which never imports this
toolkit), loads the same numbers into its cell -- whose dense layer reads [h, x], not [x, h], so
the weight's columns are swapped -- and runs the same steps. Prints one JSON object: the largest
absolute difference of the states over all steps, and SheepRL's version. Not part of
``make test``: it needs SheepRL's environment.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from thick_agents.nn.gru import ReleaseGRUCell
from thick_agents.nn.init import initialise

SHEEPRL_SIDE = r"""
import json, sys
import numpy as np, torch, sheeprl
from torch import nn
from sheeprl.models.models import LayerNormGRUCell
from sheeprl.algos.dreamer_v2.agent import LAYER_NORM_EPS
d = np.load(sys.argv[1])
I, H = d["x"].shape[-1], d["h0"].shape[-1]
cell = LayerNormGRUCell(I, H, bias=True, batch_first=False, layer_norm_cls=nn.LayerNorm,
                        layer_norm_kw={"eps": LAYER_NORM_EPS})
W = d["weight"]
with torch.no_grad():
    cell.linear.weight.copy_(torch.from_numpy(np.concatenate([W[:, I:], W[:, :I]], 1)))   # [h, x]
    cell.linear.bias.copy_(torch.from_numpy(d["bias"]))
    cell.layer_norm.weight.copy_(torch.from_numpy(d["ln_weight"]))
    cell.layer_norm.bias.copy_(torch.from_numpy(d["ln_bias"]))
    h = torch.from_numpy(d["h0"])
    out = []
    for t in range(d["x"].shape[0]):
        h = cell(torch.from_numpy(d["x"][t])[None], h[None])[0]      # SheepRL's 3-D call, sequence of 1
        out.append(h.numpy())
np.save(sys.argv[2], np.stack(out))
print(json.dumps({"sheeprl": sheeprl.__version__, "layer_norm_eps": LAYER_NORM_EPS}))
"""


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sheeprl-python", default=".venv-sheeprl/bin/python")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--input", type=int, default=256, help="the GRU's input (the RSSM's hidden layer)")
    ap.add_argument("--deter", type=int, default=256)
    args = ap.parse_args(argv)
    if not Path(args.sheeprl_python).exists():
        sys.exit(f"error: {args.sheeprl_python} not found: build SheepRL's environment first "
                 f"(make .venv-sheeprl/.sheeprl-installed)")
    torch.manual_seed(0)
    cell = initialise(ReleaseGRUCell(args.input, args.deter, norm=True), "tf")
    with torch.no_grad():
        cell.layer.bias.normal_(0, 0.1)
        cell.norm.weight.uniform_(0.5, 1.5)
        cell.norm.bias.normal_(0, 0.1)
        x = torch.randn(args.steps, args.batch, args.input)
        h = torch.zeros(args.batch, args.deter)
        h0, ours = h.clone(), []
        for t in range(args.steps):
            h = cell(x[t], h)
            ours.append(h.numpy())
    ours = np.stack(ours)
    with tempfile.TemporaryDirectory() as tmp:
        data, theirs_path = Path(tmp) / "in.npz", Path(tmp) / "out.npy"
        np.savez(data, weight=cell.layer.weight.detach().numpy(), bias=cell.layer.bias.detach().numpy(),
                 ln_weight=cell.norm.weight.detach().numpy(), ln_bias=cell.norm.bias.detach().numpy(),
                 x=x.numpy(), h0=h0.numpy())
        proc = subprocess.run([args.sheeprl_python, "-c", SHEEPRL_SIDE, str(data), str(theirs_path)],
                              capture_output=True, text=True, check=True)
        side = json.loads(proc.stdout.strip().splitlines()[-1])
        theirs = np.load(theirs_path)
    diff = np.abs(ours - theirs)
    out = {**side, "steps": args.steps, "batch": args.batch, "input": args.input, "deter": args.deter,
           "max_abs_diff": float(diff.max()), "max_abs_diff_step1": float(diff[0].max()),
           "state_abs_max": float(np.abs(ours).max()), "float32_eps": float(np.finfo(np.float32).eps),
           "match": bool(diff.max() < 1e-5)}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
