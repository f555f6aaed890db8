"""TrainConfig: every setting of a training run, frozen, validated, JSON round-trippable.

Defaults are the paper's Table 1 where it has a number; the rest are marked as our choices.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from typing import Any

import jax.numpy as jnp
from flax import struct

from ..config_io import check_fields
from ..env import EnvParams, get_preset
from ..env.presets import SPACES, check_cells, check_space, envelope, fleet_cells

RATIOS = ("joint", "per_agent")
ALGOS = ("mappo", "d3qn")
CRITIC_INPUTS = ("global", "per_uav")
MEMBER_BATCHING = ("map", "vmap")
NETWORKS = ("fixed", "fleet")


def setting(default, help: str, choices: tuple = ()):
    """A TrainConfig field with its help text (and, for a string setting, its choices) beside it:
    the one source the CLI's flags and `--help` read."""
    return dataclasses.field(default=default, metadata={"help": help, "choices": choices})


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run. TrainConfig() is the quick preset's run, as
    `default_config("quick")` builds it; the other presets change the sizes (TRAIN_DEFAULTS)."""

    env: EnvParams = dataclasses.field(default_factory=lambda: get_preset("quick").env)
    target_spread: int = 0  # training distribution of the target start (paper 5.3)
    scenario_space: str = "spread"  # what each reset draws (env/presets.py SPACES); the preset's
    # training over sizes: the (side, fleet) cells each reset draws one of, padded into env's static
    # shapes (env/presets.py sample_cells); () = env's one size. The preset's (`fleet`: its trained cells)
    train_cells: tuple = ()
    preset: str = "quick"  # the name the env came from (informational)
    algo: str = setting("mappo", "the learner: OC-MAPPO, or the value-based D3QN baseline", ALGOS)
    # --- sampling: num_envs x rollout_steps env-steps per update (paper: 10 x 819 ~ 8192)
    num_envs: int = setting(64, "environments stepped in parallel")
    rollout_steps: int = setting(48, "steps per environment per update (num_envs x rollout_steps samples)")
    num_updates: int = setting(60, "updates (rollout, advantages, PPO epochs) in the run")
    # --- PPO, Table 1
    gamma: float = setting(0.99, "discount factor of the returns")
    gae_lambda: float = setting(0.95, "GAE's lambda: 0 = one-step TD advantages, 1 = Monte Carlo returns")
    update_epochs: int = setting(4, "passes of PPO over each update's samples")
    num_minibatches: int = setting(4, "minibatches per pass (must divide num_envs x rollout_steps)")  # ours
    clip_eps: float = setting(0.2, "PPO's clipping of the policy ratio to 1 +- this")
    vf_coef: float = setting(0.05, "weight of the critic's squared error")
    ent_coef: float = setting(0.005, "weight of the entropy bonus (exploration)")
    actor_lr: float = setting(3e-4, "the actor's Adam learning rate")
    critic_lr: float = setting(1e-3, "the critic's Adam learning rate")
    ratio: str = setting("joint", "the policy ratio: joint (paper Eq. 14, the product over UAVs) or per_agent "
                                  "(standard MAPPO)", RATIOS)
    # --- options beyond the paper (why each: docs/design-choices.md); PAPER_SETTINGS undoes them all
    max_grad_norm: float = setting(0.5, "global-norm gradient clipping; 0 = none (paper)")
    target_kl: float = setting(0.02, "KL guard: skip the rest of an update's policy steps once approx KL passes "
                                     "1.5 x this; 0 = never (paper)")
    anneal_lr: bool = setting(False, "decay both learning rates linearly to 0 over the run")
    normalize_advantages: bool = setting(True, "normalise the advantages per minibatch (paper Algorithm 1)")
    # --- networks (paper Fig. 4; conv sizes are ours: the paper leaves them open)
    network: str = setting("fixed", "the network family: fixed (sized by the grid and the fleet it trains on, with "
                                    "UAV-ID planes; every run before this setting) or fleet (any grid, any fleet: "
                                    "the map pooled to 4x4, teammates as a set, no IDs)", NETWORKS)
    hidden: int = setting(128, "width of the three dense layers")
    conv_features: tuple[int, ...] = setting((16, 32), "channels of each patch-conv layer, e.g. 16,32")
    conv_patches: tuple[int, ...] = setting((4, 2), "patch size (= stride) of each conv layer, e.g. 4,2")
    activation: str = setting("tanh", "the networks' activation", ("tanh", "relu"))
    # --- network inputs beyond the paper (agents/features.py; paper setting: 0 and "global")
    ego_radius: int = setting(5, "the actor's egocentric crop: (2r+1)^2 cells around each UAV in its heading "
                                 "frame; 0 = none (paper)")
    critic_input: str = setting("per_uav", "the critic's UAV planes: per_uav (in ID order) or global (summed, "
                                           "paper)", CRITIC_INPUTS)
    # --- experiment mode
    num_seeds: int = setting(1, "seeds trained as members of one compiled program")
    member_batching: str = setting("map", "how a run's members share its program: map (one after another, each "
                                          "bit for bit as if alone) or vmap (one batched program, for an "
                                          "accelerator that one member leaves idle)", MEMBER_BATCHING)
    log_every: int = setting(10, "updates per jitted block (metrics, progress and a checkpoint between blocks)")
    eval_envs: int = setting(64, "episodes of each evaluation, at least one per scenario (a deterministic policy "
                                 "plays each scenario once, with the walks of the episodes it skips)")
    eval_walks: int = setting(200, "Monte Carlo target walks per evaluated episode")

    def __post_init__(self):
        def bad(field, msg):
            raise ValueError(f"TrainConfig.{field}: {msg}")

        if not isinstance(self.env, EnvParams):
            bad("env", f"must be an EnvParams, got {type(self.env).__name__}")
        for f in ("num_envs", "rollout_steps", "num_updates", "update_epochs", "num_minibatches",
                  "hidden", "num_seeds", "log_every", "eval_envs", "eval_walks"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(f, f"must be a positive int, got {v!r}")
        for f in ("gamma", "gae_lambda", "clip_eps", "actor_lr", "critic_lr", "vf_coef", "ent_coef", "max_grad_norm",
                  "target_kl"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                bad(f, f"must be a finite number, got {v!r}")
        for f in ("anneal_lr", "normalize_advantages"):
            if not isinstance(getattr(self, f), bool):
                bad(f, f"must be true or false, got {getattr(self, f)!r}")
        for f in ("preset", "algo", "ratio", "critic_input", "activation", "network"):
            if not isinstance(getattr(self, f), str):
                bad(f, f"must be a string, got {getattr(self, f)!r}")
        if not isinstance(self.target_spread, int) or isinstance(self.target_spread, bool):
            bad("target_spread", f"must be an int, got {self.target_spread!r}")
        for f in ("conv_features", "conv_patches"):
            v = getattr(self, f)
            if not isinstance(v, tuple) or not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                bad(f, f"must be a list of ints, got {v!r}")
        if (self.num_envs * self.rollout_steps) % self.num_minibatches:
            bad("num_minibatches", f"must divide num_envs * rollout_steps = {self.num_envs * self.rollout_steps}")
        for f in ("gamma", "gae_lambda"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                bad(f, f"must lie in [0, 1], got {v!r}")
        for f in ("clip_eps", "actor_lr", "critic_lr"):
            if not getattr(self, f) > 0:
                bad(f, f"must be > 0, got {getattr(self, f)!r}")
        for f in ("vf_coef", "ent_coef", "max_grad_norm", "target_kl"):
            if not getattr(self, f) >= 0:
                bad(f, f"must be >= 0, got {getattr(self, f)!r}")
        if self.target_spread < 0:
            bad("target_spread", f"must be >= 0, got {self.target_spread}")
        if self.scenario_space not in SPACES:
            bad("scenario_space", f"unknown {self.scenario_space!r}; choose one of {sorted(SPACES)}")
        try:
            check_space(self.env, self.scenario_space, self.target_spread)
        except ValueError as e:
            raise ValueError(f"TrainConfig: {e}") from None
        if self.ratio not in RATIOS:
            bad("ratio", f"unknown {self.ratio!r}; choose one of {RATIOS}")
        if self.algo not in ALGOS:
            bad("algo", f"unknown {self.algo!r}; choose one of {ALGOS}")
        if not isinstance(self.ego_radius, int) or self.ego_radius < 0:
            bad("ego_radius", f"must be an int >= 0, got {self.ego_radius!r}")
        if self.critic_input not in CRITIC_INPUTS:
            bad("critic_input", f"unknown {self.critic_input!r}; choose one of {CRITIC_INPUTS}")
        if self.network not in NETWORKS:
            bad("network", f"unknown {self.network!r}; choose one of {NETWORKS}")
        if not isinstance(self.train_cells, (tuple, list)):
            bad("train_cells", f"a list of (side, fleet) pairs (empty: one size), got {self.train_cells!r}")
        if self.train_cells:
            try:
                object.__setattr__(self, "train_cells", check_cells(self.env, self.train_cells))
            except ValueError as e:
                raise ValueError(f"TrainConfig.{e}") from None
            if self.network != "fleet":
                bad("network", f"{self.network!r}: training over sizes ({len(self.train_cells)} (side, fleet) cells, "
                               "--preset fleet) needs --network fleet; the fixed networks fly one grid and fleet")
            if not SPACES[self.scenario_space].sides:
                bad("scenario_space", f"{self.scenario_space!r}: training over sizes draws from a space over sizes")
        if self.network == "fleet" and self.algo != "mappo":
            bad("network", f"fleet: MAPPO's networks only (algo {self.algo!r} has its own)")
        if self.member_batching not in MEMBER_BATCHING:
            bad("member_batching", f"unknown {self.member_batching!r}; choose one of {MEMBER_BATCHING}")
        if self.activation not in ("tanh", "relu"):
            bad("activation", f"unknown {self.activation!r}; choose tanh or relu")
        if len(self.conv_features) != len(self.conv_patches) or not self.conv_features:
            bad("conv_patches", "needs one patch size per conv layer (conv_features)")
        if any(p < 1 for p in self.conv_patches) or any(f < 1 for f in self.conv_features):
            bad("conv_features", "sizes must be positive")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.rollout_steps

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["env"] = self.env.to_dict()
        d["conv_features"] = list(self.conv_features)
        d["conv_patches"] = list(self.conv_patches)
        d["train_cells"] = [list(c) for c in self.train_cells]
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        if not isinstance(d, dict):
            raise ValueError(f"TrainConfig: expected an object of fields, got {type(d).__name__}")
        check_fields(cls, d)
        d = dict(d)
        if "env" in d and isinstance(d["env"], dict):
            try:
                d["env"] = EnvParams.from_dict(d["env"])
            except (TypeError, AttributeError) as e:
                raise ValueError(f"EnvParams: {e}") from None
        for k in ("conv_features", "conv_patches"):
            if isinstance(d.get(k), list):
                d[k] = tuple(d[k])
        if isinstance(d.get("train_cells"), list):
            d["train_cells"] = tuple(tuple(c) if isinstance(c, list) else c for c in d["train_cells"])
        return cls(**d)


# The paper's own setting of every default above that goes beyond it (`oc-mappo train --paper-settings`).
PAPER_SETTINGS: dict[str, Any] = dict(max_grad_norm=0.0, target_kl=0.0, ego_radius=0, critic_input="global")


# The continuous settings that are arguments of the compiled trainer rather than constants of it:
# a batch of them (sweep settings x seeds) trains as one XLA program.
HPARAM_FIELDS = ("actor_lr", "critic_lr", "ent_coef", "clip_eps", "gae_lambda", "gamma", "vf_coef", "max_grad_norm",
                 "target_kl")


@struct.dataclass
class HParams:
    """Float32 leaves carried in the runner state, so `jax.vmap` over states maps over settings too."""

    actor_lr: Any
    critic_lr: Any
    ent_coef: Any
    clip_eps: Any
    gae_lambda: Any
    gamma: Any
    vf_coef: Any
    max_grad_norm: Any  # 0 = no clipping
    target_kl: Any  # 0 = no early stop

    @classmethod
    def from_config(cls, config: "TrainConfig", **overrides) -> "HParams":
        """The config's values, with `overrides` (field -> value) on top; checked like the config."""
        unknown = set(overrides) - set(HPARAM_FIELDS)
        if unknown:
            raise ValueError(f"unknown hyperparameter(s) {sorted(unknown)}; choose from {list(HPARAM_FIELDS)}")
        merged = dataclasses.replace(config, **overrides) if overrides else config  # validates the values
        return cls(**{f: jnp.asarray(getattr(merged, f), jnp.float32) for f in HPARAM_FIELDS})


