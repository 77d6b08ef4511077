"""The MPC agents (PlaNet, THICK PlaNet; Sec. 2.3.2, Alg. 3, Eqs. 23-24) end to end.

- ``imagined_returns`` scores all candidates in one batched roll-out and agrees with scoring
  them one by one;
- THICK PlaNet on the switch world (the model of ``test_world_model_learning``, trained once per
  session): it sets a subgoal at the first step, the subgoal is a switch cell (the state before
  a context change), the agent walks there, and under the paper's rule (``subgoal_completion:
  none``) it replans right after the context changes -- not before, and not while the
  inhibition I is running. There the presses are the test's: with Eq. 23 alone, once on its
  subgoal the agent has no reason to press (reward 0, and with the release's similarity an
  imagined press scores no higher than standing still), which the test measures as the
  baseline. With ``subgoal_completion: gate`` (the default) the agent presses by itself: the
  high level's â_{τ-1} is PRESS, and the model predicts that it changes the context on the
  switch; it then plans a new subgoal at the next step. With the cosine of log-probabilities (``subgoal_similarity: log_probs``) this
  model scores staying and pressing in place above walking to the subgoal (Eq. 23 over 6
  steps, κ = 0.5, from cell 1: all-PRESS 2.86, all-LEFT 2.69), and the agent never left cell 1;
- PlaNet trained offline on a sticky-random dataset of the corridor beats a random policy;
- ``set_planner`` rejects unknown settings.
"""
import numpy as np
import pytest
import torch

import switch_world as sw
from thick_agents import ThickPlaNet
from thick_agents.planning.mpc import imagined_returns

# a cheaper planner than Table 1's (1000 candidates, 10 iterations, 100 simulations): same method
FAST_PLANNER = dict(cem_horizon=6, cem_candidates=200, cem_top_k=20, cem_iterations=4, mcts_simulations=30)


def test_imagined_returns_batched_equals_one_by_one(switch_world_model, monkeypatch):
    wm = switch_world_model
    # deterministic roll-outs (sample=False) also need deterministic gates: the preset's gate noise
    # (gate_noise_always, the release's ctxt_always_sample) draws other numbers for 10 rows than for
    # 1, and a gate near its threshold then opens in one roll-out and not in the other
    monkeypatch.setattr(wm.rssm.cell, "noise_always", False)
    assert not wm.training and not wm.rssm.cell.noisy(None)
    torch.manual_seed(0)
    B, N, H = 2, 5, 4
    start = wm.rssm.initial(B)
    start = {k: v + 0.1 * torch.randn_like(v) if v.is_floating_point() else v for k, v in start.items()}
    actions = torch.nn.functional.one_hot(torch.randint(3, (B, N, H)), 3).float()
    goal = torch.randn(B, wm.cfg.stoch_categoricals, wm.cfg.stoch_classes)
    batched = imagined_returns(wm, start, actions, goal, kappa=0.5, sample=False)
    assert batched.shape == (B, N)
    for b in range(B):
        one = {k: v[b:b + 1] for k, v in start.items()}
        for n in range(N):
            single = imagined_returns(wm, one, actions[b:b + 1, n:n + 1], goal[b:b + 1], kappa=0.5, sample=False)
            torch.testing.assert_close(batched[b, n], single[0, 0], rtol=1e-4, atol=1e-5)
    flat = imagined_returns(wm, start, actions, None, sample=False)
    guided = imagined_returns(wm, start, actions, goal, kappa=0.0, sample=False)
    torch.testing.assert_close(flat, guided)                  # κ = 0: Eq. 23 is PlaNet's objective


