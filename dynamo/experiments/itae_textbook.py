"""Experiment ``itae_textbook``: ITAE standard forms re-derived by gradient descent.

Config (TOML)::

    experiment = "itae_textbook"
    orders = [4, 5]              # Table 3.1: 4 = without, 5 = with integral action
    [tuning]
    start = "binomial"           # (s + 1)^n, an arbitrary stable start ("table": Table 3.1)
    steps = 600                  # Adam updates
    learning_rate = 0.05         # cosine-decayed to final_fraction × learning_rate
    final_fraction = 0.01
    horizon = 50.0               # s (ω_o = 1)
    dt = 0.01                    # s, grid of the tuned criterion
    smooth = 0.0                 # ε of the |e| surrogate (0: the exact trapezoid ITAE)
    [report]
    dt = 1e-3                    # s, fine grid of the reported ITAE (same horizon)
    [thesis]                     # eq 3.39 from the initial error of the CT simulations
    enabled = true
    omega_o = [30.0, 50.0]       # rad/s
    horizon = 1.2                # s
    dt = 1e-4
    report_dt = 1e-5
    steps = 400
    weights = [1.0, 1.0, 1.0]    # per m, m, rad: the l1 sum of the three task errors

Textbook problem: unit-step response of ω_oⁿ/(sⁿ + C1 sⁿ⁻¹ + … + Cn), ω_o = 1, Cn fixed to
Table 3.1's value (1); the other coefficients tuned through the complete Hurwitz
parametrization of :mod:`dynamo._tune` (stable at every iterate). The error e = 1 − y
solves the homogeneous equation from e(0) = 1 (exact samples, matrix exponential in a
scan); ITAE by the trapezoid rule on [0, horizon].

Thesis problem: e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e (+ C5 ∫e) = 0 (eq 3.39) per task coordinate
from the CT runs' initial error (e(0) = x_d(0) − x(0), ė = ë = 0, e⃛(0) = x⃛_d(0)), with the
jump of the desired jerk at t = T (as in ``flexpar_control.linear_error_solution``); one
gain set shared by the three coordinates (as Table 3.1), the last coefficient fixed to
ω_oⁿ; the ω_o values are tuned in one vmapped run.

Writes ``metrics.json`` (``orders``: order, coefficients_table, coefficients_tuned,
itae_table, itae_tuned, …; ``thesis_error_dynamics``: per order and ω_o), ``convergence.png``,
``step_responses.png`` and ``thesis_errors.png``.
"""

from __future__ import annotations

import math

import numpy as np

from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("itae_textbook",)),
    "name": Field(str, "", "free-form run name"),
    "orders": Field(list, [4, 5], "closed-loop orders: 4 (no integral) and/or 5 (integral)"),
    "tuning": {
        "start": Field(str, "binomial", "initial polynomial: (s+1)^n or Table 3.1", choices=("binomial", "table")),
        "steps": Field(int, 600, "Adam updates", positive=True),
        "learning_rate": Field(float, 0.05, "initial Adam step", positive=True),
        "final_fraction": Field(float, 0.01, "cosine decay to this fraction", positive=True),
        "horizon": Field(float, 50.0, "criterion horizon, s (omega_o = 1)", positive=True),
        "dt": Field(float, 0.01, "grid of the tuned criterion, s", positive=True),
        "smooth": Field(float, 0.0, "epsilon of the |e| surrogate (0 = exact)"),
    },
    "report": {"dt": Field(float, 1e-3, "fine grid of the reported ITAE, s", positive=True)},
    "thesis": {
        "enabled": Field(bool, True, "also tune eq 3.39 from the thesis's initial error"),
        "omega_o": Field(list, [30.0, 50.0], "bandwidths, rad/s"),
        "horizon": Field(float, 1.2, "s", positive=True),
        "dt": Field(float, 1e-4, "grid of the tuned criterion, s", positive=True),
        "report_dt": Field(float, 1e-5, "fine grid of the reported ITAE, s", positive=True),
        "steps": Field(int, 400, "Adam updates", positive=True),
        "learning_rate": Field(float, 0.05, "initial Adam step", positive=True),
        "weights": Field(list, [1.0, 1.0, 1.0], "l1 weights of x1 (1/m), x2 (1/m), x3 (1/rad)"),
    },
}


