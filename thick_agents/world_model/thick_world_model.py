"""ThickWorldModel: encoder + C-RSSM + heads (low level) and the high level, with optimisers,
one ``train_step`` and checkpoints loadable with ``torch.load(weights_only=True)``."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from thick_agents.atomic import torch_load, torch_save
from thick_agents.config import ThickConfig, config_from_saved, load_preset
from thick_agents.nn.conv import ConvEncoder, preprocess_image
from thick_agents.nn.distributions import balanced_kl
from thick_agents.nn.metrics import to_floats
from thick_agents.world_model.crssm import CRSSM, State
from thick_agents.nn.init import initialise
from thick_agents.nn.optim import adam_for
from thick_agents.world_model.gatel0rd import (AdaptiveSparsity, change_rate, context_changed, sparsity_loss,
                                               sparsity_weight)
from thick_agents.world_model.heads import Heads
from thick_agents.world_model.high_level import HighLevel

CHECKPOINT_FORMAT = "thick-world-model"
CHECKPOINT_VERSION = 1


class ThickWorldModel(nn.Module):
    """Both levels of a THICK world model (``cfg.world_model.use_context=False``: DreamerV2's flat RSSM
    with no high level).

    Batches are dicts of ``(B, T, ...)`` arrays or tensors:
    ``image`` uint8 ``(B, T, S, S, 3)``, ``action`` float ``(B, T, A)`` (one-hot if discrete;
    ``action[:, t]`` is a_{t-1}, zeros at episode starts), ``reward`` ``(B, T)`` (r_t, received on
    arriving at step t), ``is_first`` and ``is_terminal`` bool ``(B, T)``.
    """

    def __init__(self, cfg: ThickConfig | str, action_dim: int, discrete: bool = True, device="cpu"):
        super().__init__()
        if isinstance(cfg, str):
            cfg = load_preset(cfg)
        self.cfg, self.action_dim, self.discrete = cfg, action_dim, discrete
        wmc, hlc, opt = cfg.world_model, cfg.high_level, cfg.optim
        self.encoder = ConvEncoder(wmc.cnn_depth, cfg.data.image_size)
        self.rssm = CRSSM.from_config(self.encoder.out_dim, action_dim, wmc)
        hk = dict(depth=wmc.cnn_depth, image_size=cfg.data.image_size, layers=wmc.head_layers,
                  units=wmc.head_units, predict_discount=wmc.predict_discount)
        self.heads = Heads(self.rssm.feat_dim, **hk)                          # o (Eq. 7)
        self.coarse_heads = Heads(self.rssm.coarse_feat_dim, **hk) if wmc.use_context else None  # o^c (Eq. 8)
        self.high_level = (HighLevel.from_config(self.rssm.C, wmc.stoch_categoricals, wmc.stoch_classes, action_dim,
                                                 discrete, hlc)
                           if wmc.use_context else None)
        # sparsity_scale auto: beta^sparse is a dual variable driven by the change rate
        self.sparsity = (AdaptiveSparsity(wmc.target_change_rate, wmc.sparsity_init, wmc.sparsity_lr,
                                          kp=wmc.sparsity_kp, ema=wmc.sparsity_ema)
                         if wmc.use_context and wmc.adaptive_sparsity else None)
        initialise(self, opt.init)
        self.to(device)
        low = [p for n, p in self.named_parameters() if not n.startswith("high_level.")]
        self.opt_low = adam_for(low, wmc.lr, opt)
        self.opt_high = adam_for(self.high_level.parameters(), hlc.hl_lr, opt) if self.high_level else None
        self._low_params = low

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    # ------------------------------------------------------------------------ data
    def reward_target(self, reward: torch.Tensor) -> torch.Tensor:
        """The env's rewards as the reward heads learn them (``reward_transform``; the release's
        ``clip_rewards: tanh``)."""
        return torch.tanh(reward) if self.cfg.world_model.reward_transform == "tanh" else reward

    def to_tensors(self, batch: dict) -> dict[str, torch.Tensor]:
        """Batch of numpy arrays / tensors -> tensors on the model's device with fixed dtypes."""
        dev = self.device
        out = {}
        for k, dt in (("image", torch.uint8), ("action", torch.float32), ("reward", torch.float32),
                      ("is_first", torch.bool), ("is_terminal", torch.bool)):
            if k not in batch:
                if k == "is_terminal":
                    out[k] = torch.zeros(out["reward"].shape, dtype=torch.bool, device=dev)
                    continue
                raise KeyError(f"batch lacks {k!r}; needs image, action, reward, is_first[, is_terminal]")
            v = batch[k]
            v = torch.from_numpy(np.asarray(v)) if not torch.is_tensor(v) else v
            out[k] = v.to(device=dev, dtype=dt)
        out["reward"] = self.reward_target(out["reward"])
        B, T = out["reward"].shape
        S = self.cfg.data.image_size
        if out["image"].shape != (B, T, S, S, 3):
            raise ValueError(f"image must be (B, T, {S}, {S}, 3) uint8, got {tuple(out['image'].shape)}")
        if out["action"].shape != (B, T, self.action_dim):
            raise ValueError(f"action must be (B, T, {self.action_dim}), got {tuple(out['action'].shape)}")
        return out

    # ------------------------------------------------------------------- forward
    def observe(self, batch: dict, state: State | None = None, sample: bool = True,
                noise: bool | None = None) -> tuple[State, State]:
        """Encode and filter a batch: ``(posts, priors)`` dicts of ``(B, T, ...)`` (see CRSSM)."""
        data = self.to_tensors(batch)
        embed = self.encoder(preprocess_image(data["image"]))
        return self.rssm.observe(embed, data["action"], data["is_first"], state, sample, noise)

    def low_level_loss(self, data: dict[str, torch.Tensor], state: State | None = None):
        """Eq. 9 on one batch of tensors. Returns ``(loss, metrics, posts)``."""
        cfg = self.cfg.world_model
        image = preprocess_image(data["image"])
        embed = self.encoder(image)
        posts, priors = self.rssm.observe(embed, data["action"], data["is_first"], state)
        disc = (~data["is_terminal"]).float()
        nll = self.heads.nll(self.rssm.features(posts), image, data["reward"], disc)
        scale = {"image": cfg.image_scale, "reward": cfg.reward_scale, "discount": cfg.discount_scale}
        means = {k: v.mean() for k, v in nll.items()}                                  # each mean once
        terms: dict[str, torch.Tensor] = {f"pred_{k}": v for k, v in means.items()}
        pred = sum(scale[k] * v for k, v in means.items())                              # Eq. 28
        kl_h = balanced_kl(posts["logits"], priors["logits"], cfg.kl_balance).mean()   # Eq. 29
        terms["kl_precise"] = kl_h
        kl = kl_h.clamp(min=cfg.kl_free)
        sparse_term = 0.0                                  # the flat RSSM has no gates to regularise
        if cfg.use_context:
            cfeat = self.rssm.coarse_features(posts)                                   # [c_t, z_t] (Eq. 8)
            # coarse_image_grad_c false: o^c's image term reaches z_t but not c_t
            cimg = None if cfg.coarse_image_grad_c else self.rssm.coarse_features({"c": posts["c"].detach(), "z": posts["z"]})
            cnll = self.coarse_heads.nll(cfeat, image, data["reward"], disc, image_feat=cimg)
            cmeans = {k: v.mean() for k, v in cnll.items()}
            terms.update({f"pred_coarse_{k}": v for k, v in cmeans.items()})
            pred = pred + sum(scale[k] * v for k, v in cmeans.items())                  # Eq. 28
            kl_c = balanced_kl(posts["logits"], posts["coarse_logits"], cfg.kl_balance).mean()  # Eq. 29
            terms["kl_coarse"] = kl_c
            kl = kl + kl_c.clamp(min=cfg.kl_free)
            sparse = sparsity_loss(posts["gate"]).mean()                                # Eq. 30
            terms["sparsity"] = sparse
            sparse_term = self.sparsity_weight() * sparse
        loss = cfg.pred_scale * pred + cfg.kl_scale * kl + sparse_term                  # Eq. 9
        logged = {f"wm/{k}": v for k, v in terms.items()}
        logged["wm/pred"], logged["wm/kl"], logged["wm/loss"] = pred, kl, loss
        if cfg.use_context:
            logged["wm/change_rate"] = change_rate(posts["gate"], data["is_first"])
            if "gate_noise_free" in posts:              # sparsity_rate_gates: noise_free
                logged["wm/change_rate_noise_free"] = change_rate(posts.pop("gate_noise_free"), data["is_first"])
            logged["wm/gate_mean"] = posts["gate"].mean()
            beta = self.sparsity_scale()   # a tensor (adapted) or the preset's number, logged as float32
            logged["wm/sparsity_scale"] = beta.float() if torch.is_tensor(beta) else float(np.float32(beta))
        return loss, logged, posts

    def sparsity_scale(self) -> torch.Tensor | float:
        """β^sparse now: the preset's number, or the adapted one (``sparsity_scale: auto``)."""
        return self.sparsity.beta if self.sparsity is not None else self.cfg.world_model.sparsity_scale

    def sparsity_weight(self) -> torch.Tensor | float:
        """The factor of ``mean_{B,T} Σ_units Θ(Λ)`` in Eq. 9 (see ``gatel0rd.sparsity_weight``)."""
        return sparsity_weight(self.sparsity_scale(), self.rssm.C, self.cfg.world_model.sparsity_convention,
                               adaptive=self.sparsity is not None)

    def high_level_loss(self, data: dict[str, torch.Tensor], posts: State, float_metrics: bool = True):
        """Eq. 18 on detached low-level posteriors. Returns ``(loss, metrics, segments)``; the
        metrics are python floats, or detached 0-d tensors with ``float_metrics=False``."""
        hlc = self.cfg.high_level
        changes = context_changed(posts["gate"])
        return self.high_level.loss(posts["c"], posts["z"], data["action"], changes, data["reward"],
                                    data["is_first"], data["is_terminal"] if hlc.use_terminations else None,
                                    gamma=self.cfg.behavior.discount, scales=hlc.loss_scales(),
                                    kl_balance=hlc.hl_kl_balance, float_metrics=float_metrics,
                                    z_logits=posts.get("logits"))

    def train_step(self, batch: dict, state: State | None = None, return_posts: bool = False):
        """One update of both levels on a batch (see class docstring). Returns logging metrics:
        every loss term, the change rate, gradient norms; with ``return_posts`` also the
        (detached) posterior states ``(B, T, ...)``, the starts of behaviour learning."""
        self.train()
        data = self.to_tensors(batch)
        loss, logged, posts = self.low_level_loss(data, state)
        self.opt_low.zero_grad(set_to_none=True)
        loss.backward()
        logged["wm/grad_norm"] = nn.utils.clip_grad_norm_(self._low_params, self.cfg.optim.grad_clip)
        self.opt_low.step()
        if self.sparsity is not None:                       # sparsity_scale auto: one dual step
            self.sparsity.update(logged.get("wm/change_rate_noise_free", logged["wm/change_rate"]))
        if self.high_level is not None:
            hl_loss, hl_metrics, _ = self.high_level_loss(data, {k: v.detach() for k, v in posts.items()},
                                                          float_metrics=False)
            self.opt_high.zero_grad(set_to_none=True)
            hl_loss.backward()
            logged["hl/grad_norm"] = nn.utils.clip_grad_norm_(self.high_level.parameters(), self.cfg.optim.grad_clip)
            self.opt_high.step()
            logged.update(hl_metrics)
        metrics = to_floats(logged)   # every metric of both levels in one conversion (one sync)
        if return_posts:
            return metrics, {k: v.detach() for k, v in posts.items()}
        return metrics

    # -------------------------------------------------------------- checkpoints
    def save(self, path: str | Path) -> None:
        """Write weights, optimiser states and config (plain tensors/containers only)."""
        ckpt = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": self.cfg.to_dict(),
                "action_dim": self.action_dim, "discrete": self.discrete, "model": self.state_dict(),
                "opt_low": self.opt_low.state_dict(),
                "opt_high": self.opt_high.state_dict() if self.opt_high else None}
        torch_save(ckpt, path)

    @staticmethod
    def read_checkpoint(path: str | Path, map_location="cpu") -> dict:
        """Load and validate a checkpoint dict with ``weights_only=True``; a missing, truncated,
        corrupt or foreign file raises ``ValueError`` saying what is wrong."""
        ckpt = torch_load(path, "THICK world-model checkpoint", map_location)
        if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is a torch file but not a THICK world-model checkpoint "
                             f"(expected format={CHECKPOINT_FORMAT!r})")
        if ckpt.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"{path}: checkpoint version {ckpt.get('version')} unsupported "
                             f"(this code reads version {CHECKPOINT_VERSION})")
        return ckpt

    def load_checkpoint(self, path: str | Path) -> None:
        """Load weights and optimiser states into this model (shapes must match)."""
        ckpt = self.read_checkpoint(path, self.device)
        try:
            self.load_state_dict(ckpt["model"])
        except RuntimeError as e:
            raise ValueError(f"{path}: weights do not fit this model's configuration: {e}") from e
        self.opt_low.load_state_dict(ckpt["opt_low"])
        if self.opt_high is not None and ckpt.get("opt_high") is not None:
            self.opt_high.load_state_dict(ckpt["opt_high"])

    @classmethod
    def load(cls, path: str | Path, device="cpu") -> "ThickWorldModel":
        """Build a model from a checkpoint's config and load its weights."""
        ckpt = cls.read_checkpoint(path, device)
        try:
            cfg = config_from_saved(ckpt["config"])
        except TypeError as e:
            raise ValueError(f"{path}: checkpoint config does not match this version: {e}") from e
        model = cls(cfg, ckpt["action_dim"], ckpt["discrete"], device)
        model.load_checkpoint(path)
        return model