# Per-preset training defaults: budgets chosen where each preset's learning curve flattens (the
# measurements behind them are in docs/learning.md).
TRAIN_DEFAULTS: dict[str, dict[str, Any]] = {
    "quick": dict(num_envs=64, rollout_steps=48, num_updates=60, log_every=10),
    "paper": dict(num_envs=128, rollout_steps=60, num_updates=70, num_minibatches=8, log_every=10),
    "various": dict(num_envs=128, rollout_steps=60, num_updates=90, num_minibatches=8, log_every=10),
    # as various (not measured apart yet)
    "generalist": dict(num_envs=128, rollout_steps=60, num_updates=90, num_minibatches=8, log_every=10),
    # the shipped generalist's budget (4.6 M env-steps, 26 min a seed on 2 cores): seed 0 flattens near
    # 0.92-0.93 on the validation set from update 200 and peaks at 440 (docs/learning.md)
    "anywhere": dict(num_envs=128, rollout_steps=60, num_updates=600, num_minibatches=8, log_every=20),
    # one policy over the fleet space's trained cells, padded into the (40, 4) cell (not measured yet)
    "fleet": dict(train_cells=tuple(fleet_cells("fleet")), num_envs=128, rollout_steps=75, num_updates=90,
                  num_minibatches=8, log_every=10),
}


