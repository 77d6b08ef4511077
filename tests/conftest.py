"""Shared fixtures. ``switch_world_model``: the switch-world THICK model, trained once per
session (~80 s) and used by the world-model learning tests and the THICK PlaNet end-to-end test."""
import pytest
import torch

import switch_world as sw


@pytest.fixture(scope="session")
def switch_world_model():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)                                  # reproducible and contention-proof
    try:
        model = sw.train_model()
    finally:
        torch.set_num_threads(threads)
    model.eval()
    return model
