"""Experiment ``flexpar``: the CT-1/2/3 inverse-dynamics control simulations of Korkmaz (2006).

Config (TOML)::

    experiment = "flexpar"
    variants = ["correct", "thesis"]   # model of plant and controller (see errata FP-1, FP-2)
    [simulation]
    dt = 1.5e-4                        # s, the published step
    t_stop = 1.2                       # s (not given in the thesis; chosen)
    save_every = 10
    baumgarte = 50.0                   # rad/s, constraint stabilisation of the plant
    singularity_threshold = 0.02       # stop a rollout whose singularity margin falls below
    model_error = 0.10                 # CT-2, CT-3: model parameters 10 % larger (section 5.4)
    [sweep]
    omega_o = [30.0, 50.0]             # rad/s
    condition = ["CT-1", "CT-2", "CT-3", "CT-3p"]

Conditions: CT-1 (no model error, no integral action), CT-2 (model error), CT-3 (model
error and integral action, the integrator starting empty as the thesis's eq 3.38 reads) and
CT-3p (CT-3 with the integrator preloaded, ∫e(0) = −(C4/C5) e(0); not in the thesis: from
the thesis's initial error the empty-integrator response of eq 3.39 overshoots by 75 % and
reaches the leg-2 IK singularity, see docs/errata.md).

Every (ω_o, condition) pair of one variant runs as ONE vmapped batch. Writes
``metrics.json`` (per-run peaks, steady-state errors, constraint drift, CT-1 deviation from
the linear error dynamics of eq 3.39, the smallest singularity margin along the ideal
response of eq 3.39), ``comparison.md`` (against Table 5.5 and eqs 5.169–5.174), per-run
plots ``<variant>_<CT>_w<ω>.png`` (task errors, motor torques, deflections) and the rollouts
as ``trajectory.npz`` (R runs = variants × (ω_o, condition) in the order of
``metrics["runs"]``, T saved samples; the closed-loop state X (22,) is θ (5), φ (3), θ̇ (5),
φ̇ (3), T (3), ∫e (3); a halted run keeps its last state):

    t               (T,)         s
    q, qd           (R, T, 8)    θ1..θ5, φ1..φ3 and their rates
    u               (R, T, 3)    the actuator torques T (X[..., 16:19], link side)
    X               (R, T, 22)   the whole closed-loop state
    error           (R, T, 3)    task error x_d − x (m, m, rad)
    margin          (R, T, 3)    singularity margins (drive, ik_leg1, ik_leg2)
    constraint      (R, T)       max |φ(q)|, m
    halted_at       (R,)         first step past the singularity threshold (−1: none)
    variant, condition (R,)      strings; omega_o (R,) rad/s
"""

from __future__ import annotations

import itertools

import numpy as np

from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, validate

#: (integral action, model error, integrator preloaded)
CONDITIONS = {
    "CT-1": (False, False, False),
    "CT-2": (False, True, False),
    "CT-3": (True, True, False),
    "CT-3p": (True, True, True),
}

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("flexpar",)),
    "name": Field(str, "", "free-form run name"),
    "variants": Field(list, ["correct"], "models to run: 'correct' and/or 'thesis'"),
    "params": Field(dict, {}, "plant parameter overrides, SI", free_table=True),
    "simulation": {
        "dt": Field(float, 1.5e-4, "ETDRK4 step, s", positive=True),
        "t_stop": Field(float, 1.2, "simulated time, s", positive=True),
        "save_every": Field(int, 10, "keep every k-th state", positive=True),
        "baumgarte": Field(float, 50.0, "constraint stabilisation frequency, rad/s"),
        "singularity_threshold": Field(float, 0.02, "stop below this singularity margin", positive=True),
        "model_error": Field(float, 0.10, "relative model error of CT-2, CT-3"),
    },
    "sweep": {
        "omega_o": Field(list, [30.0, 50.0], "ITAE bandwidths, rad/s"),
        "condition": Field(list, ["CT-1", "CT-2", "CT-3", "CT-3p"], "CT-1, CT-2, CT-3, CT-3p"),
    },
}


def prepare(raw: dict, path: str) -> dict:
    """Validate everything before any work starts."""
    from dynamo.systems import flexpar as fp

    cfg = validate(raw, SCHEMA, path)
    for v in cfg["variants"]:
        if v not in ("correct", "thesis"):
            raise ConfigError(f"{path}: 'variants' entries must be 'correct' or 'thesis', got {v!r}")
    if not cfg["variants"]:
        raise ConfigError(f"{path}: 'variants' must list at least one model")
    for k, v in cfg["params"].items():
        if k not in fp.PARAMS:
            raise ConfigError(f"{path}: unknown key 'params.{k}' for system 'flexpar' (known: {', '.join(fp.PARAMS)})")
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ConfigError(f"{path}: 'params.{k}' must be a number, got {v!r}")
    sw = cfg["sweep"]
    if not sw["omega_o"] or not all(
        isinstance(w, (int, float)) and not isinstance(w, bool) and w > 0 for w in sw["omega_o"]
    ):
        raise ConfigError(f"{path}: 'sweep.omega_o' must list positive numbers, got {sw['omega_o']!r}")
    if not sw["condition"] or any(c not in CONDITIONS for c in sw["condition"]):
        raise ConfigError(
            f"{path}: 'sweep.condition' entries must be among {list(CONDITIONS)}, got {sw['condition']!r}"
        )
    sim = cfg["simulation"]
    steps = round(sim["t_stop"] / sim["dt"])
    if steps % sim["save_every"]:
        raise ConfigError(f"{path}: 'simulation.save_every' must divide t_stop/dt = {steps}")
    points = [(float(w), c) for w, c in itertools.product(sw["omega_o"], sw["condition"])]
    return {"config": cfg, "points": points}