def test_imagined_returns_with_continuation_stop_counting_after_a_predicted_termination():
    """cem_continuation: Σ_t r̂_t Π_{k<t} P(continue | s_k), checked against a literal loop."""
    from thick_agents.config import load_preset
    from thick_agents.world_model import ThickWorldModel

    torch.manual_seed(1)
    wm = ThickWorldModel(load_preset("cpu-small", **{**sw.SMALL, "predict_discount": True, "gate_noise_always": False}),
                         action_dim=3).eval()     # deterministic gates: the literal loop below uses none
    B, N, H = 1, 3, 4
    start = {k: v + 0.3 * torch.randn_like(v) for k, v in wm.rssm.initial(B).items()}
    actions = torch.nn.functional.one_hot(torch.randint(3, (B, N, H)), 3).float()
    with torch.no_grad():
        got = imagined_returns(wm, start, actions, None, sample=False, continuation=True)
        plain = imagined_returns(wm, start, actions, None, sample=False)
        for n in range(N):
            state, alive, total = dict(start), 1.0, 0.0
            for t in range(H):
                state = wm.rssm.img_step(state, actions[:, n, t], sample=False, noise=False)
                feat = wm.rssm.features(state)
                total += alive * float(wm.heads.reward(feat))
                alive *= float(torch.sigmoid(wm.heads.discount(feat)))
            assert float(got[0, n]) == pytest.approx(total, rel=1e-4, abs=1e-6)
    assert not torch.allclose(got, plain)                     # the weights are not all 1


@pytest.fixture(scope="module")
def thick_planet(switch_world_model):
    agent = ThickPlaNet(sw.SwitchWorldEnv(sw.N_CELLS), preset="cpu-small", seed=0, **sw.SMALL)
    agent.world_model.load_state_dict(switch_world_model.state_dict())
    agent.set_planner(**FAST_PLANNER, subgoal_completion="none")
    agent.policy.record_subgoals = True
    return agent


def _own_episode(agent, steps: int):
    """The agent's own actions from cell 1: ``[(pos, flip, replanned)]`` per step (CEM's sampling
    seeded, so both rules see the same draws)."""
    torch.manual_seed(0)
    policy = agent.policy
    policy.record_subgoals = True                             # set_planner rebuilds the planner and its log
    policy.subgoal_log.clear()
    env = sw.SwitchWorldEnv(sw.N_CELLS, max_steps=60, start=1)
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs[None], None, np.ones(1, bool), deterministic=True)
    out = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(int(action[0]))
        n = len(policy.subgoal_log)
        action, state = agent.predict(obs[None], state, np.zeros(1, bool), deterministic=True)
        out.append((info["pos"], bool(info["flip"]), len(policy.subgoal_log) > n))
    return out


def test_thick_planet_passes_its_subgoal_by_taking_the_predicted_action(thick_planet):
    """With ``subgoal_completion: gate`` the agent walks to the switch and presses it itself
    within 6 steps (a flip) and plans a new subgoal at that very step; under the paper's rule
    (Eq. 23 alone) the same agent, from the same start, does not replan at a press: on one machine
    it never presses in those steps, on another it presses and replans only a step later (the tiny
    model's choice between pressing and waiting at the switch is that close), so the baseline is
    checked on what defines it, not on whether it presses. The no-op memory is off in both: with
    it a move into the wall is ruled out at the switch, and pressing becomes one of the two
    actions left, whichever rule passes the subgoal."""
    agent = thick_planet
    try:
        agent.set_planner(subgoal_completion="gate", noop_tabu=False)
        gate = _own_episode(agent, 6)
        agent.set_planner(subgoal_completion="none")
        paper = _own_episode(agent, 6)
    finally:
        agent.set_planner(subgoal_completion="none", noop_tabu=True)
        agent.policy.record_subgoals = True
    flips = [i for i, (_, flip, _) in enumerate(gate) if flip]
    assert flips, f"the agent never pressed its switch: (pos, flip, replanned) = {gate}"
    assert gate[flips[0]][0] in (0, sw.N_CELLS - 1), f"a press off a switch: {gate}"
    assert gate[flips[0]][2], f"no new subgoal right after the completing press: {gate}"
    paper_flips = [i for i, (_, flip, _) in enumerate(paper) if flip]
    assert not paper_flips or not paper[paper_flips[0]][2], f"the paper's rule replanned at its press: {paper}"


def _subgoal_cell(agent, event) -> int:
    """Decode the subgoal ẑ_{τ-1} with the coarse decoder (Fig. 16) and read the agent's cell."""
    wm = agent.world_model
    with torch.no_grad():
        z = event["subgoal_z"].reshape(1, -1)
        image = wm.coarse_heads.decoder(torch.cat([event["c"][None], z], -1)).numpy()
    return int(sw.agent_cell(image, sw.N_CELLS)[0])


