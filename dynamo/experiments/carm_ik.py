"""Experiment ``carm_ik``: the inverse-kinematics validation of Friedman 2008, Section 3.3.

Config (TOML)::

    experiment = "carm_ik"
    seed = 0
    solvers = ["thesis", "dls"]      # thesis = Chapter 3 method, dls = dynamo.solve_ik
    [validation]
    subsample = 1                    # every k-th of the 15,900 Table 3.3 points (1 = all)
    trajectory = true                # the Table 3.5 rectangle (71 poses)
    offgrid_targets = 10000          # FK of q uniform inside the joint limits (0 = skip)
    [success]
    position_tol_mm = 0.01
    orientation_tol_rad = 1e-5
    [thesis]
    batch_size = 64
    d1_resolution_mm = 0.0           # 0: keep the 0.001 mm search precision
    [dls]                            # options of dynamo.solve_ik (see CARM_DLS_OPTIONS)
    n_seeds = 4 ...

Writes ``metrics.json`` (per solver and data set: Table 3.4/3.6-style J_max, J_mean,
J_99.6%, their position-only (nm) and orientation-only (deg) equivalents, position and
rotation-angle errors, success rate, time) and ``ik_error_histogram.png`` (Figure 3.9:
10-bin histograms of Jp, 100·Jo and J on the validation points).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._ik import make_ik_solver, pose_errors
from dynamo.experiments._config import Field, validate
from dynamo.errors import ConfigError, InputError
from dynamo.systems import carm_ik
from dynamo.systems import carm_kinematics as ck
from dynamo.systems.carm_params import PUBLISHED_PARAMS

#: dynamo.solve_ik options tuned for the C-Arm (length scale 0.3 m: 1 rad ~ 0.3 m).
CARM_DLS_OPTIONS = dict(
    n_seeds=4,
    n_candidates=2048,
    screen_iterations=2,
    iterations=8,
    restarts=6,
    restart_seeds=16,
    restart_iterations=20,
    length_scale=0.3,
    damping=0.1,
    position_tol=1e-8,
    orientation_tol=1e-8,
)

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("carm_ik",)),
    "name": Field(str, "", "free-form run name"),
    "seed": Field(int, 0, "PRNG seed"),
    "solvers": Field(list, ["thesis", "dls"], "solvers to run: thesis, dls"),
    "validation": {
        "subsample": Field(int, 1, "use every k-th validation point", positive=True),
        "trajectory": Field(bool, True, "run the Table 3.5 rectangle trajectory"),
        "offgrid_targets": Field(int, 10000, "random targets inside the joint limits (0 = none)"),
    },
    "success": {
        "position_tol_mm": Field(float, 0.01, "success: position error below (mm)", positive=True),
        "orientation_tol_rad": Field(float, 1e-5, "success: rotation angle below (rad)", positive=True),
    },
    "thesis": {
        "batch_size": Field(int, 64, "targets vmapped together", positive=True),
        "d1_resolution_mm": Field(float, 0.0, "round final d1 to this (mm); 0 = no rounding"),
    },
    "dls": {k: Field(type(v), v, "dynamo.solve_ik option") for k, v in CARM_DLS_OPTIONS.items()},
}


def make_carm_dls_solver(params=None, jacobian="geometric", **overrides):
    """The generic solver configured for the C-Arm: ``solve(targets (B,4,4), key) -> IKResult``.

    ``jacobian``: ``"geometric"`` (default; from the modified-DH link frames, one forward
    pass, ~2x faster end to end) or ``"autodiff"`` (``jax.jacfwd`` of the 4x4 FK).
    """
    params = PUBLISHED_PARAMS if params is None else params
    opts = {**CARM_DLS_OPTIONS, **overrides}
    if jacobian == "geometric" and "joint_frames" not in opts:
        opts["joint_frames"] = lambda q: ck.link_transforms(q, params)
        opts["prismatic"] = [True, False, False, False, False, False]  # d1 slides on the rail
    elif jacobian not in ("geometric", "autodiff"):
        raise InputError(f"jacobian must be 'geometric' or 'autodiff', got {jacobian!r}")

    def fk(q):
        return ck.forward_kinematics(q, params)

    return make_ik_solver(fk, ck.JOINT_LOWER, ck.JOINT_UPPER, **opts)


def prepare(raw: dict, path: str) -> dict:
    cfg = validate(raw, SCHEMA, path)
    bad = [s for s in cfg["solvers"] if s not in ("thesis", "dls")]
    if bad or not cfg["solvers"]:
        raise ConfigError(f"{path}: 'solvers' must list 'thesis' and/or 'dls', got {cfg['solvers']!r}")
    if cfg["validation"]["offgrid_targets"] < 0:
        raise ConfigError(f"{path}: 'validation.offgrid_targets' must be >= 0")
    if cfg["thesis"]["d1_resolution_mm"] < 0:
        raise ConfigError(f"{path}: 'thesis.d1_resolution_mm' must be >= 0")
    return {"config": cfg}


def datasets(cfg, params=PUBLISHED_PARAMS):
    """``{name: (targets (B,4,4), q_true (B,6) or None)}`` of the configured validation."""
    fk = jax.jit(jax.vmap(lambda q: ck.forward_kinematics(q, params)))
    out = {}
    qv = carm_ik.validation_joint_points()[:: cfg["validation"]["subsample"]]
    out["validation_points"] = (np.asarray(fk(jnp.asarray(qv))), qv)
    if cfg["validation"]["trajectory"]:
        out["trajectory"] = (carm_ik.rectangle_trajectory(params), None)
    n = cfg["validation"]["offgrid_targets"]
    if n:
        qo = np.asarray(ck.sample_q(jax.random.PRNGKey(cfg["seed"] + 1), (n,)))
        out["offgrid"] = (np.asarray(fk(jnp.asarray(qo))), qo)
    return out


def _closest_accepted(res, q_true):
    """Figure 3.7: among the accepted solutions the one closest to the validation point."""
    q = np.asarray(res.q).reshape(len(q_true), -1, 6)
    acc = np.asarray(res.accepted).reshape(len(q_true), -1)
    d = np.abs(q - q_true[:, None, :])
    d[..., 1:] = np.abs((d[..., 1:] + np.pi) % (2 * np.pi) - np.pi)
    dist = np.where(acc, d.sum(-1), np.inf)
    k = np.argmin(dist, axis=1)
    chosen = q[np.arange(len(q_true)), k]
    return np.where(acc.any(1)[:, None], chosen, np.asarray(res.best_q))


def solve(solver, targets, q_true, cfg, params=PUBLISHED_PARAMS, dls=None, key=None):
    """Run one solver on ``targets``; return ``(q (B,6), seconds, extra dict)``.

    Times exclude compilation: a first call on the same shapes warms up (its result is
    reused when the timing call is not needed twice).
    """
    if solver == "thesis":
        res_mm = cfg["thesis"]["d1_resolution_mm"]
        opts = dict(
            batch_size=cfg["thesis"]["batch_size"], d1_resolution=(res_mm / carm_ik.MM_PER_M) if res_mm > 0 else None
        )
        # compile: the first chunk has the shape of every chunk of the timed call
        jax.block_until_ready(carm_ik.solve_batch(jnp.asarray(targets[:1024]), params, **opts))
        t0 = time.perf_counter()
        res = carm_ik.solve_batch(jnp.asarray(targets), params, **opts)
        jax.block_until_ready(res)
        dt = time.perf_counter() - t0
        q = _closest_accepted(res, q_true) if q_true is not None else np.asarray(res.best_q)
        n_sol = np.asarray(res.n_solutions)
        extra = {
            "accepted_J_below_1e-5_fraction": float(np.mean(np.asarray(res.success))),
            "multiple_solutions": int(np.sum(n_sol > 1)),
            "solutions_per_target_histogram": np.bincount(n_sol, minlength=6).tolist(),
            "best_branch_counts": {
                "S5!=0": int(np.sum(np.asarray(res.best_branch) == 0)),
                "S5=0": int(np.sum(np.asarray(res.best_branch) == 1)),
            },
            "unreachable_by_eq_3_26": int(np.sum(~np.asarray(res.reachable))),
        }
        return q, dt, extra
    solve_fn = dls if dls is not None else make_carm_dls_solver(params, **cfg["dls"])
    key = jax.random.PRNGKey(cfg["seed"]) if key is None else key
    T = jnp.asarray(targets)
    solve_fn.warmup(T, key)  # compile first pass and restart chunk
    t0 = time.perf_counter()
    res = solve_fn(T, jax.random.fold_in(key, 1))
    jax.block_until_ready(res.q)
    dt = time.perf_counter() - t0
    return (
        np.asarray(res.q),
        dt,
        {
            "solver_success_flag_fraction": float(np.mean(np.asarray(res.success))),
            "restarted_targets": int(np.sum(np.asarray(res.seed) < 0)),
        },
    )


def error_metrics(q, targets, cfg, params=PUBLISHED_PARAMS):
    """Per-target errors of joint solutions ``q`` for ``targets`` and their summary."""
    fk = jax.vmap(lambda x: ck.forward_kinematics(x, params))
    T = fk(jnp.asarray(q))
    Tt = jnp.asarray(targets)
    J, Jp, Jo = (np.asarray(x) for x in jax.vmap(carm_ik.thesis_error)(T, Tt))
    dp, dth = (np.asarray(x) for x in jax.vmap(pose_errors)(T, Tt))
    dp_mm = dp * carm_ik.MM_PER_M
    in_limits = np.asarray(ck.within_limits(jnp.asarray(q), atol=1e-12))
    ok = (dp_mm < cfg["success"]["position_tol_mm"]) & (dth < cfg["success"]["orientation_tol_rad"]) & in_limits

    def table_row(x):
        # J is mm-equivalent: J mm of position only = J * 1e6 nm; orientation only:
        # J = 100 Jo -> Jo = J / 100 rad (see errata: the thesis's tables use J * 100).
        return {
            "J": float(x),
            "position_only_nm": float(x) * 1e6,
            "orientation_only_deg": math.degrees(float(x) / 100.0),
        }

    summary = {
        "n": int(len(J)),
        "table": {
            "J_max": table_row(np.max(J)),
            "J_mean": table_row(np.mean(J)),
            "J_99.6%": table_row(np.percentile(J, 99.6)),
        },
        "Jp_mm": {"max": float(np.max(Jp)), "mean": float(np.mean(Jp))},
        "Jo_rad": {"max": float(np.max(Jo)), "mean": float(np.mean(Jo))},
        "position_error_mm": {"max": float(np.max(dp_mm)), "mean": float(np.mean(dp_mm))},
        "rotation_angle_error_rad": {"max": float(np.max(dth)), "mean": float(np.mean(dth))},
        "success_rate": float(np.mean(ok)),
        "failures": int(np.sum(~ok)),
        "all_within_joint_limits": bool(np.all(in_limits)),
    }
    return summary, {"J": J, "Jp": Jp, "Jo": Jo}


def run(prepared: dict, results, progress: bool = True) -> dict:
    cfg = prepared["config"]
    data = datasets(cfg)
    metrics = {
        "definition": {
            "J": "eq 3.25: sqrt(Jp^2 + 1e4 Jo^2), Jp in mm, Jo = ZYZ-angle error in rad (eq 3.24, sign corrected)",
            "success": f"position error < {cfg['success']['position_tol_mm']} mm and rotation angle "
            f"< {cfg['success']['orientation_tol_rad']} rad and inside the joint limits",
            "time_s": "wall time of one batched call after compilation, this machine",
        },
        "results": {},
    }
    per_point = {}
    dls = make_carm_dls_solver(**cfg["dls"]) if "dls" in cfg["solvers"] else None
    for solver in cfg["solvers"]:
        metrics["results"][solver] = {}
        for name, (targets, q_true) in data.items():
            if progress:
                print(f"carm_ik: {solver} on {name} ({len(targets)} targets)", flush=True)
            q, dt, extra = solve(solver, targets, q_true, cfg, dls=dls)
            summary, errs = error_metrics(q, targets, cfg)
            summary.update(time_s=dt, time_per_target_s=dt / len(targets), **extra)
            metrics["results"][solver][name] = summary
            per_point[(solver, name)] = errs
    _histogram(results, per_point, cfg["solvers"])
    results.write_json("metrics.json", metrics)
    return metrics


def _histogram(results, per_point, solvers):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(len(solvers), 3, figsize=(11, 3.2 * len(solvers)), squeeze=False)
    for row, solver in zip(axes, solvers):
        e = per_point[(solver, "validation_points")]
        for ax, (label, x) in zip(
            row,
            [
                ("position error Jp [mm]", e["Jp"]),
                ("orientation error 100·Jo [rad]", 100.0 * e["Jo"]),
                ("total error J", e["J"]),
            ],
        ):
            ax.hist(x, bins=10, color="C0" if solver == "thesis" else "C1")
            ax.set_yscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel("points")
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        row[0].set_title(f"{solver}: {len(e['J'])} validation points (cf. Figure 3.9)", loc="left", fontsize=9)
    fig.tight_layout()
    results.savefig("ik_error_histogram.png", fig)