def _table(order):
    from dynamo import flexpar_control as fc  # Table 3.1 is transcribed there

    return np.array(fc.ITAE_WITHOUT_INTEGRAL if order == 4 else fc.ITAE_WITH_INTEGRAL, float)


def _grid_steps(horizon, dt, path, key):
    steps = int(round(horizon / dt))
    if abs(steps * dt - horizon) > 1e-9 * horizon or steps < 2:
        raise ConfigError(
            f"{path}: '{key}' must divide the horizon into at least 2 steps (horizon / dt = {horizon / dt:g})"
        )
    return steps


def prepare(raw: dict, path: str) -> dict:
    """Validate everything before any work starts."""
    cfg = validate(raw, SCHEMA, path)
    orders = cfg["orders"]
    if not orders or any(o not in (4, 5) or isinstance(o, bool) for o in orders) or len(set(orders)) != len(orders):
        raise ConfigError(f"{path}: 'orders' must list distinct orders among 4 and 5 (Table 3.1), got {orders!r}")
    tu, th = cfg["tuning"], cfg["thesis"]
    if not 0 < tu["final_fraction"] <= 1:
        raise ConfigError(f"{path}: 'tuning.final_fraction' must be in (0, 1], got {tu['final_fraction']!r}")
    if tu["smooth"] < 0:
        raise ConfigError(f"{path}: 'tuning.smooth' must be >= 0, got {tu['smooth']!r}")
    _grid_steps(tu["horizon"], tu["dt"], path, "tuning.dt")
    _grid_steps(tu["horizon"], cfg["report"]["dt"], path, "report.dt")
    if th["enabled"]:
        w = th["omega_o"]
        if not w or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in w):
            raise ConfigError(f"{path}: 'thesis.omega_o' must list positive numbers, got {w!r}")
        ws = th["weights"]
        if len(ws) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in ws):
            raise ConfigError(f"{path}: 'thesis.weights' must list 3 positive numbers, got {ws!r}")
        _grid_steps(th["horizon"], th["dt"], path, "thesis.dt")
        _grid_steps(th["horizon"], th["report_dt"], path, "thesis.report_dt")
        from dynamo import flexpar_control as fc

        for key in ("dt", "report_dt"):
            k = fc.PERIOD / th[key]
            if abs(k - round(k)) > 1e-6:
                raise ConfigError(f"{path}: 'thesis.{key}' must divide the deployment period T = {fc.PERIOD} s")
    return {"config": cfg}


def _start(order, how):
    if how == "table":
        return _table(order)
    return np.array([math.comb(order, k) for k in range(1, order + 1)], float)


