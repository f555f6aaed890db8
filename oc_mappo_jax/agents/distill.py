"""The distillation losses of expert iteration (training/improve.py): the actor toward a teacher's
joint actions, and optionally the critic toward returns, as pure functions of a batch of states.

    loss, aux = imitation_loss(logits_fn, actor_params, states, labels)       # labels [B, U]
    loss, aux = soft_imitation_loss(logits_fn, actor_params, states, targets)  # targets [B, U, 3]
    loss = value_regression(value_fn, critic_params, states, returns)         # returns [B]

and the settings of a run of it, `ImproveConfig` (the flags of `oc-mappo improve`).

The actor's UAVs choose independently (one softmax each over its masked logits), so the joint
action's log-likelihood is the sum of its UAVs' and the cross-entropy toward a joint action is the
mean over UAVs of each UAV's cross-entropy toward its own action. A label the mask rules out (the
teacher chose an action not available to that UAV, as the rollout does where no joint action is
safe) has a logit of nets.masked_logits' -1e9: it is left out of the loss and counted in
aux["masked_labels"].

Soft targets (`soft_targets`, --tau T > 0): each UAV's target is a distribution over its 3
actions, softmax(Q / T) of the agent-by-agent teacher's stage scores Q (planners/lookahead.py), so
a near-tie teaches a near-even split instead of a coin's side; with --anchor A the round's starting
student's log-probabilities are added, A log pi_0 + Q / T, the closed-form minimiser of
-E[Q] + T A KL(pi || pi_0) at A = 1 (a step of mirror descent that stays near the student).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

TEACHERS = ("end", "end-by-agent")  # planners/lookahead.py's k of the rollout to the end
TEACHERS_OVER = ("student", "source")  # the rollout over each round's student, or over the source run's policy
STARTS = ("last", "best", "fresh")  # the student: the source's last or best actor, or a new initialisation
_MASKED = -1e8  # a label whose logit is below this is masked out (masked_logits gives -1e9)


def label_log_likelihood(logits: jax.Array, labels: jax.Array) -> tuple[jax.Array, jax.Array]:
    """logits [B, U, 3] (masked where unavailable), labels [B, U] int -> (log-probability of each
    UAV's label [B, U], 0 where the label is masked; whether it is available [B, U])."""
    pick = lambda x: jnp.take_along_axis(x, labels[..., None], -1)[..., 0]  # noqa: E731
    ok = pick(logits) > _MASKED
    return jnp.where(ok, pick(jax.nn.log_softmax(logits, -1)), 0.0), ok


def imitation_loss(logits_fn, actor_params, states, labels: jax.Array):
    """Per-UAV cross-entropy of the actor toward the teacher's joint actions `labels` [B, U] on the
    env states `states` [B]. -> (loss, aux: agreement of the argmax with the labels, joint and per
    UAV [U], and the count of masked labels)."""
    logits = jax.vmap(logits_fn, (None, 0))(actor_params, states)  # [B, U, 3]
    logp, finite = label_log_likelihood(logits, labels)
    loss = -jnp.sum(logp) / jnp.maximum(jnp.sum(finite), 1)
    return loss, agreement(jnp.argmax(logits, -1), labels) | {"masked_labels": jnp.sum(~finite)}


def soft_targets(values: jax.Array, logits: jax.Array, tau: float, anchor: float) -> jax.Array:
    """values [..., U, 3] (the teacher's per-UAV stage scores), logits [..., U, 3] (the starting
    student's, masked) -> target distributions [..., U, 3]: softmax(Q / tau + anchor log pi_0) over
    the actions the mask allows (0 on the others)."""
    z = (values - jnp.max(values, -1, keepdims=True)) / tau + anchor * jax.nn.log_softmax(logits, -1)
    return jax.nn.softmax(jnp.where(logits > _MASKED, z, -jnp.inf), -1)


def soft_imitation_loss(logits_fn, actor_params, states, targets: jax.Array):
    """Per-UAV cross-entropy of the actor toward target distributions `targets` [B, U, 3] (0 on the
    masked actions) on the env states `states` [B]. -> (loss, aux as imitation_loss's, the labels
    being the targets' likeliest actions)."""
    logits = jax.vmap(logits_fn, (None, 0))(actor_params, states)  # [B, U, 3]
    logp = jnp.where(targets > 0, jax.nn.log_softmax(logits, -1), 0.0)
    loss = -jnp.sum(targets * logp) / (targets.shape[0] * targets.shape[1])
    aux = agreement(jnp.argmax(logits, -1), jnp.argmax(targets, -1))
    return loss, aux | {"masked_labels": jnp.zeros((), jnp.int32)}


def agreement(actions: jax.Array, labels: jax.Array, weight: jax.Array | None = None) -> dict:
    """actions, labels [B, U] -> {"agreement": the fraction of samples whose joint action equals the
    label's, "agreement_per_uav": [U] each UAV's fraction}; `weight` [B] (0/1) counts only some."""
    w = jnp.ones(actions.shape[0], jnp.float32) if weight is None else weight.astype(jnp.float32)
    same = actions == labels  # [B, U]
    n = jnp.maximum(jnp.sum(w), 1.0)
    return {"agreement": jnp.sum(jnp.all(same, -1) * w) / n,
            "agreement_per_uav": jnp.sum(same * w[:, None], 0) / n}


def value_regression(value_fn, critic_params, states, returns: jax.Array) -> jax.Array:
    """Mean squared error of the critic's V(state) [B] against `returns` [B]."""
    v = jax.vmap(value_fn, (None, 0))(critic_params, states)
    return jnp.mean((v - returns) ** 2)


@dataclasses.dataclass(frozen=True)
class ImproveConfig:
    rounds: int = 3  # rounds of fly, label, learn
    episodes: int = 128  # scenarios flown per round and member
    epochs: int = 50  # passes over a round's labelled states
    minibatches: int = 4  # Adam steps per pass
    teacher: str = "end-by-agent"  # the rollout to the end: "end" (every joint action) or "end-by-agent"
    beta: float = 0.0  # probability, per step, of flying the teacher's choice instead of the student's
    lr: float = 1e-3  # Adam's learning rate (actor and critic)
    max_grad_norm: float = 0.0  # global-norm clipping of each network's gradient (0: none)
    critic_coef: float = 0.0  # weight of the critic's regression on the returns flown (0: the critic stays)
    min_gain: float = 0.0  # learn the teacher's choice only where it beats the student's by this much (0: always)
    tau: float = 1.0  # soft targets softmax(Q / tau) of the teacher's per-UAV scores (0: its choices, hard)
    anchor: float = 1.0  # weight of the starting student's log-probabilities in the soft targets (tau > 0)
    keep_worse: bool = False  # keep a round's student even where it lowers the validation P (False: undo it)
    seed: int = 0  # the rounds' RNG (scenarios, DAgger's coin, minibatch order)
    scenario_space: str = ""  # the space the rounds draw from and validate on ("": the run's own)
    checkpoint: str = "last"  # the student starts from the source run's "last" or "best" actor, or "fresh"
    teacher_over: str = "student"  # the rollout over each round's "student", or over the "source" run's policy
    valid_draws: int = 0  # scenarios drawn beside the validation set for the student's P, which rounds are kept by

    def check(self, max_steps: int | None = None) -> "ImproveConfig":
        """One-line ValueError naming the flag of the first bad setting."""
        for name in ("rounds", "episodes", "epochs", "minibatches"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"--{name}: must be an int >= 1, got {v!r}")
        if self.checkpoint not in STARTS:
            raise ValueError(f"--checkpoint: one of {', '.join(STARTS)}, got {self.checkpoint!r}")
        if isinstance(self.valid_draws, bool) or not isinstance(self.valid_draws, int) or self.valid_draws < 0:
            raise ValueError(f"--valid-draws: must be an int >= 0, got {self.valid_draws!r}")
        if self.teacher_over not in TEACHERS_OVER:
            raise ValueError(f"--teacher-over: one of {', '.join(TEACHERS_OVER)}, got {self.teacher_over!r}")
        if self.teacher not in TEACHERS:
            raise ValueError(f"--teacher: one of {', '.join(TEACHERS)}, got {self.teacher!r}")
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"--beta: a probability in [0, 1], got {self.beta}")
        if not self.lr > 0:
            raise ValueError(f"--lr: must be > 0, got {self.lr}")
        if not self.min_gain >= 0:
            raise ValueError(f"--min-gain: must be >= 0, got {self.min_gain}")
        if not self.tau >= 0 or not self.anchor >= 0:
            raise ValueError(f"--tau / --anchor: must be >= 0, got {self.tau} / {self.anchor}")
        if self.tau > 0 and self.teacher != "end-by-agent":
            raise ValueError(f"--tau: soft targets read the end-by-agent teacher's per-UAV scores; --teacher "
                             f"{self.teacher} has none: give --tau 0 (its joint actions, hard) with it")
        if self.tau > 0 and self.min_gain > 0:
            raise ValueError("--min-gain: thresholds hard labels; give --tau 0 with it (soft targets weigh every "
                             "gain already)")
        if self.max_grad_norm < 0 or self.critic_coef < 0:
            raise ValueError(f"--max-grad-norm / --critic-coef: must be >= 0, got {self.max_grad_norm} / "
                             f"{self.critic_coef}")
        if max_steps is not None and self.minibatches > self.episodes * max_steps:
            raise ValueError(f"--minibatches: at most the {self.episodes * max_steps} states a round labels "
                             f"(--episodes {self.episodes} x {max_steps} steps), got {self.minibatches}")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ImproveConfig":
        """A run's stored settings; a field it predates takes the value it then ran with (LEGACY)."""
        return cls(**{**LEGACY, **{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d}})


# what a run stored before these settings existed ran with: hard labels, every round kept
LEGACY = {"tau": 0.0, "anchor": 0.0, "keep_worse": True}
