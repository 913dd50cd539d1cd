"""Optional packages: import one, or say in one line which extra installs it."""

from __future__ import annotations

import importlib
from typing import Optional

from dynamo.errors import DynamoError

__all__ = ["EXTRAS", "require"]

EXTRAS = {
    "plot": "plots",
    "progress": "progress bars",
    "mujoco": "MuJoCo simulations and MJCF export",
    "mjx": "MJX baselines",
    "bench": "benchmarks",
}


def require(module: str, extra: str, what: Optional[str] = None, alternative: Optional[str] = None):
    """Import and return ``module``, or raise a one-line :class:`DynamoError` naming the
    extra that installs it, e.g. ``plots need matplotlib: pip install 'dynamo[plot]'``.

    ``what`` (a plural noun phrase) says what needs it; default: :data:`EXTRAS`[extra].
    ``alternative`` is appended as ``(or ...)``, e.g. ``"pass --no-progress"``.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        package = module.split(".")[0]
        tail = f" (or {alternative})" if alternative else ""
        raise DynamoError(
            f"{what or EXTRAS.get(extra, extra)} need {package}: pip install 'dynamo[{extra}]'{tail}"
        ) from None
