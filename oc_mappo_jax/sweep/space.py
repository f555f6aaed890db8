"""A sweep's search space: the default space, space files (JSON or YAML), and their checks against
TrainConfig, each failure one line naming the entry."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import warnings
from pathlib import Path
from typing import Any

from ..agents.config import HPARAM_FIELDS, TrainConfig

# The default search space: the continuous PPO settings (each is traced, so a batch of them is one
# compile). Ranges around the paper's Table 1 values (actor lr 3e-4, critic lr 1e-3, ent 0.005,
# clip 0.2, lambda 0.95, gamma 0.99, vf 0.05, no clipping), log-uniform where the scale is unknown.
DEFAULT_SPACE: dict[str, Any] = {
    "actor_lr": {"type": "float", "low": 3e-5, "high": 3e-3, "log": True},
    "critic_lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
    "ent_coef": {"type": "float", "low": 1e-4, "high": 5e-2, "log": True},
    "clip_eps": {"type": "float", "low": 0.05, "high": 0.4},
    "gae_lambda": {"type": "float", "low": 0.8, "high": 1.0},
    "gamma": {"type": "float", "low": 0.95, "high": 1.0},
    "vf_coef": {"type": "float", "low": 0.01, "high": 1.0, "log": True},
    "max_grad_norm": {"type": "float", "low": 0.1, "high": 10.0, "log": True},
}

# Fields a space may not set: the scenario and algorithm come from the command, the budget from
# --num-updates and --seeds.
NOT_IN_SPACE = ("env", "preset", "target_spread", "scenario_space", "algo", "num_updates", "num_seeds")
SAMPLERS = ("tpe", "random", "grid")
DEFAULT_STUDY = "oc-mappo"
_SPEC_KEYS = {"float": {"type", "low", "high", "log", "step"}, "int": {"type", "low", "high", "log", "step"},
              "categorical": {"type", "choices"}}


def optuna_module():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # the sweep asks and tells by hand and records its heartbeats itself (sweep/workers.py)
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")
    return optuna




@dataclasses.dataclass(frozen=True)
class Space:
    """A checked search space: Optuna distributions of the searched fields, and fixed values."""

    searched: dict  # field -> optuna distribution
    fixed: dict  # field -> value (lists already tuples), applied to every trial
    raw: dict  # as given (JSON-able), kept in sweep.json and the study


def read_space(path: str | os.PathLike) -> dict:
    """A space file (JSON, or YAML by its .yaml/.yml suffix) -> its dict; one-line ValueError."""
    path = Path(path)
    where = f"--space {path}"
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"{where}: cannot read it ({e.strerror or e})") from None
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        class Loader(yaml.SafeLoader):
            pass

        # YAML 1.1 reads 1e-4 (no dot) as a string; a space file means the number
        Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)[eE][-+]?\d+$"),
                                     list("-+.0123456789"))
        try:
            raw = yaml.load(text, Loader=Loader)  # noqa: S506  (a SafeLoader)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            raise ValueError(f"{where}: not valid YAML{at}: {getattr(e, 'problem', None) or e}") from None
    else:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"{where}: not valid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: must be a mapping of TrainConfig field -> spec or value, "
                         f"got {type(raw).__name__}")
    return raw


def _field_types() -> dict[str, type]:
    return {f.name: type(f.default) if f.default is not dataclasses.MISSING else object
            for f in dataclasses.fields(TrainConfig)}


def _as_field_value(name: str, value):
    return tuple(value) if isinstance(value, list) else value


def parse_space(raw: dict, base: TrainConfig, where: str = "--space") -> Space:
    """Check a space dict against TrainConfig and `base`; -> Space. Each entry is one of
    {"type": "float", "low": a, "high": b, "log": bool, "step": s} (a continuous HPARAM field),
    {"type": "int", "low": a, "high": b, "step": s, "log": bool} (an int field),
    {"type": "categorical", "choices": [...]} (any field; scalars only), or a plain value (fixed).
    Raises a one-line ValueError naming the entry."""
    optuna = optuna_module()
    dist = optuna.distributions
    types = _field_types()
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: must be a mapping of TrainConfig field -> spec or value")
    searched, fixed = {}, {}
    for name, spec in raw.items():
        at = f"{where}: {name}"
        if name not in types or name in NOT_IN_SPACE:
            allowed = sorted(n for n in types if n not in NOT_IN_SPACE)
            why = "is set by the command, not the space" if name in NOT_IN_SPACE else "is not a TrainConfig field"
            raise ValueError(f"{at} {why}; a space may hold {', '.join(allowed)}")
        if not isinstance(spec, dict):
            fixed[name] = _as_field_value(name, spec)
            continue
        kind = spec.get("type")
        if kind not in _SPEC_KEYS:
            raise ValueError(f"{at}: 'type' must be one of {sorted(_SPEC_KEYS)}, got {kind!r}")
        extra = set(spec) - _SPEC_KEYS[kind]
        if extra:
            raise ValueError(f"{at}: unknown key(s) {sorted(extra)} for type {kind}; allowed: "
                             f"{sorted(_SPEC_KEYS[kind])}")
        if kind == "categorical":
            choices = spec.get("choices")
            if not isinstance(choices, list) or not choices:
                raise ValueError(f"{at}: 'choices' must be a non-empty list")
            for c in choices:
                if not (c is None or isinstance(c, (bool, int, float, str))):
                    raise ValueError(f"{at}: choices must be numbers, strings or booleans, got {c!r} "
                                     "(set a list-valued field as a fixed value instead)")
            searched[name] = dist.CategoricalDistribution(choices)
            continue
        if kind == "float" and name not in HPARAM_FIELDS:
            raise ValueError(f"{at}: type float is for the batched settings {list(HPARAM_FIELDS)}; "
                             "use categorical for other fields")
        if kind == "int" and types[name] is not int:
            raise ValueError(f"{at}: type int needs an int field, and {name} is {types[name].__name__}")
        num = float if kind == "float" else int
        low, high = spec.get("low"), spec.get("high")
        for key, v in (("low", low), ("high", high)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (num is int and not isinstance(v, int)):
                raise ValueError(f"{at}: '{key}' must be {'an int' if num is int else 'a number'}, got {v!r}")
        if not low <= high:
            raise ValueError(f"{at}: needs low <= high, got low {low} and high {high}")
        log, step = spec.get("log", False), spec.get("step")
        if not isinstance(log, bool):
            raise ValueError(f"{at}: 'log' must be true or false, got {log!r}")
        if log and low <= 0:
            raise ValueError(f"{at}: a log range needs low > 0, got {low}")
        if step is not None and (log or isinstance(step, bool) or not isinstance(step, (int, float)) or step <= 0):
            raise ValueError(f"{at}: 'step' must be a positive number and cannot go with log, got {step!r}")
        if kind == "float":
            searched[name] = dist.FloatDistribution(float(low), float(high), log=log,
                                                    step=None if step is None else float(step))
        else:
            searched[name] = dist.IntDistribution(low, high, log=log, step=1 if step is None else int(step))
    if not searched:
        raise ValueError(f"{where}: no searched parameter (every entry is a fixed value)")
    try:
        with_fixed = dataclasses.replace(base, **fixed)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: the fixed values {sorted(fixed)} make no valid config: {e}") from None
    # a value must make a valid config with the fixed values and some choice of the other static
    # categorical parameters (num_minibatches must divide num_envs x rollout_steps, ...)
    statics = {n: d.choices for n, d in searched.items()
               if n not in HPARAM_FIELDS and isinstance(d, dist.CategoricalDistribution)}
    for name, d in searched.items():
        values = d.choices if isinstance(d, dist.CategoricalDistribution) else (d.low, d.high)
        others = {n: c for n, c in statics.items() if n != name}
        combos = list(itertools.islice(itertools.product(*others.values()), 4096)) or [()]
        for v in values:
            errors = []
            for combo in combos:
                try:
                    dataclasses.replace(with_fixed, **dict(zip(others, combo)), **{name: _as_field_value(name, v)})
                    break
                except (ValueError, TypeError) as e:
                    errors.append(e)
            else:
                context = " with the space's other values" if fixed or others else ""
                raise ValueError(f"{where}: {name}: {v!r} is not a valid {name}{context} ({errors[0]})")
    return Space(searched, fixed, raw)
