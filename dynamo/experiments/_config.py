"""Experiment configs: TOML files validated against a schema before anything runs.

A schema is a dict ``{key: Field | dict}`` (nested dicts are TOML tables). Every error is
one line naming the file and the dotted key. A ``[sweep]`` table maps dotted keys to lists
of values; ``sweep_mode = "zip"`` (default: lists of equal length, point i takes element i
of every list) or ``"product"`` (every combination). Which keys may be swept is decided by
the experiment (a swept value must not change the compiled program).

A ``system`` value is resolved by :func:`resolve_system`: a registered name (``"phantom"``)
or a user's system as ``"module:attribute"`` (``"my_robot:pendulum"``), imported from
``sys.path`` and the config file's own folder.
"""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import math
import os
import sys
import tomllib
from typing import Any, Dict, List, Mapping, Optional, Tuple

from dynamo.errors import ConfigError, UnknownSystemError

__all__ = ["Field", "load_config", "validate", "expand_sweep", "resolve_system", "REQUIRED"]

REQUIRED = object()

_TYPE_NAMES = {
    int: "an integer",
    float: "a number",
    str: "a string",
    bool: "a boolean",
    list: "a list",
    dict: "a table",
}


@dataclasses.dataclass(frozen=True)
class Field:
    """A config field: its Python type, default (or REQUIRED), and a short doc."""

    type: type
    default: Any = REQUIRED
    doc: str = ""
    choices: Optional[Tuple[Any, ...]] = None
    positive: bool = False
    free_table: bool = False  # a table with arbitrary keys (checked by the experiment)


def _non_finite(value, dotted: str):
    """``(dotted key, value)`` of the first NaN or infinite float in ``value`` (a number, or
    lists and tables of them; ``[i]`` marks list items), or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (dotted, value)
    items = enumerate(value) if isinstance(value, list) else value.items() if isinstance(value, dict) else ()
    for k, v in items:
        bad = _non_finite(v, f"{dotted}[{k}]" if isinstance(value, list) else f"{dotted}.{k}")
        if bad is not None:
            return bad
    return None


def _type_ok(value, typ) -> bool:
    if typ is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if typ is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, typ)


def load_config(path: str) -> dict:
    """Parse a TOML file; a syntax error becomes a one-line :class:`ConfigError`."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML config file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: malformed TOML: {err}") from None