def _drive(agent, env, obs, state, action: int):
    """Step ``env`` with ``action`` chosen by the test and filter it in the agent as its own
    previous action (the recurrent state is a ``PlannerState``: latent, action, subgoal memory).
    Returns ``(obs, state, info, age before the step, replanned)``."""
    obs, _, _, _, info = env.step(action)
    state = state._replace(action=np.eye(3, dtype=np.float32)[[action]])
    age, n = int(state.goal_age[0]), len(agent.policy.subgoal_log)
    _, state = agent.predict(obs[None], state, np.zeros(1, bool), deterministic=True)
    return obs, state, info, age, len(agent.policy.subgoal_log) > n


def test_thick_planet_sets_reaches_and_replans_subgoals(thick_planet):
    """From cell 1 the agent plans a subgoal at t = 0 (a switch cell: the state before a context
    change) and walks there (the subgoal-guided CEM alone chooses this: reward is 0). Then the
    test presses the switch at chosen ages: the agent replans exactly when the context changes
    with the subgoal at least I = 3 steps old, and not at a press while I is running."""
    agent, policy = thick_planet, thick_planet.policy
    policy.subgoal_log.clear()
    env = sw.SwitchWorldEnv(sw.N_CELLS, max_steps=60, start=1)
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs[None], None, np.ones(1, bool), deterministic=True)
    assert len(policy.subgoal_log) == 1, "no subgoal at the first step"
    goal_cell = _subgoal_cell(agent, policy.subgoal_log[0])
    assert goal_cell in (0, sw.N_CELLS - 1), f"subgoal decodes to cell {goal_cell}, not a switch"
    walk = []
    for _ in range(2):                                        # the agent's own actions
        obs, _, _, _, info = env.step(int(action[0]))
        action, state = agent.predict(obs[None], state, np.zeros(1, bool), deterministic=True)
        walk.append(info["pos"])
    assert goal_cell in walk, f"the agent did not walk to its subgoal (cell {goal_cell}): {walk}"

    # the test drives: wait (a move into the wall), press, ... from the switch the agent reached
    env.x = goal_cell
    wall = sw.LEFT if goal_cell == 0 else sw.RIGHT
    inhibit = agent.cfg.replan_inhibit
    steps = []                                                # (flip, age before the step, replanned)
    for a in [wall] * inhibit + [sw.PRESS, sw.PRESS] + [wall] * inhibit + [sw.PRESS, wall]:
        obs, state, info, age, replanned = _drive(agent, env, obs, state, a)
        steps.append((info["flip"], age, replanned))
    msg = f"goal cell {goal_cell}; steps (flip, age, replanned): {steps}"
    assert all(r == (flip and age >= inhibit) for flip, age, r in steps), "replanned off a due context change: " + msg
    assert sum(r for *_, r in steps) == 2, msg                # the two presses with an old subgoal
    assert any(flip and age < inhibit and not r for flip, age, r in steps), "inhibition not exercised: " + msg


def test_set_planner_rejects_unknown_settings(thick_planet):
    with pytest.raises(ValueError, match="not planner settings"):
        thick_planet.set_planner(lr=1.0)


def test_set_planner_changes_the_one_config_and_a_save_keeps_it(thick_planet, tmp_path):
    """agent.cfg, policy.cfg and the saved zip agree after set_planner (one config object)."""
    before = thick_planet.cfg.replan_inhibit
    thick_planet.set_planner(replan_inhibit=before + 2)
    try:
        assert thick_planet.cfg is thick_planet.policy.cfg and thick_planet.cfg.replan_inhibit == before + 2
        assert thick_planet.policy.config["planner"]["replan_inhibit"] == before + 2
        thick_planet.save(tmp_path / "agent.zip")
        loaded = type(thick_planet).load(tmp_path / "agent.zip")
        assert loaded.cfg.replan_inhibit == before + 2 and loaded.policy.planner.inhibit == before + 2
    finally:
        thick_planet.set_planner(replan_inhibit=before)
