"""Experiment ``identify_data``: a robot's parameters from a user's recorded log.

The TOML twin of ``dynamo identify --robot ROBOT --data LOG --out DIR`` (the same
:func:`dynamo.identify.from_log`; see :mod:`dynamo._identify_data` for the pipeline and the
log's columns). Paths are relative to the config file's folder. Writes, besides the run's
``config.json``/``config.toml``: ``metrics.json``, ``parameters.json``, ``summary.txt``, the
plots ``heldout_torque.png``, ``residuals.png``, ``base_parameters.png`` and the identified
robot ``identified.urdf`` (a URDF robot) and ``identified.xml``.

    experiment = "identify_data"
    robot = "ur5_robot.urdf"          # URDF/MJCF path or a registered name
    data = "log.csv"                  # t, q_<joint>, tau_<joint>[, qd_<joint>, qdd_<joint>]
    fit = ["inertial", "armature", "viscous", "coulomb", "offset"]
    [filter]
    kind = "butterworth"              # or "savgol"
    cutoff_hz = 10.0
"""

from __future__ import annotations

import json
import os

from dynamo.errors import ConfigError, DynamoError
from dynamo.experiments._config import Field, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("identify_data",)),
    "name": Field(str, "", "free-form run name"),
    "robot": Field(str, doc="URDF or MJCF path (relative to the config) or a registered system name"),
    "data": Field(str, doc="the log: CSV with a header row, or NPZ (relative to the config)"),
    "heldout_data": Field(str, "", "a second log to validate on (default: the end of 'data')"),
    "true_params": Field(str, "", "JSON file of true parameter values (simulated logs), optional"),
    "fit": Field(list, ["inertial", "armature", "viscous", "coulomb", "offset"], "parameter groups to fit"),
    "heldout": Field(float, 0.2, "fraction at the end of the log kept for validation"),
    "rank_tolerance": Field(
        float, 1e-6, "smallest relative scaled singular value of an excited combination", positive=True
    ),
    "min_speed": Field(float, 0.0, "fit only equations of joints moving at least this fast (rad/s or m/s)"),
    "seed": Field(int, 0, "PRNG seed of the random states of the structural base parameters"),
    "filter": {
        "kind": Field(str, "butterworth", "zero-phase low-pass", choices=("butterworth", "savgol")),
        "cutoff_hz": Field(float, 0.0, "Butterworth cutoff, Hz (0: min(10 Hz, 0.2 × sample rate))"),
        "order": Field(int, 4, "filter order", positive=True),
        "savgol_half_window": Field(int, 25, "Savitzky–Golay half window, samples", positive=True),
        "parallel": Field(bool, False, "Butterworth: fit the regressor low-passed as the torque is"),
        "trim": Field(int, -1, "samples trimmed at each end (-1: automatic)"),
        "downsample": Field(int, 1, "keep every k-th sample after filtering", positive=True),
    },
    "physical_fit": {
        "enabled": Field(bool, True, "run the physically consistent fit of the full parameters"),
        "steps": Field(int, 4000, "optax Adam steps", positive=True),
        "prior_weight": Field(float, 1e-6, "weight of the relative prior on the file's values"),
    },
}


def _path(value: str, config: str) -> str:
    return value if not value or os.path.isabs(value) else os.path.join(os.path.dirname(os.path.abspath(config)), value)


def prepare(raw: dict, path: str) -> dict:
    from dynamo import _identify_data

    cfg = validate(raw, SCHEMA, path)
    try:
        fit = _identify_data.FIT_TERMS if not cfg["fit"] else tuple(cfg["fit"])
        bad = [x for x in fit if x not in _identify_data.FIT_TERMS]
        if bad:
            raise ConfigError(f"{path}: 'fit' must list some of {', '.join(_identify_data.FIT_TERMS)}, got {bad}")
        robot = cfg["robot"]
        candidate = _path(robot, path)
        system = _identify_data.load_robot(candidate if os.path.exists(candidate) else robot)
    except ConfigError:
        raise
    except DynamoError as err:
        raise ConfigError(f"{path}: 'robot': {err}") from None
    for key in ("data", "heldout_data", "true_params"):
        p = _path(cfg[key], path)
        if p and not os.path.isfile(p):
            raise ConfigError(f"{path}: '{key}' file {cfg[key]!r} does not exist")
    if not 0 <= cfg["heldout"] < 0.9:
        raise ConfigError(f"{path}: 'heldout' must be a fraction in [0, 0.9), got {cfg['heldout']}")
    true = None
    if cfg["true_params"]:
        try:
            with open(_path(cfg["true_params"], path)) as f:
                true = json.load(f)
        except ValueError as err:
            raise ConfigError(f"{path}: 'true_params' is not a JSON object: {err}") from None
    return {"config": cfg, "system": system, "fit": fit, "true": true, "path": path}


def run(prepared: dict, results, progress: bool = True) -> dict:
    """Run :func:`dynamo.identify.from_log` and write its report into ``results``."""
    from dynamo import _identify_data

    cfg, path = prepared["config"], prepared["path"]
    flt, phys = cfg["filter"], cfg["physical_fit"]
    true = dict(prepared["true"]) if prepared["true"] else None
    offsets = true.pop("offsets", None) if true else None
    result = _identify_data.from_log(
        prepared["system"],
        _path(cfg["data"], path),
        fit=prepared["fit"],
        filter=flt["kind"],
        cutoff_hz=flt["cutoff_hz"] or None,
        filter_order=flt["order"],
        savgol_half_window=flt["savgol_half_window"],
        trim=None if flt["trim"] < 0 else flt["trim"],
        heldout=cfg["heldout"],
        heldout_log=_path(cfg["heldout_data"], path) or None,
        rank_tolerance=cfg["rank_tolerance"],
        downsample=flt["downsample"],
        true_params=true,
        true_offsets=offsets,
        physical=phys["enabled"],
        physical_steps=phys["steps"],
        prior_weight=phys["prior_weight"],
        min_speed=cfg["min_speed"],
        parallel_filter=flt["parallel"],
        seed=cfg["seed"],
    )
    result.write_into(results)
    if progress:
        print(result.summary())
    return result.metrics