def validate(raw: Mapping[str, Any], schema: Mapping[str, Any], path: str, prefix: str = "") -> dict:
    """Return ``raw`` completed with defaults; raise on unknown, missing or mistyped keys."""
    out: Dict[str, Any] = {}
    for key in raw:
        if key not in schema:
            known = ", ".join(sorted(prefix + k for k in schema))
            raise ConfigError(f"{path}: unknown key '{prefix}{key}' (known keys here: {known})")
    for key, spec in schema.items():
        dotted = prefix + key
        if isinstance(spec, dict):
            sub = raw.get(key, {})
            if not isinstance(sub, dict):
                raise ConfigError(f"{path}: '{dotted}' must be a table, got {type(sub).__name__}")
            out[key] = validate(sub, spec, path, dotted + ".")
            continue
        if key not in raw:
            if spec.default is REQUIRED:
                raise ConfigError(f"{path}: missing required key '{dotted}' ({spec.doc})")
            out[key] = spec.default
            continue
        value = raw[key]
        if not _type_ok(value, spec.type):
            raise ConfigError(
                f"{path}: '{dotted}' must be {_TYPE_NAMES.get(spec.type, spec.type.__name__)}, got {value!r}"
            )
        bad = _non_finite(value, dotted)  # TOML allows nan and inf; no dynamo setting does
        if bad is not None:
            raise ConfigError(f"{path}: '{bad[0]}' must be a finite number, got {bad[1]!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(f"{path}: '{dotted}' must be one of {list(spec.choices)}, got {value!r}")
        if spec.positive and not value > 0:
            raise ConfigError(f"{path}: '{dotted}' must be positive, got {value!r}")
        out[key] = float(value) if spec.type is float else value
    return out


def _get(cfg: Mapping[str, Any], dotted: str):
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise KeyError(dotted)
        node = node[part]
    return node


def _set(cfg: dict, dotted: str, value) -> None:
    parts = dotted.split(".")
    node = cfg
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value


def expand_sweep(
    cfg: Mapping[str, Any], sweep: Mapping[str, Any], mode: str, path: str, sweepable
) -> Tuple[List[str], List[Tuple[Any, ...]]]:
    """Sweep points as ``(keys, [values_of_point_0, values_of_point_1, ...])``.

    ``sweepable(key) -> (ok, why)`` decides which dotted keys may vary. Each value must have
    the type of the field it replaces (numbers for numbers).
    """
    if not sweep:
        return [], [()]
    keys = list(sweep)
    for key in keys:
        ok, why = sweepable(key)
        if not ok:
            raise ConfigError(f"{path}: cannot sweep 'sweep.{key}': {why}")
        values = sweep[key]
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: 'sweep.{key}' must be a non-empty list, got {values!r}")
        for v in values:
            if not _type_ok(v, float):
                raise ConfigError(f"{path}: 'sweep.{key}' must list numbers, got {v!r}")
            if _non_finite(v, key) is not None:
                raise ConfigError(f"{path}: 'sweep.{key}' must list finite numbers, got {v!r}")
    lengths = {k: len(sweep[k]) for k in keys}
    if mode == "zip":
        if len(set(lengths.values())) != 1:
            desc = ", ".join(f"{k}: {n}" for k, n in lengths.items())
            raise ConfigError(
                f"{path}: sweep lists must have equal lengths with sweep_mode = 'zip' ({desc}); "
                "use sweep_mode = 'product' for every combination"
            )
        points = list(zip(*(sweep[k] for k in keys)))
    else:
        points = list(itertools.product(*(sweep[k] for k in keys)))
    return keys, [tuple(float(v) for v in p) for p in points]


def apply_point(cfg: Mapping[str, Any], keys, point) -> dict:
    """A deep copy of ``cfg`` with the dotted ``keys`` set to ``point``'s values."""
    import copy

    out = copy.deepcopy(dict(cfg))
    for k, v in zip(keys, point):
        _set(out, k, v)
    return out


def _import_user_module(module: str, folder: str):
    """``importlib.import_module(module)`` with ``folder`` appended to ``sys.path`` meanwhile
    (``sys.path`` keeps precedence, so a file beside the config cannot shadow an installed
    module)."""
    added = folder not in sys.path
    if added:
        sys.path.append(folder)
        importlib.invalidate_caches()  # a module file written just now
    try:
        return importlib.import_module(module)
    finally:
        if added and folder in sys.path:
            sys.path.remove(folder)


def resolve_system(value: Any, path: str, key: str = "system"):
    """The :class:`dynamo.System` that config ``path``'s ``key`` names.

    ``value`` is a registered name (``dynamo.systems.load``) or ``"module:attribute"``:
    ``module`` is imported from ``sys.path`` plus the config file's folder (so a
    ``my_robot.py`` beside the TOML works) and ``attribute`` (dotted for nested objects)
    must be a ``System`` or a zero-argument callable returning one. Every failure is a
    one-line :class:`ConfigError` naming ``path``, ``key`` and what was expected.
    """
    from dynamo import systems
    from dynamo.systems import System

    where = f"{path}: '{key}'"
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a registered system name or 'module:attribute', got {value!r}")
    if ":" not in value:
        try:
            return systems.load(value)
        except UnknownSystemError as err:
            raise ConfigError(f"{where}: {err} (or 'module:attribute' of a dynamo.System)") from None
    module, _, attr = value.partition(":")
    if (
        not module
        or not attr
        or ":" in attr
        or not all(p.isidentifier() for p in module.split("."))
        or not all(p.isidentifier() for p in attr.split("."))
    ):
        raise ConfigError(f"{where} must be 'module:attribute' (e.g. 'my_robot:pendulum'), got {value!r}")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        mod = _import_user_module(module, folder)
    except ModuleNotFoundError as err:
        if err.name is not None and (module == err.name or module.startswith(err.name + ".")):
            raise ConfigError(f"{where}: cannot import module {module!r} (searched sys.path and {folder})") from None
        raise ConfigError(f"{where}: importing module {module!r} failed: {type(err).__name__}: {err}") from None
    except Exception as err:  # the user's module raised while importing
        msg = str(err).splitlines()[0] if str(err) else ""
        raise ConfigError(f"{where}: importing module {module!r} failed: {type(err).__name__}: {msg}") from None
    obj = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"{where}: module {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, System) and callable(obj):
        try:
            obj = obj()
        except Exception as err:
            msg = str(err).splitlines()[0] if str(err) else ""
            raise ConfigError(f"{where}: calling {value}() failed: {type(err).__name__}: {msg}") from None
        if not isinstance(obj, System):
            raise ConfigError(f"{where}: {value}() must return a dynamo.System, got {type(obj).__name__}")
    if not isinstance(obj, System):
        raise ConfigError(
            f"{where}: {value} must be a dynamo.System or a zero-argument callable "
            f"returning one, got {type(obj).__name__}"
        )
    return obj
