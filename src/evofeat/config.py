"""Validated run configuration: TOML presets, `--set section.key=value` overrides, resolution.

Sections: [run] [env] [es] [policy] [eval] [features] [parallel] [log] (DESIGN §8). Input is validated
once here; the rest of evofeat trusts these models. Also here: comparing settings (`differences`,
`fingerprint`), for the messages that refuse a run or a cache made under other ones.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import os
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from evofeat.envs import ENVIRONMENTS, env_info, resolve_env_id
from evofeat.envs.registry import MUJOCO_REWARDS
from evofeat.errors import EvofeatError
from evofeat.es import STRATEGIES, strategy_keys
from evofeat.schema import REPLACED, SCHEMA, migrate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# What the policy sees: the observation (EtE), or the features of one of the four extractors.
KINDS = ("EtE", "AE", "AE-FM", "StS", "FStS")


@dataclass(frozen=True)
class Condition:
    """A condition parsed once: its kind and whether its extractor keeps learning during evolution
    (a trailing *). The torch extractor (features.extractors.EXTRACTORS) and the numpy kernel
    (nets.feature_kernels.KERNELS) of a kind are registered under `kind`."""

    kind: str
    continual: bool = False

    @classmethod
    def parse(cls, name: str) -> Condition:
        """Any case ('sts*' is StS*); `name` gives the canonical spelling, the one stored."""
        canonical = {c.lower(): c for c in CONDITIONS}.get(name.strip().lower())
        if canonical is None:
            # the file-name spelling (the StS-star of runs/walker2d-StS-star-s1) points to its condition
            hint = did_you_mean(name.replace("-star", "*"), CONDITIONS)
            raise ValueError(f"unknown condition {name!r}{hint}: use one of {', '.join(CONDITIONS)}")
        return cls(canonical.rstrip("*"), canonical.endswith("*"))

    @property
    def name(self) -> str:
        return self.kind + ("*" if self.continual else "")

    @property
    def slug(self) -> str:
        """The name in file names: StS* -> StS-star."""
        return self.kind + ("-star" if self.continual else "")

    @property
    def uses_extractor(self) -> bool:
        return self.kind != "EtE"

    def __str__(self) -> str:
        return self.name


def episode_steps(env_id: str) -> int:
    """The environment's own episode length (its registered max_episode_steps, else 1000)."""
    steps = gymnasium.spec(env_id.rpartition(":")[2]).max_episode_steps  # module:id -> id
    return int(steps) if steps else 1000


CONDITIONS = tuple(c for kind in KINDS for c in ((kind,) if kind == "EtE" else (kind, f"{kind}*")))


def closest(name: str, choices: Iterable[str]) -> str | None:
    """The choice closest to a mistyped name, in any case; None when none is close."""
    by_lower = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(name.strip().lower(), list(by_lower), n=1, cutoff=0.6)
    return by_lower[close[0]] if close else None


def did_you_mean(name: str, choices: Iterable[str], shown: Mapping[str, str] | None = None) -> str:
    """' (did you mean 'StS*'?)' for the choice closest to a mistyped name, '' when none is close;
    `shown`: how a choice is written, where that is not the text compared."""
    near = closest(name, choices)
    if near is None:
        return ""
    return f" (did you mean {(shown or {}).get(near, near)!r}?)"
PRESETS_DIR = Path(__file__).parent / "presets"


class _Section(BaseModel):
    # strict: a value of the wrong type is refused rather than converted ('1000' for an integer,
    # 2.5 for one, "yes" for a bool); integers still stand for floats (sigma = 1)
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)