def run(prepared: dict, results, progress: bool = True) -> dict:
    import jax
    import jax.numpy as jnp
    import optax

    from dynamo import _tune as T

    cfg = prepared["config"]
    tu = cfg["tuning"]
    metrics = {
        "definitions": {
            "problem": "unit-step response of omega_o^n/(s^n + C1 s^(n-1) + ... + Cn), omega_o = 1; e = 1 - y",
            "itae": f"int_0^H t|e(t)| dt, H = {tu['horizon']:g} s, trapezoid on a {cfg['report']['dt']:g} s grid of "
            "exact samples (matrix exponential); the same for table and tuned coefficients",
            "constraint": "Cn fixed to Table 3.1's value (bandwidth omega_o = 1); C1..C(n-1) free through a "
            "complete Hurwitz parametrization (stable at every iterate)",
            "tuning": f"Adam, {tu['steps']} steps, cosine-decayed learning rate {tu['learning_rate']:g}, reverse-mode "
            f"gradients through lax.scan, criterion on a {tu['dt']:g} s grid, surrogate eps = {tu['smooth']:g}",
            "table_source": "Korkmaz (2006) Table 3.1 (= the classical Graham-Lathrop ITAE standard forms; "
            "its poles, eqs 3.41-3.45, are the roots of these polynomials to 4 digits)",
        },
        "orders": [],
    }
    histories, responses = {}, {}
    steps_g = int(round(tu["horizon"] / tu["dt"]))
    steps_r = int(round(tu["horizon"] / cfg["report"]["dt"]))

    def report_itae(c):
        return float(
            T.itae(
                cfg["report"]["dt"] * jnp.arange(steps_r + 1),
                T.step_error(jnp.asarray(c), cfg["report"]["dt"], steps_r),
            )
        )

    for order in cfg["orders"]:
        table = _table(order)
        last = float(table[-1])

        def loss(theta, _, order=order, last=last):
            c = T.hurwitz_coefficients(theta, order, last)
            e = T.step_error(c, tu["dt"], steps_g)
            return T.itae(tu["dt"] * jnp.arange(steps_g + 1), e, smooth=tu["smooth"])

        start = _start(order, tu["start"])
        start = start * np.concatenate([np.ones(order - 1), [last / start[-1]]])  # pin Cn (binomial: already 1)
        theta0 = jnp.asarray(T.hurwitz_parameters(start))
        sched = optax.cosine_decay_schedule(tu["learning_rate"], tu["steps"], tu["final_fraction"])
        res = T.tune(loss, theta0, steps=tu["steps"], optimizer=optax.adam(sched))
        c_tuned = np.asarray(T.hurwitz_coefficients(res.params, order, last))
        theta_table = jnp.asarray(T.hurwitz_parameters(table))
        g_table = jax.grad(loss)(theta_table, None)
        entry = {
            "order": order,
            "integral_action": order == 5,
            "coefficients_table": table.tolist(),
            "coefficients_tuned": c_tuned.tolist(),
            "coefficients_start": start.tolist(),
            "itae_table": report_itae(table),
            "itae_tuned": report_itae(c_tuned),
            "itae_start": report_itae(start),
            "poles_tuned": _roots(c_tuned),
            "poles_table": _roots(table),
            "hurwitz_tuned": T.is_hurwitz(c_tuned),
            "gradient_norm_at_table": float(jnp.linalg.norm(g_table)),
            "gradient_norm_at_tuned": float(jnp.linalg.norm(jax.grad(loss)(res.params, None))),
            "best_step": int(res.best_step),
        }
        entry["improvement_percent"] = 100.0 * (1 - entry["itae_tuned"] / entry["itae_table"])
        metrics["orders"].append(entry)
        histories[order] = np.asarray(res.loss)
        tr = np.arange(steps_r + 1) * cfg["report"]["dt"]
        responses[order] = (
            tr,
            1 - np.asarray(T.step_error(jnp.asarray(table), cfg["report"]["dt"], steps_r)),
            1 - np.asarray(T.step_error(jnp.asarray(c_tuned), cfg["report"]["dt"], steps_r)),
        )
    _plot_convergence(results, histories, {e["order"]: e["itae_table"] for e in metrics["orders"]})
    _plot_steps(results, responses)
    if cfg["thesis"]["enabled"]:
        metrics["thesis_error_dynamics"], metrics["definitions"]["thesis_error_dynamics"] = _thesis(cfg, results)
    results.write_json("metrics.json", metrics)
    return metrics


def _roots(c):
    r = np.roots(np.concatenate([[1.0], np.asarray(c)]))
    r = r[np.lexsort((r.imag, r.real))]
    return [[float(z.real), float(z.imag)] for z in r]


