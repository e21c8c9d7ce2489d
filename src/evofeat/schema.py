"""Versions of the config schema (docs/design.md#config-schema).

Every config.toml evofeat writes starts with `schema = N`. A file without one was written before
versions existed and is schema 1. Reading a file migrates it to the current schema so that it
computes what it computed when it was written: each step below gives the settings that appeared
or changed meaning in version N+1 the value that means "as before" in version N. A setting whose
default changes gets a new version; one that only appears, with a default meaning "as before",
needs none.
"""

from __future__ import annotations

import copy
import math
from typing import Any

from evofeat.errors import EvofeatError

SCHEMA = 3

# schema 1 keys that schema 2 replaced, for the messages that refuse them
REPLACED = {
    "policy.normalize": "policy.input (raw, running or buffer)",
    "policy.continual_features": "policy.input (raw, running or buffer)",
}


def _one_to_two(data: dict[str, Any]) -> None:
    """Schema 2 gives the frozen extractor and its * twin one input treatment, policy.input,
    where schema 1 normalised frozen features (and observations) with running statistics and
    chose for * runs with policy.continual_features; policy.normalize = false meant raw for all.
    Schema 1 files also predate features.training, and were trained with torch."""
    policy = data.setdefault("policy", {})
    features = data.setdefault("features", {})
    if not isinstance(policy, dict) or not isinstance(features, dict):
        return  # not tables: validation says so
    for key in ("input", "input_scale"):
        if key in policy:
            raise EvofeatError(
                f"policy.{key} is a setting of schema 2, but this config has no `schema = 2` line and so is read "
                "as schema 1, where policy.normalize and policy.continual_features say what the policy sees: "
                "add `schema = 2` at the top and use policy.input alone"
            )
    normalize = policy.pop("normalize", True)
    continual = policy.pop("continual_features", "raw")
    if not isinstance(normalize, bool):
        raise EvofeatError(f"invalid configuration: policy.normalize: Input should be a valid boolean (got {normalize!r})")
    if continual not in ("raw", "buffer", "running"):
        raise EvofeatError(
            f"invalid configuration: policy.continual_features: Input should be 'raw', 'buffer' or 'running' (got {continual!r})"
        )
    condition = data.get("run", {}).get("condition", "EtE") if isinstance(data.get("run"), dict) else "EtE"
    if normalize is False:
        policy["input"] = "raw"
    elif isinstance(condition, str) and condition.endswith("*"):
        policy["input"] = continual
    else:
        policy["input"] = "running"
    features.setdefault("training", "torch")


def _two_to_three(data: dict[str, Any]) -> None:
    """Schema 3 clips the extractors' standardised inputs to ±10 standard deviations
    (features.standardize_clip); schema 2 left them unbounded, so that a sensor constant in the
    random dataset, its deviation floored at STD_FLOOR, could later standardise to hundreds.
    Schema 3 also trains AE-FM with the numpy update (features.training = "numpy-aefm", about
    twice as fast as torch); schema 2's default, "numpy", trained it with torch."""
    features = data.setdefault("features", {})
    if isinstance(features, dict):
        features.setdefault("standardize_clip", math.inf)
        features.setdefault("training", "numpy")


_STEPS = {1: _one_to_two, 2: _two_to_three}


def migrate(data: dict[str, Any], unversioned: int = SCHEMA) -> dict[str, Any]:
    """`data` (a config's tables, as read) in the current schema; `unversioned` is the version
    of a config without a `schema` key: 1 for files, the current one for settings given in code."""
    out = copy.deepcopy(data)
    version = out.pop("schema", unversioned)
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= SCHEMA:
        raise EvofeatError(
            f"schema = {version!r}: this evofeat reads schemas 1 to {SCHEMA}"
            + ("; a later evofeat wrote it" if isinstance(version, int) and version > SCHEMA else "")
        )
    for step in range(version, SCHEMA):
        _STEPS[step](out)
    return out