class RunSection(_Section):
    env: str = "walker2d"
    condition: str = "EtE"
    seed: int = Field(1, ge=0)
    steps: int = Field(50_000_000, gt=0, description="budget of environment steps, all purposes")
    budget_counts: Literal["all", "es"] = Field(
        "all",
        description="the steps the budget and the steps column count: of every purpose (all), or of the ES "
        "samples alone (es), as the authors' code counts them",
    )
    out: str = "runs"
    trace: bool = Field(False, description="write each generation's episode seeds and returns to RUN/trace/")
    pretrain_checkpoint_s: float = Field(60.0, ge=0, description="checkpoint a pre-training at most this often")
    checkpoint_s: float = Field(
        30.0, ge=0, description="checkpoint generations at most this often (the first and last always, and on a stop)"
    )
    stop_fitness: float | None = Field(
        None, description="early stop: the run is finished once its best post-evaluated fitness reaches this"
    )
    stop_patience: int | None = Field(
        None, ge=1, description="early stop: the run is finished after this many generations without a better best "
        "post-evaluated fitness"
    )

    @field_validator("env")
    @classmethod
    def _known_env(cls, value: str) -> str:
        resolve_env_id(value)
        return value

    @field_validator("condition")
    @classmethod
    def _known_condition(cls, value: str) -> str:
        return Condition.parse(value).name


class EnvSection(_Section):
    """Options of the environment itself, passed to gymnasium.make."""

    track_seed: int | None = Field(None, ge=0, description="racecar: generate another track (default: the fixed one)")
    reward: Literal[MUJOCO_REWARDS] | None = Field(
        None,
        description="MuJoCo tasks: gymnasium's reward (standard) or forward progress alone (es); "
        "None: the environment's default (standard), written out in the run's config.toml",
    )


class ESSection(_Section):
    """The strategy and its settings (docs/strategies.md). A setting left out takes the chosen
    strategy's default when the config is resolved; one that belongs to another strategy is refused."""

    strategy: Literal[tuple(STRATEGIES)] = Field("openai-es", description="the evolution strategy")  # type: ignore[valid-type]
    sample_size: int | None = Field(None, ge=1, description="half the population: the population is 2 × sample_size")
    sigma: float | None = Field(None, gt=0, description="openai-es: the noise's deviation; others: the initial one")
    stepsize: float | None = Field(None, gt=0, description="openai-es: Adam's step size; pgpe: ClipUp's (None: max_speed / 2)")
    weight_decay: float | None = Field(None, ge=0, description="openai-es")
    max_speed: float | None = Field(None, gt=0, description="pgpe: ClipUp's bound on the norm of a step")
    momentum: float | None = Field(None, ge=0, lt=1, description="pgpe: ClipUp's momentum")
    sigma_lr: float | None = Field(None, gt=0, description="pgpe, snes: learning rate of the deviations")
    sigma_max_change: float | None = Field(None, gt=0, lt=1, description="pgpe: largest relative change of a deviation")
    center_lr: float | None = Field(None, gt=0, description="snes: learning rate of the centre")
    mirrored: bool | None = Field(None, description="snes: mirrored sampling")

    def settings(self, all_set: bool = False) -> dict[str, Any]:
        """The strategy's settings that are given (with `all_set`, any strategy's)."""
        keys = [k for k in type(self).model_fields if k != "strategy"]
        if not all_set:
            keys = [k for k in keys if k in STRATEGIES[self.strategy].PARAMS]
        return {k: getattr(self, k) for k in keys if getattr(self, k) is not None}

    def with_defaults(self) -> ESSection:
        """The strategy's defaults filled in, except those computed from the policy's size."""
        defaults = {k: v for k, v in STRATEGIES[self.strategy].PARAMS.items() if v is not None}
        return self.model_copy(update={**defaults, **self.settings()})


class PolicySection(_Section):
    hidden: int = Field(64, ge=1)
    init: Literal["norm-c", "unit-norm"] = Field(
        "norm-c",
        description="the first centre: each unit's incoming weights of unit norm, biases zero (norm-c), or one "
        "N(0, 1) vector over all parameters scaled to unit norm (unit-norm, the authors' code)",
    )
    input: Literal["raw", "running", "buffer"] = Field(
        "running",
        description="what the policy sees of its input, for every condition alike: as it is (raw), normalised "
        "with running statistics (running), or with statistics of the buffer under the extractor in use (buffer)",
    )
    input_scale: float = Field(1.0, gt=0, description="the input, after its treatment, times this (the authors: raw × 5)")
    normalize_fraction: float = Field(0.01, ge=0, le=1, description="share of episodes collecting input statistics")
    action_noise: float = Field(0.0, ge=0)


