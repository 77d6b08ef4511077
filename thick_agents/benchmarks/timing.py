"""What every timing benchmark needs: wait for the device before reading the clock."""
from __future__ import annotations

import torch


def sync(device: torch.device | str) -> None:
    """Block until ``device``'s queued work is done (a no-op on CPU, where ops are synchronous)."""
    device = torch.device(device)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
