"""Experiment ``tune_flexpar``: ITAE-tuned vs Table 3.1 gains on the nonlinear flexpar closed loop.

Config (TOML)::

    experiment = "tune_flexpar"
    variant = "correct"                 # plant and controller model (see errata FP-1, FP-2)
    omega_o = [30.0]                    # rad/s
    conditions = ["CT-1", "CT-2", "CT-3"]
    [simulation]                        # the rollouts differentiated during tuning
    dt = 1.2e-3                         # s (ETDRK4; the stiff torque lag is exact in e^{hL})
    t_stop = 1.2
    save_every = 2
    baumgarte = 50.0
    singularity_threshold = 0.02
    model_error = 0.10                  # CT-2, CT-3 (section 5.4)
    [evaluation]                        # before/after figures at the published step
    dt = 1.5e-4
    save_every = 10
    [tuning]
    steps = 8                           # Adam updates, from Table 3.1
    learning_rate = 0.02                # cosine-decayed to final_fraction × learning_rate
    final_fraction = 0.1
    weights = [1.0, 1.0, 1.0]           # l1 weights of x1 (1/m), x2 (1/m), x3 (1/rad)
    grad = "forward"                    # forward mode: 4-5 JVPs, no stored residuals

Gains: ``C = hurwitz_coefficients(θ, n, 1, ω_o)`` (n = 4 for CT-1/2, 5 with the integral
of CT-3): the linear error dynamics of eq 3.39 stay Hurwitz at every iterate and the last
coefficient stays ω_oⁿ (the bandwidth constraint of Table 3.1). The loss is the ITAE of the
task error x_d − x of the real closed loop (nonlinear constrained plant, the controller's
model off by ``model_error`` in CT-2/3) on [0, t_stop], l1-weighted over the 3 coordinates,
differentiated through the ETDRK4 ``lax.scan`` rollout. All points of one order (CT-1 and
CT-2 at every ω_o; CT-3 at every ω_o) are tuned in one vmapped run.

Writes ``metrics.json`` (per point: gains before/after, ITAE, peak motor torque and
steady-state error before/after at the published step), ``convergence.png``,
``errors_<CT>_w<ω>.png`` (task errors before/after) and the before/after rollouts at the
published step as ``trajectory.npz`` (P points (ω_o, condition) in the order of
``metrics["runs"]``, T saved samples; the closed-loop state X (22,) is θ (5), φ (3), θ̇ (5),
φ̇ (3), T (3), ∫e (3)):

    t               (T,)            s
    q, qd           (2, P, T, 8)    [gains, point]: gains (Table 3.1, tuned); θ1..θ5, φ1..φ3
    u               (2, P, T, 3)    the actuator torques T (X[..., 16:19])
    X               (2, P, T, 22)   the whole closed-loop state
    error           (2, P, T, 3)    task error x_d − x (m, m, rad)
    halted_at       (2, P)          first step past the singularity threshold (−1: none)
    gains           (2,)            "table", "tuned"
    omega_o         (P,)            rad/s
    condition       (P,)            "CT-1", …
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, validate

CONDITIONS = {"CT-1": (False, False), "CT-2": (False, True), "CT-3": (True, True)}  # (integral, model error)

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("tune_flexpar",)),
    "name": Field(str, "", "free-form run name"),
    "variant": Field(str, "correct", "plant/controller model", choices=("correct", "thesis")),
    "omega_o": Field(list, [30.0], "ITAE bandwidths, rad/s"),
    "conditions": Field(list, ["CT-1", "CT-2", "CT-3"], "CT-1, CT-2, CT-3"),
    "simulation": {
        "dt": Field(float, 1.2e-3, "ETDRK4 step of the tuned rollouts, s", positive=True),
        "t_stop": Field(float, 1.2, "simulated time, s", positive=True),
        "save_every": Field(int, 2, "criterion samples every k steps", positive=True),
        "baumgarte": Field(float, 50.0, "constraint stabilisation frequency, rad/s"),
        "singularity_threshold": Field(float, 0.02, "stop below this singularity margin", positive=True),
        "model_error": Field(float, 0.10, "relative model error of CT-2, CT-3"),
    },
    "evaluation": {
        "dt": Field(float, 1.5e-4, "step of the before/after rollouts, s", positive=True),
        "save_every": Field(int, 10, "keep every k-th state", positive=True),
    },
    "tuning": {
        "steps": Field(int, 15, "Adam updates", positive=True),
        "learning_rate": Field(float, 0.02, "initial Adam step", positive=True),
        "final_fraction": Field(float, 0.1, "cosine decay of the step to this fraction", positive=True),
        "weights": Field(list, [1.0, 1.0, 1.0], "l1 weights of x1 (1/m), x2 (1/m), x3 (1/rad)"),
        "grad": Field(str, "forward", "gradient mode", choices=("forward", "reverse")),
    },
}


def _steps(t_stop, dt, save_every, path, key):
    steps = int(round(t_stop / dt))
    if abs(steps * dt - t_stop) > 1e-9 * t_stop or steps % save_every:
        raise ConfigError(
            f"{path}: '{key}' must divide t_stop into a whole number of steps, "
            f"a multiple of save_every (t_stop / dt = {t_stop / dt:g})"
        )
    return steps


def prepare(raw: dict, path: str) -> dict:
    """Validate everything before any work starts."""
    cfg = validate(raw, SCHEMA, path)
    w = cfg["omega_o"]
    if not w or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in w):
        raise ConfigError(f"{path}: 'omega_o' must list positive numbers, got {w!r}")
    if not cfg["conditions"] or any(c not in CONDITIONS for c in cfg["conditions"]):
        raise ConfigError(f"{path}: 'conditions' entries must be among {list(CONDITIONS)}, got {cfg['conditions']!r}")
    ws = cfg["tuning"]["weights"]
    if len(ws) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in ws):
        raise ConfigError(f"{path}: 'tuning.weights' must list 3 positive numbers, got {ws!r}")
    if not 0 < cfg["tuning"]["final_fraction"] <= 1:
        raise ConfigError(f"{path}: 'tuning.final_fraction' must be in (0, 1], got {cfg['tuning']['final_fraction']!r}")
    sim, ev = cfg["simulation"], cfg["evaluation"]
    _steps(sim["t_stop"], sim["dt"], sim["save_every"], path, "simulation.dt")
    _steps(sim["t_stop"], ev["dt"], ev["save_every"], path, "evaluation.dt")
    points = [(float(om), c) for om, c in itertools.product(w, cfg["conditions"])]
    return {"config": cfg, "points": points}


def ct_error_rollouts(variant, gains, model_error, *, dt, t_stop, save_every, baumgarte, threshold, params=None):
    """Closed-loop CT rollouts for explicit gains ``(B, 5)`` and model errors ``(B,)``, one vmapped batch.

    Returns ``(t (T,), error (B, T, 3), X (B, T, 22), halted_at (B,))``. Differentiable in
    ``gains`` (the rollout is ``flexpar_control``'s ETDRK4 scan).
    """
    import jax
    import jax.numpy as jnp

    from dynamo import flexpar_control as fc

    plant, p, X0 = _plant(variant, tuple(sorted((params or {}).items())))
    steps = int(round(t_stop / dt))
    p_models = jax.vmap(lambda e: fc.model_params(p, e))(jnp.asarray(model_error, float))
    fn = jax.vmap(
        lambda g, pm: fc.closed_loop_rollout(
            plant, plant, steps, save_every, X0, g, p, pm, dt, baumgarte, fc.PERIOD, threshold
        )
    )
    Xs, errs, _, _, halted, _ = fn(gains, p_models)
    t = dt * save_every * jnp.arange(Xs.shape[1])
    return t, errs, Xs, halted


@functools.lru_cache(maxsize=4)
def _plant(variant, params):
    """(plant, its parameters, the CT initial state X0 (22,)), computed once per variant."""
    from dynamo.systems import flexpar as fp
    from dynamo import flexpar_control as fc

    plant = fp.make_system(variant, fast=True)
    p = plant.check_params(dict(params) or None)
    return plant, p, fc.initial_state(plant, p)


def gains_of(theta, omega, integral):
    """(5,) gains C1..C5 of the Hurwitz parameters (C5 = 0 without integral action)."""
    import jax.numpy as jnp

    from dynamo._tune import hurwitz_coefficients

    n = 5 if integral else 4
    c = hurwitz_coefficients(theta, n, 1.0, omega)
    return c if integral else jnp.concatenate([c, jnp.zeros((1,), c.dtype)])


def run(prepared: dict, results, progress: bool = True) -> dict:
    import time

    import jax.numpy as jnp
    import optax

    from dynamo import _tune as T
    from dynamo.systems import flexpar as fp
    from dynamo import flexpar_control as fc

    cfg, points = prepared["config"], prepared["points"]
    sim, ev, tu = cfg["simulation"], cfg["evaluation"], cfg["tuning"]
    w = jnp.asarray(tu["weights"], float)
    roll = dict(baumgarte=sim["baumgarte"], threshold=sim["singularity_threshold"], t_stop=sim["t_stop"])
    metrics = {
        "definitions": {
            "itae": "int_0^t_stop t * sum_i w_i |x_d,i - x_i| dt, w = " + f"{list(tu['weights'])} (1/m, 1/m, 1/rad), "
            "trapezoid over the saved samples",
            "constraint": "gains C = hurwitz(theta) * omega_o^k: eq 3.39 Hurwitz at every iterate, last coefficient "
            "fixed to omega_o^n (n = 4 CT-1/2, n = 5 CT-3), as Table 3.1",
            "tuning": f"Adam {tu['steps']} steps, lr {tu['learning_rate']:g} cosine-decayed to x{tu['final_fraction']:g}, "
            f"{tu['grad']}-mode gradients through the "
            f"ETDRK4 lax.scan rollout at dt = {sim['dt']:g} s, from Table 3.1",
            "evaluation": f"before/after rollouts at dt = {ev['dt']:g} s (published step); peak_torque_motor = signed max "
            "|T_i/r_i| (N m); steady_state_error = x_d - x at t_stop (m, m, deg)",
        },
        "runs": [],
    }
    plant, p, _ = _plant(cfg["variant"], ())  # concrete, before any trace uses the cache
    r = np.array([p["r1"], p["r2"], p["r3"]])
    histories = {}
    tuned_gains, table_gains = {}, {}
    timings = {}
    for integral in (False, True):
        group = [(om, c) for om, c in points if CONDITIONS[c][0] == integral]
        if not group:
            continue
        n = 5 if integral else 4
        omegas = jnp.asarray([om for om, _ in group])
        errs_model = jnp.asarray([sim["model_error"] if CONDITIONS[c][1] else 0.0 for _, c in group])
        table = np.asarray(fc.ITAE_WITH_INTEGRAL if integral else fc.ITAE_WITHOUT_INTEGRAL)
        theta0 = jnp.broadcast_to(jnp.asarray(T.hurwitz_parameters(table)), (len(group), n - 1))

        def loss(theta, data, integral=integral):
            omega, me = data
            g = gains_of(theta, omega, integral)
            t, e, _, _ = ct_error_rollouts(
                cfg["variant"], g[None], me[None], dt=sim["dt"], save_every=sim["save_every"], **roll
            )
            return T.itae(t, e[0], weights=w)

        def cb(i, v, integral=integral):
            if progress:
                print(
                    f"  tune_flexpar {'CT-3' if integral else 'CT-1/2'}: step {i + 1}/{tu['steps']} "
                    f"ITAE {np.asarray(v).round(8).tolist()}",
                    flush=True,
                )

        t0 = time.time()
        sched = optax.cosine_decay_schedule(tu["learning_rate"], tu["steps"], tu["final_fraction"])
        res = T.tune(
            loss,
            theta0,
            steps=tu["steps"],
            optimizer=optax.adam(sched),
            grad=tu["grad"],
            data=(omegas, errs_model),
            batch="independent",
            callback=cb,
        )
        timings["tuning_s_" + ("integral" if integral else "no_integral")] = time.time() - t0
        for b, (om, c) in enumerate(group):
            tuned_gains[(om, c)] = np.asarray(gains_of(res.params[b], om, integral))
            table_gains[(om, c)] = np.asarray(fc.itae_gains(om, integral))
            histories[(om, c)] = np.asarray(res.loss[b])
    # before/after at the published step, one vmapped batch of 2 × points
    t0 = time.time()
    G = jnp.asarray([table_gains[pt] for pt in points] + [tuned_gains[pt] for pt in points])
    ME = jnp.asarray([sim["model_error"] if CONDITIONS[c][1] else 0.0 for _, c in points] * 2)
    t, E, X, halted = ct_error_rollouts(cfg["variant"], G, ME, dt=ev["dt"], save_every=ev["save_every"], **roll)
    timings["evaluation_s"] = time.time() - t0
    t, E, X, halted = (np.asarray(a) for a in (t, E, X, halted))
    n_pts = len(points)
    for b, (om, c) in enumerate(points):
        entry = {
            "omega_o": om,
            "condition": c,
            "variant": cfg["variant"],
            "gains_table": table_gains[(om, c)].tolist(),
            "gains_tuned": tuned_gains[(om, c)].tolist(),
            "coefficients_tuned": (
                tuned_gains[(om, c)][: 5 if CONDITIONS[c][0] else 4] / om ** np.arange(1, 6 if CONDITIONS[c][0] else 5)
            ).tolist(),
            "itae_tuning_grid_table": float(histories[(om, c)][0]),
            "itae_tuning_grid_tuned": float(np.min(histories[(om, c)])),
        }
        for tag, k in (("table", b), ("tuned", n_pts + b)):
            err = E[k]
            entry[f"itae_{tag}"] = float(T.itae(jnp.asarray(t), jnp.asarray(err), weights=w))
            entry[f"itae_per_coordinate_{tag}"] = [
                float(T.itae(jnp.asarray(t), jnp.asarray(err[:, i]))) for i in range(3)
            ]
            entry[f"peak_torque_motor_{tag}"] = _signed_peak(X[k][:, 16:19] / r)
            entry[f"steady_state_error_{tag}"] = [float(err[-1, 0]), float(err[-1, 1]), float(err[-1, 2] / fp.DEG)]
            entry[f"halted_at_step_{tag}"] = int(halted[k])
        entry["itae_improvement_percent"] = 100.0 * (1 - entry["itae_tuned"] / entry["itae_table"])
        entry["hurwitz_tuned"] = T.is_hurwitz(entry["coefficients_tuned"])
        metrics["runs"].append(entry)
        _plot_errors(results, c, om, t, E[b], E[n_pts + b], X[b][:, 16:19] / r, X[n_pts + b][:, 16:19] / r)
    metrics["timings"] = timings
    _plot_convergence(results, histories)
    X2 = X.reshape(2, n_pts, *X.shape[1:])
    results.write_npz(
        "trajectory.npz",
        t=t,
        q=X2[..., :8],
        qd=X2[..., 8:16],
        u=X2[..., 16:19],
        X=X2,
        error=E.reshape(2, n_pts, *E.shape[1:]),
        halted_at=halted.reshape(2, n_pts).astype(np.int64),
        gains=np.asarray(["table", "tuned"]),
        omega_o=np.asarray([om for om, _ in points], float),
        condition=np.asarray([c for _, c in points]),
    )
    results.write_json("metrics.json", metrics)
    return metrics


def _signed_peak(a):
    idx = np.argmax(np.abs(a), axis=0)
    return [float(a[i, j]) for j, i in enumerate(idx)]


def _plot_convergence(results, histories, title="flexpar: ITAE of the closed loop during tuning"):
    from dynamo.experiments._results import pyplot as _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for key, h in histories.items():
        ax.plot(h / h[0], marker=".", label=" ".join(str(k) for k in key))
    ax.set_xlabel("Adam step")
    ax.set_ylabel("ITAE / ITAE(Table 3.1)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    results.savefig("convergence.png", fig)


def _plot_errors(results, cond, om, t, e_tab, e_tun, T_tab, T_tun):
    from dynamo.experiments._results import pyplot as _plt

    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, lab in enumerate(("x1 [m]", "x2 [m]", "x3 [rad]")):
        (ln,) = axes[0].plot(t, e_tab[:, i], label=f"{lab} Table 3.1")
        axes[0].plot(t, e_tun[:, i], "--", color=ln.get_color(), label=f"{lab} tuned")
        (ln,) = axes[1].plot(t, T_tab[:, i], label=f"T{i + 1}^a Table 3.1")
        axes[1].plot(t, T_tun[:, i], "--", color=ln.get_color(), label=f"T{i + 1}^a tuned")
    axes[0].set_ylabel("task error x_d - x")
    axes[1].set_ylabel("motor torque [N m]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.legend(fontsize=6, ncol=2)
    axes[0].set_title(f"flexpar {cond}, omega_o = {om:g} rad/s: Table 3.1 vs ITAE-tuned gains")
    fig.tight_layout()
    results.savefig(f"errors_{cond}_w{om:g}.png", fig)