class EvalSection(_Section):
    episodes: int = Field(1, ge=1)
    post_episodes: int = Field(3, ge=1)
    max_steps: int | None = Field(None, ge=1, description="None: the environment's own episode length")
    kernels: Literal["numpy", "numba"] = Field(
        "numpy",
        description="how the workers compute each step's features and actions: numpy (the reference) or compiled "
        "with numba (needs evofeat[numba]; faster, equal to numpy within rounding, not bit for bit)",
    )


class ParallelSection(_Section):
    backend: Literal["serial", "processes", "ray"] = "processes"
    workers: int | None = Field(None, ge=1, description="None: one per core")
    ray_address: str | None = Field(
        None, description="ray: the cluster to join ('auto': the one this machine is in); None or 'local': a local Ray"
    )
    lost_workers_timeout_s: float = Field(
        60.0, gt=0, description="ray: stop when lost actors find no live node with a CPU for this long"
    )
    trainer_cpus: float = Field(
        1.0, ge=0, description="ray clusters, experiment --parallel-runs: CPUs each run's trainer actor reserves"
    )
    rows: int = Field(
        1, ge=1, le=32, description="episodes each worker steps together, refilled as they end (benchmarks/rows.py)"
    )


class LogSection(_Section):
    """Where a run's metrics go besides metrics.csv; never changes the numbers."""

    tensorboard: bool = Field(False, description="write every metrics column to RUN/tb/ (needs evofeat[tb])")


class FeaturesSection(_Section):
    """Feature learning (DESIGN §4–5); ignored by EtE."""

    hidden: int = Field(50, ge=1)
    window: int = Field(5, ge=1)
    random_episodes: int = Field(1000, ge=1, description="random-action episodes of the initial dataset")
    pretrain_epochs: int = Field(500, ge=0)
    continual_epochs: int = Field(10, ge=0, description="epochs per generation in * conditions")
    replace_fraction: float = Field(0.01, gt=0, le=1, description="share of the buffer renewed per generation")
    segment_steps: int = Field(100, ge=1, description="policy data enter the buffer as segments of this length")
    sequence_steps: int = Field(50, ge=1, description="AE-FM trains on chunks of this many steps")
    batch_size: int = Field(50, ge=1)
    lr: float = Field(1e-3, gt=0)
    pretrain_max_updates: int | None = Field(None, ge=1, description="cap on pre-training's minibatch updates")
    continual_max_updates: int | None = Field(None, ge=1, description="cap on each generation's minibatch updates (*)")
    mse_buffer_samples: int = Field(
        2048,
        ge=1,
        description="feature_mse_buffer is estimated on this many random samples of the buffer; fewer cost less and "
        "change that column alone (AE-FM*'s 2,048 chunks of 50 steps are most of its driver's time per generation)",
    )
    standardize_clip: float = Field(
        10.0,
        gt=0,
        description="the extractors' standardised inputs are clipped to ± this many standard deviations of the random "
        "dataset, so that a sensor constant there cannot standardise to hundreds later (inf: no bound, as in schema 2)",
    )
    device: str = "cpu"
    training: Literal["numpy", "numpy-aefm", "numba-aefm", "numba", "torch"] = Field(
        "numpy-aefm",
        description="on the CPU, minibatch updates written out in numpy (faster; equal to torch within float32 "
        "rounding) for StS and FStS (numpy), for StS, FStS and AE-FM (numpy-aefm), the same with AE-FM's LSTM steps "
        "compiled (numba-aefm, needs evofeat[numba]), StS's and FStS's compiled as well (numba, needs evofeat[numba]), or torch autograd and Adam for all (torch, the reference); AE "
        "and CUDA always use torch",
    )
    threads: int = Field(
        1, ge=1, description="torch and numpy BLAS threads of the main process (process-wide); the numbers depend on it"
    )
    overlap: bool = Field(
        False,
        description="* conditions: train the extractor while the workers evaluate the next generation, whose "
        "policy then sees the extractor one training phase behind (not the paper's algorithm)",
    )

    @field_validator("device")
    @classmethod
    def _known_device(cls, value: str) -> str:
        if value != "cpu" and not value.startswith("cuda"):
            raise ValueError(f"unknown device {value!r}: use cpu or cuda[:N]")
        return value


