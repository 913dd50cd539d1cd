"""Experiment ``rollout``: a batch of passive rollouts from random initial states.

Config (TOML)::

    experiment = "rollout"
    system = "phantom"       # a registered name, or "module:attribute" of your own System
    seed = 0                 # all randomness comes from here
    batch = 16               # rollouts per sweep point
    [params]                 # overrides of the published parameters (SI)
    [rollout]
    dt = 1e-4                # s
    steps = 10000
    save_every = 10
    [initial]
    q_low = []               # empty: the system's own sampler of valid configurations
    q_high = []
    qd_max = 1.0             # rad/s (or m/s): q̇0 ~ U(−qd_max, qd_max)
    [sweep]                  # optional: "params.<key>" or "initial.qd_max" -> list
    sweep_mode = "zip"       # or "product"

``system = "my_robot:pendulum"`` runs a user's system: module ``my_robot`` (from
``sys.path`` or the config file's folder), attribute ``pendulum``, a ``dynamo.System`` or a
zero-argument callable returning one (:func:`dynamo.experiments._config.resolve_system`).

All sweep points and rollouts run as ONE vmapped batch (sweep points × batch). Every sweep
point uses the same random draws (common random numbers), so points differ only by the
swept values. Writes ``metrics.json`` (per-point energy drift), ``q.png``, ``energy_drift.png``
and ``trajectory.npz``, with P sweep points (1 without a sweep), B = ``batch`` rollouts per
point, T = steps / save_every + 1 saved samples, n degrees of freedom and m inputs:

    t              (T,)          s
    q, qd          (P, B, T, n)  rollout [p, b] is sweep point p's b-th random start
    u              (P, B, T, m)  the input (zeros: the rollouts are passive)
    energy_drift   (P, B, T)     |E(t) − E(0)| / max_t T(t)
    sweep_keys     (K,)          the swept dotted keys (strings; K = 0 without a sweep)
    sweep_values   (P, K)        their values at each point
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._simulate import energy_drift, simulate
from dynamo.errors import ConfigError, ParameterError
from dynamo.experiments._config import Field, apply_point, expand_sweep, resolve_system, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("rollout",)),
    "name": Field(str, "", "free-form run name"),
    "system": Field(str, doc="registered system name or 'module:attribute'"),
    "seed": Field(int, 0, "PRNG seed"),
    "batch": Field(int, 16, "rollouts per sweep point", positive=True),
    "params": Field(dict, {}, "parameter overrides, SI", free_table=True),
    "rollout": {
        "dt": Field(float, doc="RK4 step, s", positive=True),
        "steps": Field(int, doc="number of RK4 steps", positive=True),
        "save_every": Field(int, 1, "keep every k-th state", positive=True),
    },
    "initial": {
        "q_low": Field(list, [], "lower bounds of q0 (empty: system sampler)"),
        "q_high": Field(list, [], "upper bounds of q0"),
        "qd_max": Field(float, 1.0, "q̇0 ~ U(-qd_max, qd_max)"),
    },
    "output": {"plot_rollouts": Field(int, 4, "rollouts drawn in q.png", positive=True)},
    "sweep": Field(dict, {}, "dotted key -> list of values", free_table=True),
    "sweep_mode": Field(str, "zip", "how sweep lists combine", choices=("zip", "product")),
}


def prepare(raw: dict, path: str) -> dict:
    """Validate everything (schema, system, params, sweep) before any work starts."""
    cfg = validate(raw, SCHEMA, path)
    system = resolve_system(cfg["system"], path)
    unknown = sorted(set(cfg["params"]) - set(system.params))
    if unknown:
        raise ConfigError(
            f"{path}: unknown key 'params.{unknown[0]}' for system {system.name!r} (known: {', '.join(system.params)})"
        )
    for k, v in cfg["params"].items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ConfigError(f"{path}: 'params.{k}' must be a number, got {v!r}")
    n = system.n_dof
    lo, hi = cfg["initial"]["q_low"], cfg["initial"]["q_high"]
    if bool(lo) != bool(hi) or (lo and (len(lo) != n or len(hi) != n)):
        raise ConfigError(f"{path}: 'initial.q_low' and 'initial.q_high' must both list {n} numbers")
    for name, values in (("q_low", lo), ("q_high", hi)):
        for i, v in enumerate(values):
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ConfigError(f"{path}: 'initial.{name}[{i}]' must be a number, got {v!r}")
    if lo and not all(a <= b for a, b in zip(lo, hi)):
        i = next(i for i, (a, b) in enumerate(zip(lo, hi)) if a > b)
        raise ConfigError(f"{path}: 'initial.q_low[{i}]' = {lo[i]!r} exceeds 'initial.q_high[{i}]' = {hi[i]!r}")
    if not lo and system.sample_q is None:
        raise ConfigError(f"{path}: system {system.name!r} has no sampler; give initial.q_low/q_high")
    if cfg["rollout"]["steps"] % cfg["rollout"]["save_every"]:
        raise ConfigError(f"{path}: 'rollout.save_every' must divide 'rollout.steps'")

    def sweepable(key):
        if key.startswith("params.") and key[7:] in system.params:
            return True, ""
        if key == "initial.qd_max":
            return True, ""
        return False, "only 'params.<name>' of the system and 'initial.qd_max' can be swept"

    keys, points = expand_sweep(cfg, cfg["sweep"], cfg["sweep_mode"], path, sweepable)
    for i, pt in enumerate(points):  # every point's parameters (positive masses, lengths...)
        swept = {k[len("params.") :]: v for k, v in zip(keys, pt) if k.startswith("params.")}
        try:
            system.check_params({**system.params, **cfg["params"], **swept})
        except ParameterError as err:
            where = f" (sweep point {i})" if swept else ""
            raise ConfigError(f"{path}: {err}{where}") from None
    return {"config": cfg, "system": system, "sweep_keys": keys, "sweep_points": points}


def run(prepared: dict, results, progress: bool = True) -> dict:
    """Run the prepared experiment, writing into the open :class:`ResultsDir` ``results``."""
    cfg, system = prepared["config"], prepared["system"]
    keys, points = prepared["sweep_keys"], prepared["sweep_points"]
    n, batch = system.n_dof, cfg["batch"]
    point_cfgs = [apply_point(cfg, keys, pt) for pt in points]

    key_q, key_qd = jax.random.split(jax.random.PRNGKey(cfg["seed"]))
    if cfg["initial"]["q_low"]:
        lo = jnp.asarray(cfg["initial"]["q_low"], float)
        hi = jnp.asarray(cfg["initial"]["q_high"], float)
        q0 = lo + (hi - lo) * jax.random.uniform(key_q, (batch, n))
    else:
        q0 = system.sample_q(key_q, (batch,))
    unit_qd = jax.random.uniform(key_qd, (batch, n), minval=-1.0, maxval=1.0)

    P = len(points)
    q0_all = jnp.tile(q0, (P, 1))
    qd0_all = jnp.concatenate([pc["initial"]["qd_max"] * unit_qd for pc in point_cfgs])
    params_all = {
        k: jnp.repeat(jnp.asarray([float({**system.params, **pc["params"]}[k]) for pc in point_cfgs]), batch)
        for k in system.params
    }
    ro = cfg["rollout"]
    traj = simulate(
        system,
        q0_all,
        qd0_all,
        dt=ro["dt"],
        steps=ro["steps"],
        params=params_all,
        save_every=ro["save_every"],
        batch_params=True,
        progress=progress,
    )
    drift = np.asarray(energy_drift(system, traj, params_all, batch_params=True)).reshape(P, batch, -1)

    metrics = {
        "system": system.name,
        "n_rollouts": P * batch,
        "steps": ro["steps"],
        "dt": ro["dt"],
        "t_final": float(traj.t[-1]),
        "energy_drift_definition": "max_t |E(t) - E(0)| / max_t T(t) per rollout",
        "energy_drift_max": float(drift.max()),
        "sweep_keys": keys,
        "points": [
            {
                "values": dict(zip(keys, pt)),
                "energy_drift_max": float(drift[i].max()),
                "energy_drift_median": float(np.median(drift[i].max(-1))),
            }
            for i, pt in enumerate(points)
        ],
    }
    _plots(results, system, traj, drift, keys, points, batch, cfg["output"]["plot_rollouts"])
    by_point = lambda a: np.asarray(a).reshape(P, batch, *np.shape(a)[1:])  # noqa: E731  (P·B, ...) -> (P, B, ...)
    results.write_npz(
        "trajectory.npz",
        t=traj.t,
        q=by_point(traj.q),
        qd=by_point(traj.qd),
        u=by_point(traj.u),
        energy_drift=drift,
        sweep_keys=np.asarray(keys, dtype=str),
        sweep_values=np.asarray(points, dtype=float).reshape(P, len(keys)),
    )
    results.write_json("metrics.json", metrics)
    return metrics


def _plots(results, system, traj, drift, keys, points, batch, n_plot):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    t = np.asarray(traj.t)
    q = np.asarray(traj.q)
    fig, axes = plt.subplots(system.n_dof, 1, figsize=(7, 1.8 * system.n_dof + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for j, ax in enumerate(axes):
        for b in range(min(n_plot, batch)):
            ax.plot(t, q[b, :, j], lw=1)
        ax.set_ylabel(system.q_names[j])
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{system.name}: passive rollouts (first sweep point, {min(n_plot, batch)} of {batch})")
    fig.tight_layout()
    results.savefig("q.png", fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    floor = 1e-17
    for i, pt in enumerate(points):
        label = ", ".join(f"{k}={v:g}" for k, v in zip(keys, pt)) or "all rollouts"
        worst = drift[i].max(0)
        ax.semilogy(t, np.maximum(worst, floor), color=f"C{i % 10}", label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max |E - E0| / max T")
    ax.set_title(f"{system.name}: energy drift of RK4 (worst rollout per sweep point)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    results.savefig("energy_drift.png", fig)
