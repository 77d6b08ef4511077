"""Training metrics: tensors to python floats in one conversion."""
from __future__ import annotations

import torch


def to_floats(values: dict[str, torch.Tensor | float]) -> dict[str, float]:
    """Metrics -> python floats, in the same order: the scalar tensors (float32 or integer, on
    one device) with one stacked conversion (one sync on an accelerator), python numbers as
    they are. ``float(t)`` of each tensor would give the same values, with a sync each."""
    keys = [k for k, v in values.items() if torch.is_tensor(v)]
    vals = torch.stack([values[k].detach().reshape(()).float() for k in keys]).tolist() if keys else []
    conv = dict(zip(keys, vals))
    return {k: conv[k] if k in conv else float(v) for k, v in values.items()}