def thesis_initial_state():
    """Eq 3.39's initial state per task coordinate: e, ė, ë, e⃛ (4, 3) and the jerk jump (3,) at T."""
    import jax.numpy as jnp

    from dynamo.experiments.flexpar import initial_error
    from dynamo.systems import flexpar as fp
    from dynamo import flexpar_control as fc

    plant = fp.make_system("correct", fast=True)
    p = plant.check_params(None)
    X0 = fc.initial_state(plant, p)
    e0 = initial_error(np.asarray(fc.desired_trajectory(0.0)), np.asarray(X0), p)
    jump = -np.asarray(fc.desired_trajectory(jnp.asarray(fc.PERIOD)))[3]  # x⃛_d(T⁻) → 0
    return e0, jump


def thesis_problem(order, e0, jump, dt, steps, period):
    """(x0 (n, 3), kicks (steps, n, 3), output index) of eq 3.39 for ``order`` 4 or 5."""
    n = order
    x0 = np.zeros((n, 3))
    off = 1 if order == 5 else 0  # order 5: state (∫e, e, ė, ë, e⃛)
    x0[off : off + 4] = e0
    kicks = np.zeros((steps, n, 3))
    k = int(round(period / dt))
    if 0 < k <= steps:
        kicks[k - 1, n - 1] = jump
    return x0, kicks, off


def _thesis(cfg, results):
    import jax
    import jax.numpy as jnp
    import optax

    from dynamo import _tune as T
    from dynamo import flexpar_control as fc

    th = cfg["thesis"]
    e0, jump = thesis_initial_state()
    omegas = jnp.asarray(th["omega_o"], float)
    w = jnp.asarray(th["weights"], float)
    steps_g = int(round(th["horizon"] / th["dt"]))
    steps_r = int(round(th["horizon"] / th["report_dt"]))
    out, curves = [], {}
    for order in cfg["orders"]:
        table = _table(order)
        x0, kicks, off = thesis_problem(order, e0, jump, th["dt"], steps_g, fc.PERIOD)
        x0r, kicksr, _ = thesis_problem(order, e0, jump, th["report_dt"], steps_r, fc.PERIOD)

        def loss(theta, omega, order=order, x0=x0, kicks=kicks, off=off):
            c = T.hurwitz_coefficients(theta, order, 1.0, omega)
            return T.linear_criterion(c, x0, th["dt"], steps_g, kicks=kicks, output=off, weights=w)

        def report(C, x0r=x0r, kicksr=kicksr, off=off):
            xs = T.linear_response(jnp.asarray(C), x0r, th["report_dt"], steps_r, kicksr)
            t = th["report_dt"] * jnp.arange(steps_r + 1)
            e = xs[:, off]
            per = [float(T.itae(t, e[:, i])) for i in range(3)]
            return float(T.itae(t, e, weights=w)), per, np.asarray(e)

        theta_table = jnp.asarray(T.hurwitz_parameters(table))
        theta0 = jnp.broadcast_to(theta_table, (omegas.shape[0],) + theta_table.shape)
        sched = optax.cosine_decay_schedule(th["learning_rate"], th["steps"], 0.01)
        res = T.tune(loss, theta0, steps=th["steps"], optimizer=optax.adam(sched), data=omegas, batch="independent")
        for b, om in enumerate(np.asarray(omegas)):
            c_t = np.asarray(T.hurwitz_coefficients(res.params[b], order, 1.0))
            C_tab, C_tun = table * om ** np.arange(1, order + 1), c_t * om ** np.arange(1, order + 1)
            J_tab, per_tab, e_tab = report(C_tab)
            J_tun, per_tun, e_tun = report(C_tun)
            g = jax.grad(loss)(theta_table, om)
            out.append(
                {
                    "order": order,
                    "omega_o": float(om),
                    "integral_action": order == 5,
                    "coefficients_table": table.tolist(),
                    "coefficients_tuned": c_t.tolist(),
                    "gains_table": C_tab.tolist(),
                    "gains_tuned": C_tun.tolist(),
                    "itae_table": J_tab,
                    "itae_tuned": J_tun,
                    "itae_per_coordinate_table": per_tab,
                    "itae_per_coordinate_tuned": per_tun,
                    "improvement_percent": 100.0 * (1 - J_tun / J_tab),
                    "gradient_norm_at_table": float(jnp.linalg.norm(g)),
                    "table_is_optimal": bool(J_tun >= J_tab * (1 - 1e-3)),
                    "hurwitz_tuned": T.is_hurwitz(c_t),
                }
            )
            curves[(order, float(om))] = (
                np.arange(steps_r + 1) * th["report_dt"],
                e_tab,
                e_tun,
                np.asarray(res.loss[b]),
            )
    _plot_thesis(results, curves)
    definition = (
        f"eq 3.39 per task coordinate from the CT runs' initial error e(0) = x_d(0) - x(0) "
        f"({', '.join(f'{v:.4g}' for v in e0[0])} m, m, rad), de/dt = d2e/dt2 = 0, d3e/dt3 = d3x_d/dt3(0), "
        f"the desired-jerk jump at T = {fc.PERIOD} s; ITAE = int_0^{th['horizon']:g} t (sum_i w_i |e_i|) dt "
        f"with w = {list(th['weights'])} (1/m, 1/m, 1/rad) on a {th['report_dt']:g} s grid; one gain set "
        f"shared by the 3 coordinates; last coefficient fixed to omega_o^n; Adam {th['steps']} steps from "
        "Table 3.1, the omega_o values tuned in one vmapped run; table_is_optimal = tuning gained < 0.1 %"
    )
    return out, definition


