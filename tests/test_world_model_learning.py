"""The THICK world model learns *when* to update its context, and its high level learns *what*
the state before a context change looks like, on a task made to be learnable on CPU.

Task (``switch_world``): a 4-cell corridor; presses on the end cells flip a hidden bit b, which a
big lamp shows except while the agent stands on a switch. The flip times are known, so we can
check that (a) the context c changes (GateL0RD gate Λ_t > 0) at the flips and rarely elsewhere,
and (b) the high level, asked at every step t whose segment ends in a flip, predicts on which
side of the corridor (i.e. on which switch) the agent will stand just before that flip
(the decoded z_{τ-1} of Eq. 11's target) better than the majority class of that target.

Training: ``sparsity_scale: auto`` with ``target_change_rate`` 0.1 (about the flip rate), the
surrogate gate gradient and a slow dual step (``sparsity_lr`` 0.003), *starting with every gate
shut* (gate biases -1). No warm-up and no β schedule: the adaptive β first turns negative and
reopens the gates (with the exact ReTanh gradient they would stay shut for ever), the model learns
to use c while they are open, then β turns positive and closes them everywhere but at the flips.
Before this mode existed the test needed a recipe (β^sparse = 0 for 400 updates, then 1): with any
fixed β^sparse > 0 from the first update the gates close before the model has learned anything
the context could carry, and never reopen.

Budget: 1000 updates of a small model (batch 16 x 16 steps), ~2 min on 1 CPU thread. Numbers when
this test was written (held-out batch of 64 x 32 steps; chance = majority class of the target):

    seed  near_flip  rate_elsewhere  recall  hl_acc  hl_chance  (training rate, last 200 updates)
    0     1.00       0.00            1.00    0.70    0.59       0.10
    1     0.54       0.11            1.00    0.70    0.51       0.17 (still closing)
    2     1.00       0.00            1.00    0.70    0.53       0.08

Seed 1 meets recall and the high-level margin but not yet (a)'s precision: its β was still
rising at update 1000. A faster dual step (``sparsity_lr`` 0.01) or 0.05 reaches the target
rate sooner but leaves the changes misplaced (seed 0: near_flip 0.52 and 0.0, recall 0.56 and
0.0; at 0.05 the rate jumps between 0 and 1): the model needs the long open phase to learn what
c should carry.

Besides the majority class, ``hl_same_side`` (predict the switch on the agent's current side, i.e.
the Bayes-optimal rule given the current cell) is reported for information.
"""
import numpy as np
import pytest
import torch

import switch_world as sw
from switch_world import N_CELLS, SEED, TARGET_RATE, UPDATES   # trained once per session (conftest.py)
from thick_agents.world_model import segment
from thick_agents.world_model.gatel0rd import context_changed

EVAL_B, EVAL_T = 64, 32          # held-out evaluation batch (longer sequences than in training)

MIN_NEAR_FLIP = 0.6              # (a) share of context changes within ±1 step of a flip
MAX_RATE_ELSEWHERE = 0.1         # (a) change rate on steps farther than 1 step from any flip
MIN_RECALL = 0.8                 # (a) share of flips with a change within ±1 step
HL_MARGIN = 0.05                 # (b) high-level accuracy over the majority-class chance


