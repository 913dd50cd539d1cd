"""Experiment ``tune_tracking``: computed-torque trajectory tracking, ITAE-tuned vs hand-picked gains.

Config (TOML)::

    experiment = "tune_tracking"
    system = "phantom"               # a registered rigid system (phantom, carm) or "module:attribute"
    seed = 0
    omega = 10.0                     # rad/s: Kp = ω² fixed for every joint (bandwidth constraint)
    hand_damping_ratio = 1.0         # hand-picked Kd = 2 ζ ω (critically damped)
    [trajectory]                     # q_d,j(t) = c_j + A_j sin(2π t / P + φ_j), φ_j = j π / n
    center = [0.0, 0.45, 0.45]       # rad (m for prismatic joints)
    amplitude = [0.3, 0.3, 0.3]
    period = 2.0                     # s
    initial_error = [0.05, 0.05, 0.05]   # q(0) = q_d(0) − initial_error, q̇(0) = q̇_d(0)
    [simulation]
    dt = 2e-3                        # RK4 step, s
    t_stop = 2.0
    [model]                          # the controller's model vs the plant
    error = 0.2                      # plant masses/inertias (keys m*, I*) scaled by 1 + U(−error, error)
    batch = 8                        # sampled plants
    robust = "mean"                  # or "max": the tuned objective over the batch
    [tuning]
    steps = 60
    learning_rate = 0.05

Controller (computed torque with the nominal model): ``u = M̂(q)(q̈_d + Kd ė + Kp e) + b̂(q, q̇)``,
e = q_d − q; with a perfect model ``ë + Kd ė + Kp e = 0`` per joint. Tuned: Kd per joint through
:func:`dynamo._tune.hurwitz_coefficients` (n = 2, last coefficient ω², so Kd > 0 and the
nominal error dynamics stay Hurwitz). Loss: ITAE of Σ_j |e_j| (rad or m) over [0, t_stop],
mean (or worst case) over the batch of sampled plants, reverse-mode gradients through
``dynamo.simulate``'s RK4 ``lax.scan``. Evaluated on the same batch and on a fresh one
(held out, ``seed + 1``).

Writes ``metrics.json`` (gains, ITAE, peak torque and final error before/after),
``convergence.png``, ``errors.png`` and the evaluation rollouts as ``trajectory.npz``
(B = ``model.batch`` plants, T = t_stop / dt + 1 samples, n joints):

    t             (T,)              s
    q, qd         (2, 2, B, T, n)   [plant set, gains, plant]: plant sets (tuning batch,
                                    held out) × gains (hand-picked, tuned)
    u             (2, 2, B, T, n)   the computed-torque input
    error         (2, 2, B, T, n)   q_d − q
    plant_sets    (2,)              "tuning_batch", "held_out"
    gains         (2,)              "hand", "tuned"
"""

from __future__ import annotations

import numpy as np

from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, resolve_system, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("tune_tracking",)),
    "name": Field(str, "", "free-form run name"),
    "system": Field(str, doc="registered system name or 'module:attribute'"),
    "seed": Field(int, 0, "PRNG seed of the sampled plants"),
    "omega": Field(float, 10.0, "closed-loop bandwidth, rad/s (Kp = omega^2)", positive=True),
    "hand_damping_ratio": Field(float, 1.0, "hand-picked Kd = 2 zeta omega", positive=True),
    "trajectory": {
        "center": Field(list, doc="c_j, rad or m"),
        "amplitude": Field(list, doc="A_j, rad or m"),
        "period": Field(float, 2.0, "P, s", positive=True),
        "initial_error": Field(list, [], "q_d(0) - q(0) per joint (empty: zeros)"),
    },
    "simulation": {
        "dt": Field(float, 2e-3, "RK4 step, s", positive=True),
        "t_stop": Field(float, 2.0, "s", positive=True),
    },
    "model": {
        "error": Field(float, 0.2, "relative spread of the plant's mass/inertia parameters"),
        "batch": Field(int, 8, "sampled plants", positive=True),
        "robust": Field(str, "mean", "objective over the batch", choices=("mean", "max")),
    },
    "tuning": {
        "steps": Field(int, 60, "Adam updates", positive=True),
        "learning_rate": Field(float, 0.05, "Adam step", positive=True),
    },
}


def _numbers(v, n, path, key, allow_empty=False):
    if allow_empty and not v:
        return [0.0] * n
    if len(v) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise ConfigError(f"{path}: '{key}' must list {n} numbers, got {v!r}")
    return [float(x) for x in v]