def _plt():
    from dynamo.experiments._results import pyplot

    return pyplot()


def _plot_convergence(results, histories, table_values):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for order, h in histories.items():
        (line,) = ax.semilogy(h, label=f"order {order}: tuned (grid criterion)")
        ax.axhline(table_values[order], ls="--", color=line.get_color(), label=f"order {order}: Table 3.1")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("ITAE")
    ax.set_title("ITAE of the unit-step response during tuning (omega_o = 1)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    results.savefig("convergence.png", fig)


def _plot_steps(results, responses):
    plt = _plt()
    fig, axes = plt.subplots(1, len(responses), figsize=(5.5 * len(responses), 3.8), squeeze=False)
    for ax, (order, (t, y_tab, y_tun)) in zip(axes[0], responses.items()):
        ax.plot(t, y_tab, label="Table 3.1")
        ax.plot(t, y_tun, "--", label="tuned")
        ax.set_xlim(0, min(t[-1], 20.0))
        ax.set_title(f"unit-step response, order {order}")
        ax.set_xlabel("t [s] (omega_o = 1)")
        ax.legend()
    fig.tight_layout()
    results.savefig("step_responses.png", fig)


def _plot_thesis(results, curves):
    plt = _plt()
    keys = list(curves)
    fig, axes = plt.subplots(len(keys), 2, figsize=(11, 2.8 * len(keys)), squeeze=False)
    for row, key in zip(axes, keys):
        t, e_tab, e_tun, hist = curves[key]
        for i, lab in enumerate(("x1 [m]", "x2 [m]", "x3 [rad]")):
            (ln,) = row[0].plot(t, e_tab[:, i], label=f"{lab} table")
            row[0].plot(t, e_tun[:, i], "--", color=ln.get_color(), label=f"{lab} tuned")
        row[0].set_title(f"eq 3.39 errors, order {key[0]}, omega_o = {key[1]:g} rad/s", fontsize=9)
        row[0].legend(fontsize=6, ncol=2)
        row[1].semilogy(hist)
        row[1].set_title("ITAE during tuning (from Table 3.1)", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("Adam step")
    fig.tight_layout()
    results.savefig("thesis_errors.png", fig)