def run(prepared: dict, results, progress: bool = True) -> dict:
    """Run every variant's sweep as one vmapped batch; write metrics, comparison and plots."""
    from dynamo.published import flexpar as published  # the thesis's printed results (for the table only)
    from dynamo.systems import flexpar as fp
    from dynamo import flexpar_control as fc

    cfg, points = prepared["config"], prepared["points"]
    sim = cfg["simulation"]
    omegas = [w for w, _ in points]
    integral = [CONDITIONS[c][0] for _, c in points]
    errors = [sim["model_error"] if CONDITIONS[c][1] else 0.0 for _, c in points]
    preload = [CONDITIONS[c][2] for _, c in points]
    metrics = {
        "definitions": {
            "steady_state_error": "x_d - x at t_stop (m, m, deg)",
            "peak_torque_motor": "signed value of max |T_i / r_i| over the run (N m, motor side)",
            "peak_deflection_deg": "signed value of max |theta_i - phi_i| (deg)",
            "ct1_linear_deviation": "max_t |e(t) - e_lin(t)| with e_lin the solution of eq 3.39 from e(0) (m or rad)",
            "constraint_drift": "max_t |phi(q)| (m)",
            "ideal_min_margin": "smallest singularity margin (and where: condition, t in s) along x_d - e_lin, with "
            "e_lin the solution of eq 3.39 for the run's gains and integrator start: model-free",
        },
        "runs": [],
    }
    saved = {k: [] for k in ("X", "error", "margin", "constraint", "halted_at")}
    for variant in cfg["variants"]:
        res = fc.simulate_ct(
            omegas,
            integral,
            errors,
            variant=variant,
            t_stop=sim["t_stop"],
            dt=sim["dt"],
            save_every=sim["save_every"],
            params=cfg["params"] or None,
            baumgarte=sim["baumgarte"],
            singularity_threshold=sim["singularity_threshold"],
            on_singularity="flag",
            preload_integral=preload,
        )
        plant = fp.make_system(variant, fast=True)
        p = plant.check_params(cfg["params"] or None)
        r = np.array([p["r1"], p["r2"], p["r3"]])
        t = np.asarray(res.t)
        for k in saved:
            saved[k].append(np.asarray(getattr(res, k)))
        for b, (w, cond) in enumerate(points):
            X = np.asarray(res.X[b])
            err = np.asarray(res.error[b])
            T = X[:, 16:19]
            defl = (X[:, :3] - X[:, 5:8]) / fp.DEG
            run_metrics = {
                "variant": variant,
                "omega_o": w,
                "condition": cond,
                "halted_at_step": int(res.halted_at[b]),
                "halted_reason": None if int(res.halted_at[b]) < 0 else fc.HALT_REASONS[int(res.halted_why[b])],
                "initial_torques": X[0, 16:19].tolist(),
                "initial_phi": X[0, 5:8].tolist(),
                "steady_state_error": [float(err[-1, 0]), float(err[-1, 1]), float(err[-1, 2] / fp.DEG)],
                "peak_torque_motor": _signed_peak(T / r),
                "peak_deflection_deg": _signed_peak(defl),
                "constraint_drift": float(np.max(np.asarray(res.constraint[b]))),
            }
            gains = np.asarray(fc.itae_gains(w, CONDITIONS[cond][0]))
            e0 = initial_error(np.asarray(fc.desired_trajectory(0.0)), X[0], p)
            if cond == "CT-1":
                e_lin = fc.linear_error_solution(t, e0, gains, period=fc.PERIOD)
                run_metrics["ct1_linear_deviation"] = np.max(np.abs(err - e_lin), axis=0).tolist()
            ideal = fc.ideal_response_margins(t, e0, gains, p, period=fc.PERIOD, integral_init=X[0, 19:22])
            which = int(np.argmin([ideal[c].min() for c in fp.SINGULARITY_CONDITIONS]))
            k = int(np.argmin(ideal[fp.SINGULARITY_CONDITIONS[which]]))
            run_metrics["ideal_min_margin"] = [
                float(ideal[fp.SINGULARITY_CONDITIONS[which]][k]),
                fp.SINGULARITY_CONDITIONS[which],
                float(t[k]),
            ]
            metrics["runs"].append(run_metrics)
            _plot(results, variant, cond, w, t, err, T / r, defl)
    results.write_text("comparison.md", comparison_table(metrics["runs"], published))
    arrays = {k: np.concatenate(v) for k, v in saved.items()}
    arrays["halted_at"] = arrays["halted_at"].astype(np.int64)
    X = arrays["X"]
    results.write_npz(
        "trajectory.npz",
        t=t,
        q=X[..., :8],
        qd=X[..., 8:16],
        u=X[..., 16:19],
        **arrays,
        variant=np.asarray([r["variant"] for r in metrics["runs"]]),
        condition=np.asarray([r["condition"] for r in metrics["runs"]]),
        omega_o=np.asarray([r["omega_o"] for r in metrics["runs"]], float),
    )
    results.write_json("metrics.json", metrics)
    return metrics


