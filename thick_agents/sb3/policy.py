"""``ThickPolicy``: the SB3-compatible policy of the world-model agents.

A ``stable_baselines3.common.policies.BasePolicy`` holding the world model (encoder +
C-RSSM filter; the flat RSSM for DreamerV2) and the actor. ``predict`` follows SB3's
recurrent convention::

    actions, state = policy.predict(obs, state=state, episode_start=starts, deterministic=True)

``state`` is an ``AgentState`` (``sb3/states.py``), a NamedTuple ``(h, c, z, action)`` of
float32 arrays batched over envs (``c`` has width 0 for the flat RSSM; ``z`` is
``(n_envs, n_cat, n_cls)``); ``None``
starts every env afresh, and ``episode_start[i]`` resets env ``i`` (as the world model's
``is_first`` does). Observations whose size differs from the model's image size are
resized with OpenCV (INTER_AREA), so an agent trained at 32x32 runs on a 64x64 env.

The policy saves and loads alone (``policy.save(path)``, ``ThickPolicy.load(path)``) as a
plain torch file read with ``weights_only=True``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from thick_agents.atomic import torch_load, torch_save
from thick_agents.behavior.actor_critic import ActorCritic
from thick_agents.data.collect import action_dim
from thick_agents.config import config_from_saved
from thick_agents.nn.conv import preprocess_image
from thick_agents.sb3.spaces import space_from_json, space_to_json
from thick_agents.sb3.states import AgentState
from thick_agents.world_model.thick_world_model import ThickWorldModel

POLICY_FORMAT = "thick-policy"
POLICY_VERSION = 1
State = AgentState


def check_images(obs) -> np.ndarray:
    """Observations as the envs give them: uint8 pixels in [0, 255]. Integer arrays inside
    that range are accepted; anything else (floats in [0, 1], NaN, values past 255) raises a
    ValueError that says what was given, instead of being clipped to a black frame."""
    obs = np.asarray(obs)
    if obs.dtype == np.uint8:
        return obs
    if np.issubdtype(obs.dtype, np.integer) and obs.size and 0 <= obs.min() and obs.max() <= 255:
        return obs.astype(np.uint8)
    if obs.size == 0:
        raise ValueError("observations are empty")
    numeric = np.issubdtype(obs.dtype, np.number) and not np.issubdtype(obs.dtype, np.complexfloating)
    finite = numeric and bool(np.isfinite(obs).all())
    seen = (f"{obs.dtype} in [{obs.min()}, {obs.max()}]" if finite
            else f"{obs.dtype} holding NaN or inf" if numeric else f"dtype {obs.dtype}")
    hint = " (scale floats in [0, 1] by 255 first)" if finite and obs.max() <= 1.0 else ""
    raise ValueError(f"observations must be uint8 images with values in [0, 255], as the env's observation "
                     f"space gives them; got {seen}{hint}")


def model_images(obs, size: int) -> np.ndarray:
    """``(n, H, W, 3)`` uint8 frames (``check_images``) at the model's ``size`` x ``size``, resized
    with OpenCV (INTER_AREA) where they differ."""
    from thick_envs.common import resize_frame

    obs = check_images(obs)
    if obs.shape[1:3] != (size, size):
        obs = np.stack([resize_frame(o, size) for o in obs])
    return obs


@torch.inference_mode()
def filter_step(world_model: ThickWorldModel, images: np.ndarray, state: AgentState, starts: np.ndarray,
                deterministic: bool = False) -> dict[str, torch.Tensor]:
    """One posterior filter step for n envs at once (Eqs. 2-4): ``images (n, S, S, 3)`` uint8 at the
    model's size, ``state`` the ``AgentState`` after the previous step (its ``action`` is a_{t-1}),
    ``starts (n,)`` bool resets those envs (``is_first``). ``deterministic``: the mode of z and no
    gate noise; else a sample and the preset's gate noise. Returns the posterior ``{c, h, z, logits,
    ...}`` of ``(n, ...)`` tensors."""
    wm, dev = world_model, world_model.device
    latent = {"h": torch.as_tensor(state.h, device=dev), "c": torch.as_tensor(state.c, device=dev),
              "z": torch.as_tensor(state.z, device=dev)}
    embed = wm.encoder(preprocess_image(torch.as_tensor(images, device=dev)))
    post, _ = wm.rssm.obs_step(latent, torch.as_tensor(state.action, device=dev), embed,
                               torch.as_tensor(np.asarray(starts, bool), device=dev), sample=not deterministic,
                               noise=False if deterministic else None,  # None: the preset's gate noise
                               priors=not deterministic)  # p^h, p^c (Eqs. 5-6): the loss's; a sample draws from p^h
    return post


class ThickPolicy(BasePolicy):
    """World-model filter + actor as an SB3 policy (see the module docstring)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, config: dict,
                 thick: bool = True, lr_schedule: Any = None, **_ignored):
        super().__init__(observation_space, action_space, normalize_images=False)
        if not isinstance(observation_space, spaces.Box) or observation_space.dtype != np.uint8 \
                or len(observation_space.shape) != 3 or observation_space.shape[-1] != 3:
            raise ValueError(f"ThickPolicy needs (H, W, 3) uint8 image observations, got {observation_space}")
        if not isinstance(action_space, (spaces.Discrete, spaces.Box)):
            raise ValueError(f"ThickPolicy supports Discrete and 1-D Box action spaces, got {action_space}")
        self.thick = bool(thick)
        # the one config object of the agent (flat RSSM for DreamerV2); saved files may predate a field
        self.cfg = cfg = config_from_saved({**dict(config), "use_context": self.thick})
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.world_model = ThickWorldModel(cfg, action_dim(action_space), self.discrete)
        self.build_behaviour()

    @property
    def config(self) -> dict:
        """``cfg`` as a plain dict (what the policy file and SB3's constructor parameters hold)."""
        return self.cfg.to_dict()

    def build_behaviour(self) -> None:
        """What turns a latent state into an action: here the actor (Dreamer agents)."""
        self.actor_critic = ActorCritic.for_world_model(self.world_model, thick=self.thick)

    # ---- SB3 plumbing --------------------------------------------------------------
    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {"observation_space": self.observation_space, "action_space": self.action_space,
                "config": self.config, "thick": self.thick}

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Stateless one-step action (a fresh latent per call); ``predict`` carries state."""
        obs = observation.cpu().numpy() if torch.is_tensor(observation) else np.asarray(observation)
        actions, _ = self.predict(obs, None, None, deterministic)
        return torch.as_tensor(np.asarray(actions))

    # ---- the recurrent filter ----------------------------------------------------------
    def initial_state(self, n_envs: int) -> State:
        rssm = self.world_model.rssm
        return AgentState(h=np.zeros((n_envs, rssm.H), np.float32), c=np.zeros((n_envs, rssm.C), np.float32),
                          z=np.zeros((n_envs, rssm.n_cat, rssm.n_cls), np.float32),
                          action=np.zeros((n_envs, self.world_model.action_dim), np.float32))

    def preprocess(self, obs: np.ndarray) -> np.ndarray:
        """``(n, H, W, 3)`` uint8 -> ``(n, S, S, 3)`` at the model's image size."""
        return model_images(obs, self.cfg.data.image_size)

    def filter(self, obs: np.ndarray, state: State | None, episode_start: np.ndarray | None,
               deterministic: bool = False) -> dict[str, torch.Tensor]:
        """Observe one frame per env: posterior latent ``{c, h, z, ...}`` of ``(n, ...)``."""
        n = len(obs)
        s = AgentState.of(self.initial_state(n) if state is None else state)
        starts = np.zeros(n, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(n)
        return filter_step(self.world_model, self.preprocess(obs), s, starts, deterministic)

    @torch.no_grad()
    def act(self, post: dict[str, torch.Tensor], deterministic: bool = False) -> torch.Tensor:
        """Model action ``(n, A)``: one-hot (discrete) or in [-1, 1] (continuous)."""
        return self.actor_critic.act(self.world_model.rssm.features(post), deterministic)

    def pack_state(self, post: dict[str, torch.Tensor], model_action: torch.Tensor | np.ndarray,
                   previous: tuple | None = None) -> State:
        """The recurrent ``state`` after acting (``previous`` is for subclasses that carry
        more, e.g. a planner's subgoal)."""
        as_np = lambda t: t.detach().cpu().numpy().astype(np.float32) if torch.is_tensor(t) else np.asarray(t, np.float32)  # noqa: E731
        return AgentState(h=as_np(post["h"]), c=as_np(post["c"]), z=as_np(post["z"]), action=as_np(model_action))

    def act_and_pack(self, post: dict[str, torch.Tensor], state: tuple | None, episode_start: np.ndarray | None,
                     deterministic: bool = False) -> tuple[torch.Tensor, tuple]:
        """Model action for the filtered ``post`` and the new recurrent state."""
        model_action = self.act(post, deterministic)
        return model_action, self.pack_state(post, model_action, state)

    def to_env_action(self, model_action: torch.Tensor) -> np.ndarray:
        """One-hot -> integer index; [-1, 1] -> the Box's bounds."""
        a = model_action.detach().cpu().numpy()
        if self.discrete:
            return a.argmax(-1).astype(np.int64) + int(self.action_space.start)
        low, high = self.action_space.low, self.action_space.high
        return (low + (np.clip(a, -1, 1) + 1.0) * 0.5 * (high - low)).astype(self.action_space.dtype)

    def to_model_action(self, env_action: np.ndarray) -> np.ndarray:
        """Inverse of ``to_env_action`` (for actions not chosen by the actor, e.g. prefill)."""
        from thick_agents.data.collect import encode_action

        rows = np.asarray(env_action).reshape(-1) if self.discrete else np.asarray(env_action, np.float32)
        return np.stack([encode_action(self.action_space, a) for a in rows])

    def predict(self, observation: np.ndarray, state: State | None = None, episode_start: np.ndarray | None = None,
                deterministic: bool = False) -> tuple[np.ndarray, State]:
        obs = np.asarray(observation)
        single = obs.ndim == 3
        if single:
            obs = obs[None]
        if obs.ndim != 4 or obs.shape[-1] != 3:
            raise ValueError(f"expected image observations (H, W, 3) or (n_envs, H, W, 3), got shape {obs.shape}")
        if state is not None and len(AgentState.of(state).h) != len(obs):
            raise ValueError(f"state is for {len(AgentState.of(state).h)} envs but {len(obs)} observations were given")
        self.set_training_mode(False)
        post = self.filter(obs, state, episode_start, deterministic)
        model_action, new_state = self.act_and_pack(post, state, episode_start, deterministic)
        actions = self.to_env_action(model_action)
        return (actions[0] if single else actions), new_state

    # ---- stand-alone save / load (no pickle) -----------------------------------------
    def save(self, path: str | Path) -> None:
        torch_save({"format": POLICY_FORMAT, "version": POLICY_VERSION,
                    "observation_space": space_to_json(self.observation_space),
                    "action_space": space_to_json(self.action_space), "config": self.config,
                    "thick": self.thick, "state_dict": self.state_dict()}, path)

    @classmethod
    def load(cls, path: str | Path, device: torch.device | str = "auto") -> "ThickPolicy":
        from stable_baselines3.common.utils import get_device

        device = get_device(device)
        saved = torch_load(path, "ThickPolicy file", device)
        if not isinstance(saved, dict) or saved.get("format") != POLICY_FORMAT:
            raise ValueError(f"{path} is a torch file but not a ThickPolicy (format {POLICY_FORMAT!r} expected); "
                             "to load a whole agent use ThickDreamer.load / DreamerV2.load")
        policy = cls(space_from_json(saved["observation_space"]), space_from_json(saved["action_space"]),
                     saved["config"], saved["thick"])
        policy.load_state_dict(saved["state_dict"])
        return policy.to(device)