def prepare(raw: dict, path: str) -> dict:
    """Validate everything before any work starts."""
    cfg = validate(raw, SCHEMA, path)
    system = resolve_system(cfg["system"], path)
    if system.input_map is not None and system.n_inputs != system.n_dof:
        raise ConfigError(f"{path}: computed torque needs a fully actuated system; {system.name!r} is not")
    n = system.n_dof
    tr = cfg["trajectory"]
    for key in ("center", "amplitude"):
        tr[key] = _numbers(tr[key], n, path, f"trajectory.{key}")
    tr["initial_error"] = _numbers(tr["initial_error"], n, path, "trajectory.initial_error", allow_empty=True)
    if not 0 <= cfg["model"]["error"] < 1:
        raise ConfigError(f"{path}: 'model.error' must be in [0, 1), got {cfg['model']['error']!r}")
    sim = cfg["simulation"]
    steps = int(round(sim["t_stop"] / sim["dt"]))
    if steps < 2 or abs(steps * sim["dt"] - sim["t_stop"]) > 1e-9 * sim["t_stop"]:
        raise ConfigError(f"{path}: 'simulation.dt' must divide t_stop into at least 2 steps")
    return {"config": cfg, "system": system, "steps": steps}


def desired(t, center, amplitude, period):
    """q_d, q̇_d, q̈_d (n,) at t of c + A sin(2π t/P + φ), φ_j = j π / n."""
    import jax.numpy as jnp

    n = center.shape[0]
    w = 2 * jnp.pi / period
    ph = jnp.pi * jnp.arange(n) / n
    s, c = jnp.sin(w * t + ph), jnp.cos(w * t + ph)
    return center + amplitude * s, amplitude * w * c, -amplitude * w * w * s


def sample_plants(system, key, error, batch):
    """Plant parameter dicts with a leading axis (batch,): keys m*, I* scaled by 1 + U(−error, error)."""
    import jax
    import jax.numpy as jnp

    p = dict(system.params)
    keys = [k for k in p if k.startswith(("m", "I"))]
    u = jax.random.uniform(key, (batch, len(keys)), minval=-error, maxval=error)
    out = {k: jnp.full((batch,), float(v)) for k, v in p.items()}
    for i, k in enumerate(keys):
        out[k] = float(p[k]) * (1.0 + u[:, i])
    return out