def initial_error(xd0, X0, p):
    """e, ė, ë, e⃛ (4, 3) at t = 0 for a plant at rest in static equilibrium (ẋ = ẍ = x⃛ = 0)."""
    from dynamo.systems import flexpar as fp
    import jax.numpy as jnp

    x0 = np.asarray(fp.task_coordinates(jnp.asarray(X0[:5]), p))
    return np.asarray(xd0[:4]) - np.concatenate([x0[None], np.zeros((3, 3))])


def _signed_peak(a):
    idx = np.argmax(np.abs(a), axis=0)
    return [float(a[i, j]) for j, i in enumerate(idx)]


def comparison_table(runs, published) -> str:
    """Markdown table: ours vs Table 5.5 and eqs 5.169–5.174, per variant."""
    lines = [
        "# flexpar CT simulations vs Korkmaz (2006) Table 5.5",
        "",
        "Peak motor torques T^a (N m), peak deflections (deg), steady-state errors (m, m, deg).",
        "",
    ]
    lines.append("| variant | omega_o | CT | quantity | ours | thesis |")
    lines.append("|---|---|---|---|---|---|")
    fmt = lambda v: "-" if v is None else ", ".join(f"{x:.4g}" for x in v)  # noqa: E731
    for run in runs:
        # CT-3p is our CT-3 with a preloaded integrator: compared with the thesis's CT-3 row
        ref = published.TABLE_5_5.get((run["omega_o"], run["condition"].rstrip("p")))
        for key, label in (
            ("peak_torque_motor", "peak T^a"),
            ("peak_deflection_deg", "peak deflection"),
            ("steady_state_error", "steady-state error"),
        ):
            theirs = None if ref is None else ref[key if key != "steady_state_error" else "ss_error"]
            lines.append(
                f"| {run['variant']} | {run['omega_o']:g} | {run['condition']} | {label} | "
                f"{fmt(run[key])} | {fmt(theirs)} |"
            )
    lines += [
        "",
        "Run status: where a rollout stopped, and the smallest singularity margin along the *ideal*",
        "response x_d - e_lin (e_lin: eq 3.39 for the run's gains from the initial error; model-free).",
        "",
        "| variant | omega_o | CT | stopped | ideal response: min margin (condition, t) |",
        "|---|---|---|---|---|",
    ]
    for run in runs:
        dt_note = "no" if run["halted_at_step"] < 0 else f"step {run['halted_at_step']} ({run['halted_reason']})"
        m, cond, t_min = run["ideal_min_margin"]
        lines.append(
            f"| {run['variant']} | {run['omega_o']:g} | {run['condition']} | {dt_note} | "
            f"{m:.3g} ({cond}, {t_min:.3f} s) |"
        )
    lines += [
        "",
        "| variant | initial torques T0 (N m) | eqs 5.169-5.171 | initial phi (rad) | eqs 5.172-5.174 |",
        "|---|---|---|---|---|",
    ]
    seen = set()
    for run in runs:
        if run["variant"] in seen:
            continue
        seen.add(run["variant"])
        lines.append(
            f"| {run['variant']} | {fmt(run['initial_torques'])} | {fmt(published.INITIAL_TORQUES)} | "
            f"{fmt(run['initial_phi'])} | {fmt(published.INITIAL_PHI_RAD)} |"
        )
    return "\n".join(lines) + "\n"


def _plot(results, variant, cond, w, t, err, torque_motor, defl):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    labels = ("x1 [m]", "x2 [m]", "x3 [rad]")
    for j in range(3):
        axes[0].plot(t, err[:, j], label=labels[j])
        axes[1].plot(t, torque_motor[:, j], label=f"T{j + 1}^a")
        axes[2].plot(t, defl[:, j], label=f"theta{j + 1} - phi{j + 1}")
    axes[0].set_ylabel("task error x_d - x")
    axes[1].set_ylabel("motor torque [N m]")
    axes[2].set_ylabel("deflection [deg]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.legend(fontsize=7)
    axes[0].set_title(f"flexpar {variant}: {cond}, omega_o = {w:g} rad/s")
    fig.tight_layout()
    results.savefig(f"{variant}_{cond}_w{w:g}.png", fig)