class Config(_Section):
    run: RunSection = RunSection()
    env: EnvSection = EnvSection()
    es: ESSection = ESSection()
    policy: PolicySection = PolicySection()
    eval: EvalSection = EvalSection()
    features: FeaturesSection = FeaturesSection()
    parallel: ParallelSection = ParallelSection()
    log: LogSection = LogSection()

    @property
    def env_id(self) -> str:
        return resolve_env_id(self.run.env)

    @property
    def condition(self) -> Condition:
        return Condition.parse(self.run.condition)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return self.env.model_dump(exclude_none=True)

    @model_validator(mode="after")
    def _env_options_fit(self) -> Config:
        if self.env.track_seed is not None and self.env_id != "evofeat/Racecar-v0":
            raise ValueError(f"env.track_seed applies to the racecar only, not to {self.run.env!r}")
        if self.env.reward is not None and not self._reward_modes:
            with_reward = ", ".join(info.short_name for info in ENVIRONMENTS.values() if info.rewards)
            raise ValueError(f"env.reward applies to the environments {with_reward}, not to {self.run.env!r}")
        return self

    @property
    def _reward_modes(self) -> tuple[str, ...]:
        info = env_info(self.env_id)
        return info.rewards if info is not None else ()

    @model_validator(mode="after")
    def _es_settings_fit(self) -> Config:
        es = self.es
        foreign = [key for key in es.settings(all_set=True) if key not in STRATEGIES[es.strategy].PARAMS]
        if foreign:
            raise ValueError(f"es.{', es.'.join(foreign)}: not a setting of {es.strategy}; {strategy_keys(es.strategy)}")
        return self

    @model_validator(mode="after")
    def _input_fits(self) -> Config:
        if self.policy.input == "buffer" and not self.condition.uses_extractor:
            raise ValueError("policy.input = 'buffer' needs an extractor's buffer, and EtE has none: use raw or running")
        if self.features.overlap and self.policy.input == "buffer":
            raise ValueError(
                "features.overlap cannot go with policy.input = 'buffer' (its statistics read the buffer while the "
                "extractor trains on it): use raw or running"
            )
        return self

    def resolved(self) -> Config:
        """Fill what defaults to 'automatic' so config.toml says exactly what ran."""
        out = self.model_copy(deep=True)
        if out.eval.max_steps is None:
            out.eval.max_steps = episode_steps(self.env_id)
        if out.parallel.workers is None:
            out.parallel.workers = os.cpu_count() or 1
        out.es = out.es.with_defaults()
        if out.env.reward is None and self._reward_modes:
            out.env.reward = self._reward_modes[0]
        return out

    def to_toml_dict(self) -> dict[str, Any]:
        """The file form: the schema first, so that a later evofeat reads it as it was meant."""
        return {"schema": SCHEMA, **self.model_dump(exclude_none=True)}


