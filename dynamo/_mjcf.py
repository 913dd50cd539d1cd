"""MJCF export of the registered rigid systems (``dynamo export-mjcf``), through the writer of
:mod:`dynamo._core.mjcf` (whose docstring gives the rigid-body model format)."""

from __future__ import annotations

import importlib
import os
from typing import Any, Mapping, Optional

from dynamo._core.mjcf import mjcf_from_model  # noqa: F401  (re-exported)
from dynamo.errors import DynamoError, InputError

__all__ = ["mjcf_from_model", "rigid_body_model_of", "export_mjcf", "mujoco_model"]


def rigid_body_model_of(system, params: Optional[Mapping[str, Any]] = None) -> dict:
    """The rigid-body model of a registered ``system`` (a :class:`System` or its name).

    Raises:
      DynamoError: the system's module has no ``rigid_body_model`` (not a rigid serial system).
    """
    from dynamo import systems

    system = systems.load(system) if isinstance(system, str) else system
    registered = system.name in systems.names()
    module = importlib.import_module(systems.module_name(system.name) if registered else system.lagrangian.__module__)
    builder = getattr(module, "rigid_body_model", None)
    if builder is None:
        exportable = [n for n in systems.names()
                      if hasattr(importlib.import_module(systems.module_name(n)), "rigid_body_model")]
        raise DynamoError(
            f"system {system.name!r} has no rigid-body description (rigid_body_model in "
            f"{module.__name__}), so it cannot be exported to MJCF; exportable systems: "
            f"{', '.join(exportable) or 'none'}"
        )
    if params is not None:
        params = system.check_params(params)
        params = {k: float(v) for k, v in params.items()}
    return builder(params)


def export_mjcf(system, path: Optional[str] = None, params: Optional[Mapping[str, Any]] = None) -> str:
    """MJCF text of ``system``; also written to ``path`` (atomically) when given."""
    text = mjcf_from_model(rigid_body_model_of(system, params))
    if path is not None:
        directory = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(directory):
            raise InputError(f"cannot write {path}: folder {directory} does not exist")
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return text


def mujoco_model(system, params: Optional[Mapping[str, Any]] = None):
    """A compiled ``mujoco.MjModel`` of ``system`` (float64, from :func:`export_mjcf`)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(export_mjcf(system, params=params))