def default_config(preset: str, **overrides) -> TrainConfig:
    """The TrainConfig for a named preset, with its training defaults, then `overrides`."""
    p = get_preset(preset)
    kw: dict[str, Any] = dict(env=p.env, target_spread=p.target_spread, scenario_space=p.space, preset=preset)
    kw.update(TRAIN_DEFAULTS.get(preset, {}))
    kw.update(overrides)
    if kw.get("train_cells"):  # over sizes: the static shapes are the cells' envelope, the modes the env's
        env, sizes = kw["env"], ("height", "width", "num_uavs", "max_steps")
        try:
            pad = envelope([(int(a), int(b)) for a, b in kw["train_cells"]], env)
        except (TypeError, ValueError):
            raise ValueError(f"train_cells: a list of (side, fleet) pairs, got {kw['train_cells']!r}") from None
        changed = [f for f in sizes if getattr(env, f) not in (getattr(p.env, f), getattr(pad, f))]
        if changed:
            raise ValueError(f"--{changed[0].replace('_', '-')}: --preset {preset} trains over its cells' sizes, "
                             f"padded into {pad.height}x{pad.width} with {pad.num_uavs} UAVs; train one size with "
                             "--cell SIDE,U")
        kw["env"] = pad
    return TrainConfig(**kw)