def _format_validation_error(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        where = ".".join(str(p) for p in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            section = str(e["loc"][0]) if len(e["loc"]) > 1 else ""
            known = _section_keys(section) if section else list(Config.model_fields)
            parts.append(f"{where}: unknown setting{did_you_mean(str(e['loc'][-1]), known)}")
        elif not where:  # a rule about several settings: the message names them
            parts.append(msg)
        else:
            parts.append(f"{where}: {msg} (got {e['input']!r})")
    return "invalid configuration: " + "; ".join(parts)


def _section_keys(section: str) -> list[str]:
    field = Config.model_fields.get(section)
    return list(field.annotation.model_fields) if field is not None else []


def setting_key(key: str, context: str = "") -> tuple[str, str]:
    """'es.sample_size' -> ('es', 'sample_size'), checked against the sections and their keys;
    `context` (e.g. the --set text) goes into the messages."""
    section, dot, name = key.strip().partition(".")
    where = f" in {context}" if context else ""
    if not dot or not name:
        raise EvofeatError(f"bad setting {key.strip()!r}{where}: expected section.key, e.g. es.sample_size")
    if section not in Config.model_fields:
        hint = did_you_mean(section, Config.model_fields)
        raise EvofeatError(f"unknown section {section!r}{where}{hint}: use one of {', '.join(Config.model_fields)}")
    if name not in _section_keys(section):
        if f"{section}.{name}" in REPLACED:
            raise EvofeatError(f"{key.strip()} is a setting of schema 1; schema 2 replaced it with {REPLACED[section + '.' + name]}")
        hint = did_you_mean(name, _section_keys(section))
        raise EvofeatError(f"unknown setting {key.strip()!r}{hint}: [{section}] has {', '.join(_section_keys(section))}")
    return section, name


def parse_override(text: str) -> tuple[str, str, Any]:
    """'es.sample_size=10' -> ('es', 'sample_size', 10); the value is read as TOML, else as a string."""
    key, sep, raw = text.partition("=")
    if not sep or "." not in key:
        raise EvofeatError(f"bad --set {text!r}: expected section.key=value, e.g. es.sample_size=10")
    section, name = setting_key(key, f"--set {text!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, name, value


def build_config(data: dict[str, Any], *, unversioned: int) -> Config:
    """A Config from a config's tables in any schema. `unversioned` is the schema of tables
    without a `schema` key: 1 for anything read from a file or a checkpoint (written before
    schemas existed), SCHEMA for tables built in memory; every caller says which (evofeat.schema)."""
    try:
        return Config.model_validate(migrate(data, unversioned))
    except ValidationError as err:
        raise EvofeatError(_format_validation_error(err)) from None


def resolve_preset_path(name: str | os.PathLike[str]) -> Path:
    """A TOML file on disk, else a preset shipped with evofeat ('presets/quick/walker2d.toml',
    'quick/walker2d.toml' and 'quick/walker2d' all name the same one; a bare name such as
    'mujoco-ete' names the one shipped preset of that name, if only one has it)."""
    path = Path(name)
    if path.is_file():
        return path
    rel = Path(*path.parts[1:]) if path.parts and path.parts[0] == "presets" else path
    for candidate in (PRESETS_DIR / rel, (PRESETS_DIR / rel).with_suffix(".toml")):
        if candidate.is_file():
            return candidate
    shipped = sorted(PRESETS_DIR.glob("*/*.toml"))
    if len(path.parts) == 1:
        same_name = [p for p in shipped if p.stem == path.name.removesuffix(".toml")]
        if len(same_name) == 1:
            return same_name[0]
        if same_name:
            raise EvofeatError(f"{str(name)!r} names several presets, say which: {_preset_names(same_name)}")
    raise _no_preset(path, shipped)


def _no_preset(path: Path, shipped: list[Path]) -> EvofeatError:
    """The refusal of a name that is neither a file nor a preset: the closest preset, and the
    names of its group (all 25 on one line would hide it). Names are compared without the
    'presets/' and '.toml' that all of them share, which would make any two look close."""
    rel = Path(*path.parts[1:]) if path.parts[:1] == ("presets",) else path
    typed = str(rel).removesuffix(".toml")
    shown = {str(p.relative_to(PRESETS_DIR).with_suffix("")): _preset_names([p]) for p in shipped}
    near = closest(typed, shown)
    group = PRESETS_DIR.joinpath(*Path(near or rel).parts[:1])
    if near is not None or (len(rel.parts) > 1 and group.is_dir()):
        listed = f"{group.relative_to(PRESETS_DIR.parent)}/ has {', '.join(p.stem for p in sorted(group.glob('*.toml')))}"
    else:
        groups = sorted({p.parent.name for p in shipped})
        listed = f"shipped presets are presets/GROUP/NAME.toml, GROUP one of {', '.join(groups)}"
    return EvofeatError(f"no config file or preset {str(path)!r}{did_you_mean(typed, shown, shown)}: {listed}")


def _preset_names(paths: list[Path]) -> str:
    return ", ".join(str(p.relative_to(PRESETS_DIR.parent)) for p in paths)


def read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise EvofeatError(f"{path}: not valid TOML ({err})") from None
    except OSError as err:
        raise EvofeatError(f"cannot read {path}: {err.strerror}") from None


def load_config(
    preset: str | os.PathLike[str] | Mapping[str, Any] | None = None,
    overrides: dict[tuple[str, str], Any] | None = None,
    sets: list[str] | None = None,
) -> Config:
    """Defaults < preset (a TOML file, a shipped preset's name, or the same tables as a dict; a
    file without `schema` is schema 1, a dict the current schema) <
    `overrides` (CLI flags, API keywords) < `sets` (--set, applied last)."""
    unversioned = SCHEMA
    if isinstance(preset, Mapping):
        data: dict[str, Any] = copy.deepcopy(dict(preset))
    elif preset is not None:
        data, unversioned = read_toml(resolve_preset_path(preset)), 1
    else:
        data = {}
    data.pop("experiment", None)  # the grid of `evofeat experiment` (evofeat.experiments): not a run setting
    changes = dict(overrides or {})
    for text in sets or []:
        section, name, value = parse_override(text)
        changes[(section, name)] = value
    for (section, name), value in changes.items():
        if not isinstance(data.setdefault(section, {}), dict):
            raise EvofeatError(f"[{section}] must be a table in the config file")
        data[section][name] = value
    return build_config(data, unversioned=unversioned)


def fingerprint(settings: dict[str, Any]) -> str:
    """SHA-256 of settings in a canonical JSON form: equal settings, equal fingerprints."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


# The settings that never change what a run computes, in one place (docs/design.md#the-run-directory).


def results_neutral(*run_keys: str) -> dict[str, Any]:
    """A model_dump `exclude` of how and where a run runs ([parallel], [log], run.out) and of
    the [run] keys named, which decide only where it ends or what it writes on the way."""
    return {"parallel": True, "log": True, "run": {"out", *run_keys}}


# An existing run is the one asked for when it differs in these alone (a larger budget raises its own).
SAME_RUN_IGNORES = results_neutral("steps")
# A checkpoint may be resumed under another budget, early-stop rules, traces and checkpoint times.
RESUME_NEUTRAL = results_neutral("steps", "trace", "pretrain_checkpoint_s", "checkpoint_s", "stop_fitness", "stop_patience")
# [features] keys that pre-training never reads: a condition and its * twin share a pre-training
# that differs in these alone.
AFTER_PRETRAINING = ("continual_epochs", "continual_max_updates", "replace_fraction", "segment_steps", "overlap")


def differences(old: dict[str, Any], new: dict[str, Any], form: str = "{old!r} there, {new!r} now") -> list[str]:
    """['features.pretrain_epochs: 5 there, 500 now', ...]: the keys of two nested settings
    dictionaries whose values differ, each with its two values in `form`, for messages that say
    what to change."""
    a, b = _flat(old), _flat(new)
    return [f"{k}: {form.format(old=a.get(k), new=b.get(k))}" for k in sorted(a.keys() | b.keys()) if a.get(k) != b.get(k)]


def changed_settings(made: Config, asked: Config, ignored: dict[str, Any]) -> list[str]:
    """differences() of a run's recorded settings and the ones asked for, leaving out `ignored`
    (a model_dump exclude: SAME_RUN_IGNORES, say)."""
    return differences(made.model_dump(exclude=ignored), asked.model_dump(exclude=ignored))


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
