"""The systems registry: ``load(name)`` returns a :class:`System`.

One module per robot holds its Lagrangian and its published parameters; modules are
imported on first use so that loading one system does not build the others.
"""

from __future__ import annotations

import importlib
from typing import Dict, Tuple

from dynamo.errors import UnknownSystemError
from dynamo.systems._system import IdentificationSpec, System

__all__ = ["System", "IdentificationSpec", "load", "names", "module_name", "from_urdf", "from_mjcf", "from_mujoco"]

# name -> module defining `SYSTEM`
_REGISTRY: Dict[str, str] = {
    "phantom": "dynamo.systems.phantom",
    "continuum": "dynamo.systems.continuum",
    "continuum_cc": "dynamo.systems.continuum_cc",
    "carm": "dynamo.systems.carm",
    "flexpar": "dynamo.systems.flexpar",
}

_CACHE: Dict[str, System] = {}


def names() -> Tuple[str, ...]:
    """Names of the registered systems, sorted."""
    return tuple(sorted(_REGISTRY))


def module_name(name: str) -> str:
    """The module that defines the registered system ``name`` (e.g. for its rigid-body
    description); ``UnknownSystemError`` for an unknown name."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise UnknownSystemError(f"unknown system {name!r}; known systems: {', '.join(names())}")
    return _REGISTRY[name]


def load(name: str) -> System:
    """The registered system called ``name`` (the same object on every call).

    Raises:
      UnknownSystemError: ``name`` is not registered (the message lists known names).
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise UnknownSystemError(f"unknown system {name!r}; known systems: {', '.join(names())}")
    if name not in _CACHE:
        _CACHE[name] = importlib.import_module(_REGISTRY[name]).SYSTEM
    return _CACHE[name]


def from_urdf(path_or_xml, **kwargs) -> System:
    """A :class:`System` from a URDF file or text: see :func:`dynamo.systems.loaders.from_urdf`."""
    from dynamo.systems.loaders import from_urdf as load_urdf

    return load_urdf(path_or_xml, **kwargs)


def from_mjcf(path_or_xml, **kwargs) -> System:
    """A :class:`System` from an MJCF file or text (MuJoCo compiles it): see
    :func:`dynamo.systems.loaders.from_mjcf`."""
    from dynamo.systems.loaders import from_mjcf as load_mjcf

    return load_mjcf(path_or_xml, **kwargs)


def from_mujoco(model, **kwargs) -> System:
    """A :class:`System` from a compiled ``mujoco.MjModel``: see
    :func:`dynamo.systems.loaders.from_mujoco`."""
    from dynamo.systems.loaders import from_mujoco as load_model

    return load_model(model, **kwargs)
