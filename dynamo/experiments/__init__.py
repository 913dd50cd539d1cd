"""Experiments: a TOML config in, a results folder out (``dynamo run CONFIG --out DIR``).

Each experiment kind is a module with ``SCHEMA``, ``prepare(raw, path)`` (validation of
everything, before any work) and ``run(prepared, results, progress)``. Experiments that
compute rollouts also write them as ``trajectory.npz`` (keys and shapes in each module's
docstring).
"""

from __future__ import annotations

import importlib
from typing import Optional

from dynamo.errors import ConfigError
from dynamo.experiments._config import load_config
from dynamo.experiments._results import ResultsDir, default_out_dir, require

__all__ = ["run_config", "prepare_config", "KINDS"]

KINDS = {
    "rollout": "dynamo.experiments.rollout",
    "flexpar": "dynamo.experiments.flexpar",
    "carm_ik": "dynamo.experiments.carm_ik",
    "continuum": "dynamo.experiments.continuum",
    "carm_torques": "dynamo.experiments.carm_torques",
    "identify": "dynamo.experiments.identify",
    "identify_flexpar": "dynamo.experiments.identify_flexpar",
    "identify_data": "dynamo.experiments.identify_data",
    "itae_textbook": "dynamo.experiments.itae_textbook",
    "tune_flexpar": "dynamo.experiments.tune_flexpar",
    "tune_tracking": "dynamo.experiments.tune_tracking",
}


def prepare_config(path: str):
    """Load and validate ``path``; return ``(module, prepared)``. Raises ConfigError."""
    raw = load_config(path)
    kind = raw.get("experiment")
    if kind is None:
        raise ConfigError(f"{path}: missing required key 'experiment' (one of: {', '.join(KINDS)})")
    if kind not in KINDS:
        raise ConfigError(f"{path}: 'experiment' must be one of {list(KINDS)}, got {kind!r}")
    module = importlib.import_module(KINDS[kind])
    return module, module.prepare(raw, path)


def run_config(path: str, out: Optional[str] = None, progress: bool = True, force: bool = False) -> str:
    """Run the experiment of config ``path``; return the results folder it wrote.

    The resolved config (defaults filled in) is saved as ``config.json`` and a copy of the
    TOML as ``config.toml``. Nothing is written if validation fails. ``force``: replace an
    existing results folder ``out``, only once the new run has finished
    (:class:`ResultsDir`). The optional packages the run needs (matplotlib for the plots,
    tqdm for ``progress``) are checked before any work.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    module, prepared = prepare_config(path)
    require("matplotlib", "plot")  # every experiment writes plots
    if progress:
        require("tqdm", "progress", alternative="pass --no-progress")
    out = out or default_out_dir(path)
    with ResultsDir(out, replace=force, force_option="--force") as results:
        results.write_json("config.json", prepared["config"])
        with open(path) as src:
            results.write_text("config.toml", src.read())
        module.run(prepared, results, progress=progress)
    return out