def _within_one(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


@torch.no_grad()
def evaluate(model, seed: int = SEED) -> dict:
    batch = sw.make_batch(np.random.default_rng(10_000 + seed), EVAL_B, EVAL_T, N_CELLS)
    was_training = model.training            # the session's switch_world_model is shared: leave it as found
    model.eval()
    try:
        posts, _ = model.observe(batch, sample=False, noise=False)
        change = context_changed(posts["gate"]).numpy()
        change[:, 0] = False                                  # step 0 is an episode start
        flip, steps = batch["flip"], np.ones_like(batch["flip"])
        steps[:, 0] = False
        near = _within_one(flip)
        far = steps & ~near
        m = dict(n_changes=int(change.sum()), n_flips=int(flip.sum()),
                 near_flip=float((change & near).sum() / max(change.sum(), 1)),
                 rate_elsewhere=float((change & far).sum() / far.sum()),
                 recall=float((_within_one(change) & flip).sum() / max(flip.sum(), 1)))

        # (b) high-level prediction of the state before the next context change (prior q(A|c,z))
        seg = segment(torch.from_numpy(change), None, 0.99, None, torch.from_numpy(batch["is_first"]))
        tau = seg.tau.numpy().clip(0, EVAL_T - 1)
        bi = np.arange(EVAL_B)[:, None].repeat(EVAL_T, 1)
        sel = seg.valid.numpy() & flip[bi, tau]               # segments that end in a true flip
        c, z = posts["c"], posts["z"]
        hl = model.high_level
        A = torch.nn.functional.one_hot(hl.prior_logits(c, z).argmax(-1), hl.n_actions).float()
        z_logits = hl.predict(A, c, z)["z_logits"]
        z_hat = torch.nn.functional.one_hot(z_logits.argmax(-1), hl.n_cls).float().flatten(-2)
        image = model.coarse_heads.decoder(torch.cat([c, z_hat], -1)).numpy()
        pred_right = sw.agent_cell(image, N_CELLS)[sel] >= N_CELLS / 2
        true_right = batch["pos"][bi, (tau - 1).clip(0)][sel] >= N_CELLS / 2
        now_right = batch["pos"][sel] >= N_CELLS / 2
        m.update(hl_n=int(sel.sum()), hl_acc=float((pred_right == true_right).mean()) if sel.any() else 0.0,
                 hl_chance=float(max(true_right.mean(), 1 - true_right.mean())) if sel.any() else 1.0,
                 hl_same_side=float((now_right == true_right).mean()) if sel.any() else 1.0)  # info only
    finally:
        model.train(was_training)
    return m


@pytest.fixture(scope="module")
def metrics(switch_world_model):
    return evaluate(switch_world_model)


def test_context_changes_concentrate_at_the_flips(metrics):
    msg = f"after {UPDATES} updates (seed {SEED}): {metrics}"
    assert metrics["n_changes"] > 0, msg
    assert metrics["near_flip"] >= MIN_NEAR_FLIP, msg
    assert metrics["rate_elsewhere"] <= MAX_RATE_ELSEWHERE, msg
    assert metrics["recall"] >= MIN_RECALL, msg


def test_high_level_predicts_the_pre_flip_state_better_than_chance(metrics):
    msg = f"after {UPDATES} updates (seed {SEED}): {metrics}"
    assert metrics["hl_n"] >= 100, msg
    assert metrics["hl_acc"] >= metrics["hl_chance"] + HL_MARGIN, msg


def test_adaptive_sparsity_reopens_shut_gates_and_tracks_the_target(switch_world_model):
    rates = np.asarray(switch_world_model.change_rates)
    assert rates[0] == 0.0, "the model must start with every gate shut"
    assert rates.max() > 0.5, "the gates must reopen"
    late = float(rates[-200:].mean())
    assert abs(late - TARGET_RATE) <= 0.4 * TARGET_RATE, f"training change rate {late:.3f} vs {TARGET_RATE}"
    assert switch_world_model.sparsity_scale().item() > 0      # sparse again: β is a penalty at the end


# ---- cpu-small's own gate (one hidden layer in g^p and g^g), on two seeds ---------------------
# Measured when written (1000 updates, one thread, ~2.5 min each): seed 0 near_flip 1.00,
# rate_elsewhere 0.000, recall 1.00, hl_acc 0.702 (majority 0.590, same side 0.702); seed 1 0.83,
# 0.025, 1.00, 0.705 (0.555, 0.705). The data's policy is memoryless (i.i.d. actions), so which
# switch is pressed next depends on the history only through the current cell: "the switch on the
# agent's current side" (hl_same_side) is the Bayes-optimal prediction, and no predictor can beat
# it. The high level must reach it; one that predicts the majority side, or a switch at random,
# falls short of it by 0.1 or more on these seeds.
SAME_SIDE_TOLERANCE = 0.02


@pytest.fixture(scope="module", params=[0, 1], ids=["seed0", "seed1"])
def default_gate_metrics(request):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = sw.train_model(seed=request.param, gate_layers=1, **sw.RECORDED_HL_INIT)   # switch_world.py says why
    finally:
        torch.set_num_threads(threads)
    return request.param, evaluate(model)


def test_default_gate_changes_at_the_flips_on_two_seeds(default_gate_metrics):
    seed, m = default_gate_metrics
    msg = f"cpu-small's gate, seed {seed}: {m}"
    assert m["near_flip"] >= MIN_NEAR_FLIP, msg
    assert m["rate_elsewhere"] <= MAX_RATE_ELSEWHERE, msg
    assert m["recall"] >= MIN_RECALL, msg


def test_default_gate_high_level_reaches_the_bayes_optimal_rule(default_gate_metrics):
    seed, m = default_gate_metrics
    msg = f"cpu-small's gate, seed {seed}: {m}"
    assert m["hl_n"] >= 100, msg
    assert m["hl_same_side"] >= m["hl_chance"] + HL_MARGIN, msg      # the baseline itself is informative
    assert m["hl_acc"] >= m["hl_same_side"] - SAME_SIDE_TOLERANCE, msg
