"""thick_envs.wrappers.ActionRepeat: sums, stops at the episode's end, keeps every inner step."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from thick_envs.wrappers import ActionRepeat


class Counter(gym.Env):
    """Reward = the step's index (1, 2, ...), obs = the index; terminates after step 7."""
    observation_space = spaces.Box(0, 100, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.actions = 0, []
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        self.actions.append(int(action))
        return np.full(1, self.t, np.float32), float(self.t), self.t == 7, False, {"t": self.t}


def test_action_repeat_sums_rewards_and_keeps_each_inner_step():
    env = ActionRepeat(Counter(), 3)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(1)
    assert obs[0] == 3 and reward == 1 + 2 + 3 and not terminated
    assert info["t"] == 3 and info["substeps"] == [(1.0, {"t": 1}), (2.0, {"t": 2}), (3.0, {"t": 3})]
    env.step(0)
    obs, reward, terminated, _, info = env.step(1)   # steps 7 (terminal), 8, 9 would follow: stops at 7
    assert terminated and obs[0] == 7 and reward == 7 and len(info["substeps"]) == 1
    assert env.unwrapped.actions == [1, 1, 1, 0, 0, 0, 1]


def test_action_repeat_stops_at_an_inner_time_limit():
    env = ActionRepeat(gym.wrappers.TimeLimit(Counter(), max_episode_steps=4), 3)
    env.reset(seed=0)
    env.step(0)
    _, reward, terminated, truncated, info = env.step(0)
    assert truncated and not terminated and reward == 4 and [i["t"] for _, i in info["substeps"]] == [4]


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_action_repeat_refuses_a_bad_repeat(bad):
    with pytest.raises(ValueError, match="repeat must be an integer >= 1"):
        ActionRepeat(Counter(), bad)
