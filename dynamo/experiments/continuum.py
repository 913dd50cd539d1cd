"""Experiment ``continuum``: forced rollouts of the continuum robot(s) (the paper's Section 5
simulations) and the comparison of the paper's model with the PCC model.

Config (TOML)::

    experiment = "continuum"
    name = "..."
    systems = ["continuum"]          # one system, or ["continuum", "continuum_cc"] to compare
    [params]                         # overrides (SI); default m = 1 kg (NOT from the paper)
    m = 1.0
    [initial]                        # NOT from the paper (it gives no initial state)
    q = [0.3, 0.3, 0.3, 0.1, 0.1, 0.1]    # d_i (m), κ_i (1/m)
    qd = [0, 0, 0, 0, 0, 0]
    [input]                          # τ(t) = step·1[step_on ≤ t < step_off] + A·sin(2π f t)
    step = [0, 0, 1e-4, 0, 0, 0]     # generalized forces on (d1, d2, d3, κ1, κ2, κ3)
    step_on = 0.0                    # s
    step_off = 5.0                   # s
    sine_amplitude = [0, 0, 0, 0, 0, 0]
    sine_frequency = 0.2             # Hz
    [rollout]
    duration = 5.0                   # s
    dt = 1e-3                        # s, RK4
    save_every = 10
    [output]
    snapshots = 6                    # backbone shapes drawn per system
    [sweep]                          # optional: "params.m" = [...], one vmapped batch
    sweep_mode = "zip"

The input acts on the systems' own generalized coordinates: for ``"continuum"`` in the
paper's units (S1: τ_d in N·m², τ_κ in N·m² per 1/m…), for ``"continuum_cc"`` in SI (τ_d in
N, τ_κ in N·m²); the same numbers therefore mean different physical forces on the d rows.

Writes ``metrics.json`` (per system and sweep point: final state, range of every
coordinate, min over time of the section lengths, energy balance residual
``max_t |E(t) − E(0) − W(t)| / max_t T(t)`` with the input work ``W = ∫ q̇·τ dt`` by the
trapezoid rule on the saved samples), ``comparison.md`` (table of the final states),
``q.png`` (the six coordinates over time), ``tau.png`` (the input),
``shapes_<system>.png`` (the backbone drawn at ``snapshots`` instants) and the rollouts as
``trajectory.npz`` (S systems in the order of ``systems``, P sweep points, T saved samples):

    t          (T,)           s
    q, qd      (S, P, T, 6)   d_i (m), κ_i (1/m) and their rates
    u          (S, P, T, 6)   the input τ(t)
    systems    (S,)           the system names (strings)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo._simulate import simulate
from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, apply_point, expand_sweep, resolve_system, validate
from dynamo.systems import continuum as paper_model
from dynamo.systems import continuum_cc as pcc_model

#: How each continuum system draws its backbone ``q (6,) -> (k, 2)`` points (m).
BACKBONES = {"continuum": paper_model.backbone, "continuum_cc": pcc_model.backbone}

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("continuum",)),
    "name": Field(str, "", "free-form run name"),
    "systems": Field(list, ["continuum"], "continuum systems to run under the same input"),
    "params": Field(dict, {}, "parameter overrides, SI (m: total mass, kg)", free_table=True),
    "initial": {
        "q": Field(list, [0.3, 0.3, 0.3, 0.1, 0.1, 0.1], "q0: d_i (m), kappa_i (1/m); not from the paper"),
        "qd": Field(list, [0.0] * 6, "qd0"),
    },
    "input": {
        "step": Field(list, [0.0] * 6, "step amplitudes of tau"),
        "step_on": Field(float, 0.0, "step start, s"),
        "step_off": Field(float, 1e30, "step end, s"),
        "sine_amplitude": Field(list, [0.0] * 6, "sine amplitudes of tau"),
        "sine_frequency": Field(float, 0.2, "sine frequency, Hz"),
    },
    "rollout": {
        "duration": Field(float, doc="simulated time, s", positive=True),
        "dt": Field(float, doc="RK4 step, s", positive=True),
        "save_every": Field(int, 10, "keep every k-th state", positive=True),
    },
    "output": {"snapshots": Field(int, 6, "backbone shapes drawn per system", positive=True)},
    "sweep": Field(dict, {}, "dotted key -> list of values", free_table=True),
    "sweep_mode": Field(str, "zip", "how sweep lists combine", choices=("zip", "product")),
}


def _vector(cfg_value, key, path, n=6):
    if len(cfg_value) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in cfg_value):
        raise ConfigError(f"{path}: '{key}' must list {n} numbers, got {cfg_value!r}")
    if not np.all(np.isfinite(cfg_value)):
        raise ConfigError(f"{path}: '{key}' must be finite, got {cfg_value!r}")
    return [float(v) for v in cfg_value]


def prepare(raw: dict, path: str) -> dict:
    """Validate everything (schema, systems, params, state, input, sweep) before any work."""
    cfg = validate(raw, SCHEMA, path)
    names = cfg["systems"]
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"{path}: 'systems' must list distinct systems, got {names!r}")
    for name in names:
        if name not in BACKBONES:
            raise ConfigError(f"{path}: 'systems' entries must be among {sorted(BACKBONES)}, got {name!r}")
    sys_objs = [resolve_system(n, path, "systems") for n in names]
    known = set(sys_objs[0].params)
    for k, v in cfg["params"].items():
        if k not in known:
            raise ConfigError(f"{path}: unknown key 'params.{k}' (known: {', '.join(sorted(known))})")
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
            raise ConfigError(f"{path}: 'params.{k}' must be a positive number, got {v!r}")
    q0 = _vector(cfg["initial"]["q"], "initial.q", path)
    if min(q0[:3]) <= 0:
        raise ConfigError(f"{path}: 'initial.q' section lengths d1, d2, d3 must be positive, got {q0[:3]}")
    _vector(cfg["initial"]["qd"], "initial.qd", path)
    _vector(cfg["input"]["step"], "input.step", path)
    _vector(cfg["input"]["sine_amplitude"], "input.sine_amplitude", path)
    ro = cfg["rollout"]
    steps = int(round(ro["duration"] / ro["dt"]))
    if steps < 1 or abs(steps * ro["dt"] - ro["duration"]) > 1e-9 * ro["duration"]:
        raise ConfigError(f"{path}: 'rollout.duration' must be a whole number of 'rollout.dt' steps")
    if steps % ro["save_every"]:
        raise ConfigError(f"{path}: 'rollout.save_every' must divide the {steps} steps")

    def sweepable(key):
        if key.startswith("params.") and key[7:] in known:
            return True, ""
        return False, "only 'params.<name>' can be swept"

    keys, points = expand_sweep(cfg, cfg["sweep"], cfg["sweep_mode"], path, sweepable)
    for pt in points:
        if min(pt, default=1.0) <= 0:
            raise ConfigError(f"{path}: swept parameter values must be positive, got {list(pt)}")
    return {"config": cfg, "systems": sys_objs, "steps": steps, "sweep_keys": keys, "sweep_points": points}


def input_policy(t, x, p):
    """τ(t) = step·1[t_on ≤ t < t_off] + A·sin(2π f t), ``(6,)``; ``p`` holds the arrays."""
    on = ((t >= p["step_on"]) & (t < p["step_off"])).astype(x.dtype)
    return on * p["step"] + p["sine_amplitude"] * jnp.sin(2.0 * jnp.pi * p["sine_frequency"] * t)


def _policy_params(cfg):
    inp = cfg["input"]
    return {
        "step": jnp.asarray(inp["step"], float),
        "step_on": jnp.asarray(inp["step_on"], float),
        "step_off": jnp.asarray(inp["step_off"], float),
        "sine_amplitude": jnp.asarray(inp["sine_amplitude"], float),
        "sine_frequency": jnp.asarray(inp["sine_frequency"], float),
    }


def _energy_balance(system, q, qd, tau, t, params):
    """``max_t |E − E0 − W| / max_t T`` per rollout; q, qd, tau ``(P, T, 6)``, params ``(P,)``."""

    def one(q, qd, tau, p):
        E = jax.vmap(lambda a, b: engine.energy(system.lagrangian, a, b, p))(q, qd)
        power = jnp.sum(qd * tau, axis=-1)
        work = jnp.concatenate([jnp.zeros(1, q.dtype), jnp.cumsum(0.5 * (power[1:] + power[:-1]) * jnp.diff(t))])
        return jnp.max(jnp.abs(E - E[0] - work)) / jnp.maximum(jnp.max(E), jnp.finfo(q.dtype).tiny)

    return jax.jit(jax.vmap(one))(q, qd, tau, params)


def run(prepared: dict, results, progress: bool = True) -> dict:
    """Run the prepared experiment, writing into the open :class:`ResultsDir` ``results``."""
    cfg = prepared["config"]
    keys, points = prepared["sweep_keys"], prepared["sweep_points"]
    point_cfgs = [apply_point(cfg, keys, pt) for pt in points]
    P = len(points)
    q0 = jnp.tile(jnp.asarray(cfg["initial"]["q"], float), (P, 1))
    qd0 = jnp.tile(jnp.asarray(cfg["initial"]["qd"], float), (P, 1))
    pp = _policy_params(cfg)
    ro = cfg["rollout"]
    trajs, metrics = (
        {},
        {
            "systems": {},
            "sweep_keys": keys,
            "points": [dict(zip(keys, pt)) for pt in points],
            "energy_balance_definition": "max_t |E(t) - E(0) - W(t)| / max_t E(t), "
            "W = trapezoid of qd.tau on the saved samples",
        },
    )
    for system in prepared["systems"]:
        params = {
            k: jnp.asarray([float({**system.params, **pc["params"]}[k]) for pc in point_cfgs]) for k in system.params
        }
        traj = simulate(
            system,
            q0,
            qd0,
            dt=ro["dt"],
            steps=prepared["steps"],
            params=params,
            policy=input_policy,
            policy_params=pp,
            save_every=ro["save_every"],
            batch_params=True,
            progress=progress,
        )
        trajs[system.name] = traj
        balance = np.asarray(_energy_balance(system, traj.q, traj.qd, traj.u, traj.t, params))
        q = np.asarray(traj.q)
        metrics["systems"][system.name] = [
            {
                "q_final": q[i, -1].tolist(),
                "qd_final": np.asarray(traj.qd)[i, -1].tolist(),
                "q_change_final": (q[i, -1] - q[i, 0]).tolist(),
                "q_min": q[i].min(0).tolist(),
                "q_max": q[i].max(0).tolist(),
                "energy_final": float(
                    engine.energy(
                        system.lagrangian, traj.q[i, -1], traj.qd[i, -1], {k: v[i] for k, v in params.items()}
                    )
                ),
                "energy_balance_residual": float(balance[i]),
            }
            for i in range(P)
        ]
    metrics.update(
        {
            "t_final": float(trajs[prepared["systems"][0].name].t[-1]),
            "dt": ro["dt"],
            "steps": prepared["steps"],
            "q_names": list(prepared["systems"][0].q_names),
        }
    )
    results.write_text("comparison.md", _table(metrics, points, keys))
    _plots(results, prepared["systems"], trajs, cfg, keys, points)
    names = [s.name for s in prepared["systems"]]
    results.write_npz(
        "trajectory.npz",
        t=trajs[names[0]].t,
        **{k: np.stack([np.asarray(getattr(trajs[s], k)) for s in names]) for k in ("q", "qd", "u")},
        systems=np.asarray(names, dtype=str),
    )
    results.write_json("metrics.json", metrics)
    return metrics


def _table(metrics, points, keys) -> str:
    names = metrics["q_names"]
    lines = [
        "| system | sweep point | " + " | ".join(f"{n}(T)" for n in names) + " | energy balance |",
        "|---" * (len(names) + 3) + "|",
    ]
    for sname, rows in metrics["systems"].items():
        for i, row in enumerate(rows):
            label = ", ".join(f"{k}={v:g}" for k, v in zip(keys, points[i])) or "-"
            vals = " | ".join(f"{v:.6g}" for v in row["q_final"])
            lines.append(f"| {sname} | {label} | {vals} | {row['energy_balance_residual']:.1e} |")
    if len(metrics["systems"]) == 2:
        (a, ra), (b, rb) = metrics["systems"].items()
        lines += [
            "",
            f"Final-state difference {a} − {b} (first sweep point):",
            "",
            "| " + " | ".join(names) + " |",
            "|---" * len(names) + "|",
            "| " + " | ".join(f"{x - y:.3g}" for x, y in zip(ra[0]["q_final"], rb[0]["q_final"])) + " |",
        ]
    return "\n".join(lines) + "\n"


def _plots(results, sys_list, trajs, cfg, keys, points):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    names = sys_list[0].q_names
    units = ["m"] * 3 + ["1/m"] * 3
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for j in range(6):
        ax = axes[j % 3, j // 3]
        for s_i, system in enumerate(sys_list):
            traj = trajs[system.name]
            for p_i in range(len(points)):
                label = system.name + (" " + ", ".join(f"{k}={v:g}" for k, v in zip(keys, points[p_i])) if keys else "")
                ax.plot(
                    np.asarray(traj.t),
                    np.asarray(traj.q)[p_i, :, j],
                    lw=1.2,
                    ls=("-", "--", ":", "-.")[s_i % 4],
                    color=f"C{p_i % 10}",
                    label=label,
                )
        ax.set_ylabel(f"{names[j]} [{units[j]}]")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{cfg['name'] or 'continuum'}: coordinates over time")
    fig.tight_layout()
    results.savefig("q.png", fig)

    traj0 = trajs[sys_list[0].name]
    fig, axes = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    u = np.asarray(traj0.u)[0]
    for j in range(6):
        axes[j // 3].plot(np.asarray(traj0.t), u[:, j], label=f"tau{j + 1} ({names[j]})")
    for ax in axes:
        ax.legend(fontsize=7)
    axes[0].set_title("input: generalized forces on the lengths (top) and curvatures (bottom)")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    results.savefig("tau.png", fig)

    n_snap = cfg["output"]["snapshots"]
    for system in sys_list:
        traj = trajs[system.name]
        T = traj.q.shape[1]
        idx = np.unique(np.linspace(0, T - 1, n_snap).round().astype(int))
        draw = jax.jit(jax.vmap(BACKBONES[system.name]))
        curves = np.asarray(draw(traj.q[0, idx]))  # (k, 3 n, 2)
        n_per = curves.shape[1] // 3
        fig, ax = plt.subplots(figsize=(6.5, 5))
        cmap = plt.get_cmap("viridis")
        for c, k in enumerate(idx):
            col = cmap(c / max(len(idx) - 1, 1))
            for s in range(3):
                seg = curves[c, s * n_per : (s + 1) * n_per]
                ax.plot(
                    seg[:, 0],
                    seg[:, 1],
                    color=col,
                    lw=(3.0, 2.2, 1.4)[s],
                    label=f"t = {float(traj.t[k]):.2f} s" if s == 0 else None,
                )
                ax.plot(seg[-1, 0], seg[-1, 1], "o", color=col, ms=3)
        ax.plot([0], [0], "ks", ms=6)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")
        ax.legend(fontsize=7)
        ax.set_title(f"{system.name}: backbone at {len(idx)} instants (sections thick → thin)")
        fig.tight_layout()
        results.savefig(f"shapes_{system.name}.png", fig)