def run(prepared: dict, results, progress: bool = True) -> dict:
    import time

    import jax
    import jax.numpy as jnp
    import optax

    from dynamo import _tune as T
    from dynamo._simulate import simulate

    cfg, system, steps = prepared["config"], prepared["system"], prepared["steps"]
    tr, sim, mo, tu = cfg["trajectory"], cfg["simulation"], cfg["model"], cfg["tuning"]
    n, omega = system.n_dof, cfg["omega"]
    center, amp = jnp.asarray(tr["center"]), jnp.asarray(tr["amplitude"])
    period = tr["period"]
    nominal = system.check_params(None)
    qd0_, qdd0_, _ = desired(0.0, center, amp, period)
    q0 = qd0_ - jnp.asarray(tr["initial_error"])
    v0 = qdd0_

    def policy(t, x, gains):
        Kp, Kd = gains
        q, qd = x[:n], x[n:]
        qdes, vdes, ades = desired(t, center, amp, period)
        a = ades + Kd * (vdes - qd) + Kp * (qdes - q)
        return system.mass_matrix(q, qd, nominal) @ a + system.bias(q, qd, nominal)

    def gains_of(theta):  # (n,) → Kp = ω², Kd = softplus(θ) ω per joint
        c = jax.vmap(lambda th: T.hurwitz_coefficients(th[None], 2, 1.0, omega))(theta)
        return c[:, 1], c[:, 0]

    def rollout(gains, plants):
        traj = simulate(
            system,
            q0,
            v0,
            dt=sim["dt"],
            steps=steps,
            params=plants,
            policy=policy,
            policy_params=gains,
            batch_params=True,
            check_finite=False,
        )
        qdes = jax.vmap(lambda t: desired(t, center, amp, period)[0])(traj.t)
        return traj.t, qdes[None] - traj.q, traj.u, traj.q, traj.qd

    reduce = jnp.mean if mo["robust"] == "mean" else jnp.max

    def itaes(gains, plants):
        t, e = rollout(gains, plants)[:2]
        return jax.vmap(lambda eb: T.itae(t, eb))(e)

    def loss(theta, plants):
        return reduce(itaes(gains_of(theta), plants))

    plants = sample_plants(system, jax.random.PRNGKey(cfg["seed"]), mo["error"], mo["batch"])
    held_out = sample_plants(system, jax.random.PRNGKey(cfg["seed"] + 1), mo["error"], mo["batch"])
    zeta = cfg["hand_damping_ratio"]
    theta_hand = jnp.full((n,), float(T.hurwitz_parameters([2 * zeta, 1.0])[0]))

    def cb(i, v):
        if progress and (i % 10 == 9 or i == 0):
            print(f"  tune_tracking {system.name}: step {i + 1}/{tu['steps']} ITAE {float(v):.6g}", flush=True)

    t0 = time.time()
    res = T.tune(
        loss, theta_hand, steps=tu["steps"], optimizer=optax.adam(tu["learning_rate"]), data=plants, callback=cb
    )
    tuning_s = time.time() - t0
    g_hand, g_tuned = gains_of(theta_hand), gains_of(res.params)
    metrics = {
        "definitions": {
            "controller": "u = M_nominal(q)(qdd_d + Kd e_dot + Kp e) + b_nominal(q, qd), e = q_d - q",
            "constraint": f"Kp = omega^2 = {omega**2:g} fixed per joint (bandwidth); Kd = softplus(theta) omega > 0 tuned",
            "hand_picked": f"Kd = 2 zeta omega, zeta = {zeta:g} (critically damped)",
            "itae": "int_0^t_stop t sum_j |e_j| dt (rad or m), trapezoid on the RK4 grid; mean/max over sampled plants",
            "plants": f"masses/inertias (keys m*, I*) x (1 + U(-{mo['error']:g}, {mo['error']:g})), {mo['batch']} plants, "
            f"seed {cfg['seed']} (tuning) and {cfg['seed'] + 1} (held out)",
            "tuning": f"Adam {tu['steps']} steps, lr {tu['learning_rate']:g}, reverse-mode gradients through simulate "
            f"(RK4 lax.scan, dt = {sim['dt']:g} s); objective = {mo['robust']} ITAE over the batch",
        },
        "system": system.name,
        "omega": omega,
        "tuning_s": tuning_s,
        "Kp": np.asarray(g_hand[0]).tolist(),
        "Kd_hand": np.asarray(g_hand[1]).tolist(),
        "Kd_tuned": np.asarray(g_tuned[1]).tolist(),
        "damping_ratio_tuned": (np.asarray(g_tuned[1]) / (2 * omega)).tolist(),
    }
    curves, saved = {}, {"q": [], "qd": [], "u": [], "error": []}
    for name, batch in (("tuning_batch", plants), ("held_out", held_out)):
        row = {}
        for k in saved:
            saved[k].append([])
        for tag, g in (("hand", g_hand), ("tuned", g_tuned)):
            t, e, u, q, qd = (np.asarray(a) for a in rollout(g, batch))
            for k, v in (("q", q), ("qd", qd), ("u", u), ("error", e)):
                saved[k][-1].append(v)
            J = np.asarray(itaes(g, batch))
            row[f"itae_mean_{tag}"] = float(J.mean())
            row[f"itae_max_{tag}"] = float(J.max())
            row[f"peak_torque_{tag}"] = np.max(np.abs(u), axis=(0, 1)).tolist()
            row[f"final_error_max_{tag}"] = np.max(np.abs(e[:, -1]), axis=0).tolist()
            row[f"rms_error_{tag}"] = np.sqrt(np.mean(e**2, axis=(0, 1))).tolist()
            curves[(name, tag)] = (t, e[0])
        row["itae_mean_improvement_percent"] = 100.0 * (1 - row["itae_mean_tuned"] / row["itae_mean_hand"])
        metrics[name] = row
    metrics["convergence"] = np.asarray(res.loss).tolist()
    _plots(results, system.name, np.asarray(res.loss), curves)
    results.write_npz(
        "trajectory.npz",
        t=t,
        **{k: np.asarray(v) for k, v in saved.items()},
        plant_sets=np.asarray(["tuning_batch", "held_out"]),
        gains=np.asarray(["hand", "tuned"]),
    )
    results.write_json("metrics.json", metrics)
    return metrics


def _plots(results, name, hist, curves):
    from dynamo.experiments._results import pyplot as _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(hist, marker=".")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("ITAE (objective over the plant batch)")
    ax.set_title(f"{name}: computed-torque gain tuning", fontsize=9)
    fig.tight_layout()
    results.savefig("convergence.png", fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for (batch, tag), (t, e) in curves.items():
        if batch != "tuning_batch":
            continue
        for j in range(e.shape[1]):
            ax.plot(t, e[:, j], "-" if tag == "hand" else "--", label=f"q{j + 1} {tag}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint error q_d - q (plant 0)")
    ax.set_title(f"{name}: tracking errors, hand-picked vs tuned Kd", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    results.savefig("errors.png", fig)
