"""Shared machinery of tests/test_properties.py and tests/test_edge_cases.py (not a test module).

Compile time dominates these tests, so every system's functions are compiled ONCE per
process and shared by both modules: the invariant residuals (jitted, vmapped over
``BATCH`` states), the passive RK4 energy rollout and the check_grads programs. They are
built by two worker threads (XLA compiles without the GIL), started by the first test
that needs any of them (:func:`job`); hypothesis then feeds its examples through them.
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import json
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Tuple

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import settings
from jax.test_util import check_grads

import dynamo
from dynamo import systems
from dynamo._core import engine
from dynamo._core.constraints import constraint_bias, constraint_jacobian

#: ``DYNAMO_TEST_SYSTEMS=carm,phantom`` restricts the property tests to those systems (e.g. to
#: split the thorough profile over processes: each process compiles only its systems' programs)
_ONLY = [n for n in os.environ.get("DYNAMO_TEST_SYSTEMS", "").split(",") if n]


def _panda():
    from _trees import robot_path

    return systems.from_urdf(robot_path("panda"))


def _random_tree():
    from _trees import random_tree_mjcf

    return systems.from_mjcf(random_tree_mjcf(6, 11, frictionloss=True))


#: robots read from files (issue 26: the invariants hold for every loaded robot): a
#: third-party URDF (the Panda with its fingers: a branch, prismatic joints, damping) and a
#: random MJCF tree (hinge and slide joints, armature, damping, friction loss)
LOADED = {"panda_urdf": _panda, "tree_mjcf": _random_tree}
_ALL = tuple(systems.names()) + tuple(LOADED)
if set(_ONLY) - set(_ALL):
    raise ValueError(
        f"DYNAMO_TEST_SYSTEMS: unknown systems {sorted(set(_ONLY) - set(_ALL))}; expected some of {', '.join(_ALL)}"
    )
NAMES = tuple(n for n in _ALL if not _ONLY or n in _ONLY)
BATCH = 4  # states per example: one compiled batch shape per system
#: ``--hypothesis-profile=thorough`` (tests/conftest.py) also runs the order-2 gradient checks
THOROUGH = settings.default.max_examples >= 100
GRAD_ORDER = 2 if THOROUGH else 1
GRAD_EXAMPLES = max(1, settings.default.max_examples // 50)
ENERGY_STEPS = 10_000
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


@dataclasses.dataclass(frozen=True)
class Spec:
    """Scales of the drawn quantities (SI, per coordinate or one for all) and the RK4 step."""

    qd: Tuple[float, ...] | float = 1.0  # |q̇| ≤ qd
    qdd: Tuple[float, ...] | float = 3.0  # |q̈| ≤ qdd
    u: float = 1.0  # |u| ≤ u
    damping: float = 0.1  # viscous −c q̇ added when the system has no force
    dt: float = 1e-4  # s, RK4 step of the energy test
    energy_qd: Tuple[float, ...] | float = 1.0  # |q̇0| of the energy rollouts


# |ḋ| ≤ 5 cm/s for the continuum: faster length rates can shrink a section to d = 0
# within the rollout (nothing in a kinetic-only model stops it), which ends the domain.
_CONTINUUM = Spec(
    qd=(0.05,) * 3 + (0.5,) * 3, qdd=(0.2,) * 3 + (2.0,) * 3, u=1e-3, damping=0.05, energy_qd=(0.05,) * 3 + (0.5,) * 3
)
SPECS = {
    "phantom": Spec(qd=2.0, qdd=5.0, u=0.05, damping=0.01, energy_qd=1.5),
    "carm": Spec(qd=1.0, qdd=2.0, u=20.0, damping=0.5, energy_qd=0.5),
    "continuum": _CONTINUUM,
    "continuum_cc": _CONTINUUM,
    "flexpar": Spec(qd=1.0, qdd=5.0, u=10.0, energy_qd=0.5),
}

#: largest residuals seen (smallest for keys starting with "min:"), printed at exit
SEEN: dict = {}


def spec(name: str) -> Spec:
    return SPECS.get(name, Spec())  # a newly registered system gets unit scales


def scale(value, n):
    return jnp.broadcast_to(jnp.asarray(value, float), (n,))


#: ``DYNAMO_TEST_FIGURES_FILE=path``: SEEN is also rewritten there (JSON) at every record, so a
#: long run that is stopped keeps the figures it reached (the printout comes only at exit)
_FIGURES_FILE = os.environ.get("DYNAMO_TEST_FIGURES_FILE")


def record(name, key, value, worst=max):
    slot = SEEN.setdefault(name, {})
    slot[key] = worst(slot.get(key, float(value)), float(value))
    if _FIGURES_FILE:
        with open(_FIGURES_FILE + ".tmp", "w") as f:
            json.dump(SEEN, f, indent=1, sort_keys=True)
        os.replace(_FIGURES_FILE + ".tmp", _FIGURES_FILE)


@atexit.register
def _print_seen():  # report only: thorough profile, or DYNAMO_TEST_FIGURES=1
    if SEEN and (THOROUGH or os.environ.get("DYNAMO_TEST_FIGURES") == "1"):
        print("\nproperty/edge-case figures (max over all examples; 'min:' rows: minimum):")
        for name, rows in sorted(SEEN.items()):
            for key, value in sorted(rows.items()):
                print(f"  {name:13s} {key:44s} {value:.3e}")


# ------------------------------------------------------------------ the systems under test
def _viscous(c):
    return lambda q, qd, p: -c * qd


def _variants(name):
    """(system, damped copy, passive copy); the copies are built once (jit-static by identity)."""
    s = LOADED[name]() if name in LOADED else systems.load(name)
    assert s.sample_q is not None, f"system {name!r} needs a sample_q for the property tests"
    damped = s if s.force is not None else dataclasses.replace(s, force=_viscous(spec(name).damping))
    return s, damped, dataclasses.replace(s, force=None)


VARIANTS = {name: _variants(name) for name in NAMES}


def _amax(*xs):
    return jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in xs]))


def invariants(system, q, qd, qdd, u):
    """Residuals of the identities at one state.

    Each residual is divided by the size of the operands it is computed from (the scale of
    its float64 rounding error): ‖M‖‖q̈‖, ‖∂M/∂q‖‖q̇‖ (Ṁ, C), ‖∂M/∂q‖‖q̇‖² (C q̇), ‖G‖, ‖F‖ —
    never by the result alone, which can vanish (q̇ along a symmetry, q̈ = 0) and leave a
    ratio of two rounding errors.
    """
    L, p = system.lagrangian, system.check_params()
    tiny = jnp.finfo(q.dtype).tiny
    M = system.mass_matrix(q)
    eig = jnp.linalg.eigvalsh(0.5 * (M + M.T))
    dM = jax.jacfwd(lambda a: system.mass_matrix(a))(q)  # dM[i, j, k] = ∂M_ij/∂q_k
    Mdot = jnp.einsum("ijk,k->ij", dM, qd)
    C_chr = 0.5 * (Mdot + jnp.einsum("ikj,k->ij", dM, qd) - jnp.einsum("jki,k->ij", dM, qd))
    C = system.coriolis_matrix(q, qd, form="engine")  # third derivatives of L: independent of M's form
    S = Mdot - 2.0 * C
    G, b, F = system.gravity(q), system.bias(q, qd), system.passive_force(q, qd)
    tau = system.inverse_dynamics(q, qd, qdd)
    # forward dynamics of the generalized force τ itself (no input map)
    qdd_back = engine.forward_dynamics(L, q, qd, tau, p, system.force, None)
    Bu = engine.generalized_force(q, qd, u, p, None, system.input_map)
    acc = system.forward_dynamics(q, qd, u)
    tau_acc = system.inverse_dynamics(q, qd, acc)
    dE_q = jax.jvp(lambda a: system.energy(a, qd), (q,), (qd,))[1]
    dE_qd = jax.jvp(lambda v: system.energy(q, v), (qd,), (acc,))[1]
    P_in, P_passive = qd @ Bu, qd @ F
    sM, v = _amax(M), _amax(qd)
    s_C = _amax(dM) * v + tiny  # Ṁ, C
    s_b = s_C * v + _amax(G) + _amax(F)  # C q̇ + G − F
    s_tau = sM * _amax(qdd) + s_b + tiny  # M q̈ + C q̇ + G − F
    s_acc = sM * _amax(acc) + s_b + _amax(Bu) + tiny  # M q̈(u) + b − F = B u
    s_power = v * s_acc + tiny  # q̇·(each of those terms)
    return {
        "M symmetry": _amax(M - M.T) / sM,
        "min: M eig min/max": eig[0] / eig[-1],
        "C vs Christoffel": _amax(C - C_chr) / s_C,
        "Mdot - 2C skew": _amax(S + S.T) / s_C,
        "bias = C qd + G": _amax(b - C @ qd - G) / (s_b + tiny),
        "M qdd + C qd + G - F = ID": _amax(tau - M @ qdd - C @ qd - G + F) / s_tau,
        # a Cholesky solve is backward stable: its residual is relative to ‖M‖‖q̈‖ + ‖rhs‖, and
        # the forward error of q̈ to cond(M) (q̈, or the forces' accelerations if q̈ ≈ 0)
        "fwd(ID): backward error": _amax(M @ (qdd_back - qdd)) / (sM * _amax(qdd_back) + s_tau),
        "fwd(ID): qdd error / cond(M)": _amax(qdd_back - qdd)
        / (_amax(qdd) + s_tau / eig[-1] + tiny)
        * eig[0]
        / eig[-1],
        "ID(fwd(u)) = B u": _amax(tau_acc - Bu) / s_acc,
        "power balance": jnp.abs(dE_q + dE_qd - P_in - P_passive) / s_power,
        "min: dissipation -qd.F": -P_passive,
        "C at qd = 0 (abs)": jnp.where(jnp.all(qd == 0), _amax(C), 0.0),
        "bias - G at qd = 0": jnp.where(jnp.all(qd == 0), _amax(b - G) / (_amax(G) + tiny), 0.0),
    }


def constrained_invariants(system, q, qd, u):
    """flexpar only: the closed chain at an assembled q with q̇ projected onto A q̇ = 0."""
    from dynamo.systems import flexpar as fp

    p = system.check_params()
    tiny = jnp.finfo(q.dtype).tiny
    A = constraint_jacobian(fp.constraints, q, p)
    qd = qd - A.T @ jnp.linalg.solve(A @ A.T, A @ qd)
    acc, lam = fp.constrained_qdd(system, q, qd, u, p)
    M, b = system.mass_matrix(q), system.bias(q, qd)
    Q = engine.generalized_force(q, qd, u, p, system.force, system.input_map)
    dE = jax.jvp(system.energy, (q, qd), (qd, acc))[1]
    Adot_qd = constraint_bias(fp.constraints, q, qd, p)
    # operand scales (see invariants): ‖M‖‖q̈‖ + ‖b‖ + ‖Q‖ + ‖A‖‖λ‖, and q̇ times it for powers;
    # the multipliers' power λ·(A q̇) vanishes only to the rounding of A q̇ = 0 (λ ∝ q̇²)
    s_eom = _amax(M) * _amax(acc) + _amax(b) + _amax(Q) + _amax(A) * _amax(lam) + tiny
    return {
        "closed: loop residual |phi| (m)": _amax(fp.constraints(q, p)),
        "closed: M qdd + b = Q + A^T lam": _amax(M @ acc + b - Q - A.T @ lam) / s_eom,
        "closed: A qdd = -Adot qd": _amax(A @ acc + Adot_qd) / (_amax(A) * _amax(acc) + _amax(Adot_qd) + tiny),
        "closed: power balance": jnp.abs(dE - qd @ Q) / (_amax(qd) * s_eom + tiny),
    }


TOLERANCE = {  # relative residuals: float64 rounding of the terms, with headroom
    "M symmetry": 1e-12,
    "C vs Christoffel": 1e-12,
    "Mdot - 2C skew": 1e-12,
    "bias = C qd + G": 1e-12,
    "M qdd + C qd + G - F = ID": 1e-12,
    "fwd(ID): backward error": 1e-12,
    "fwd(ID): qdd error / cond(M)": 1e-12,
    "ID(fwd(u)) = B u": 1e-12,
    "power balance": 1e-12,
    "C at qd = 0 (abs)": 0.0,
    "bias - G at qd = 0": 1e-14,
    "closed: loop residual |phi| (m)": 1e-12,
    "closed: M qdd + b = Q + A^T lam": 1e-12,
    "closed: A qdd = -Adot qd": 1e-12,
    "closed: power balance": 1e-12,
}


def _batch_fn(name, damped):
    def fn(q, qd, qdd, u):
        out = jax.vmap(lambda *a: invariants(damped, *a))(q, qd, qdd, u)
        if name == "flexpar":
            out.update(jax.vmap(lambda *a: constrained_invariants(damped, *a))(q, qd, u))
        return out

    return fn


def _compile_invariants(name):
    """``fn(q, qd, qdd, u)`` on ``(BATCH, ·)`` arrays -> residuals ``(BATCH,)`` each."""
    _, damped, _ = VARIANTS[name]
    n, m = damped.n_dof, damped.n_inputs
    shapes = [jax.ShapeDtypeStruct((BATCH, k), jnp.float64) for k in (n, n, n, m)]
    # runtime is negligible here, so compile for speed of compiling
    return jax.jit(_batch_fn(name, damped)).lower(*shapes).compile(FAST_COMPILE)


@functools.lru_cache(maxsize=None)
def sampler(name):
    """Jitted ``key -> q (BATCH, n)`` from the system's sampler of valid configurations."""
    _, damped, _ = VARIANTS[name]
    return jax.jit(lambda key: damped.sample_q(key, (BATCH,)))


def check_residuals(name, out):
    """Assert every residual of one compiled call is finite and within TOLERANCE; record them."""
    out = {k: np.asarray(v) for k, v in out.items()}
    for k, v in out.items():
        assert np.all(np.isfinite(v)), (name, k, v)
        record(name, k, v.min() if k.startswith("min:") else v.max(), min if k.startswith("min:") else max)
    assert np.all(out["min: M eig min/max"] > 0), out["min: M eig min/max"]
    assert np.all(out["min: dissipation -qd.F"] >= 0), out["min: dissipation -qd.F"]
    for k, tol in TOLERANCE.items():
        if k in out:
            assert np.all(out[k] <= tol), f"{name}: {k} = {out[k].max():.3e} > {tol:.0e}"
    return out


# ----------------------------------------------------------------- gradients, rollouts
def _relative(p):
    """``s ↦ params`` with every parameter perturbed relatively (additively where it is 0)."""
    return lambda s: {k: (v * (1.0 + s[k]) if v != 0 else v + s[k]) for k, v in p.items()}


@functools.lru_cache(maxsize=None)
def grad_functions(name):
    """Jitted ``(q, qd, s) -> outputs`` of O(1) size for check_grads (s: relative parameter
    changes): M and the bias, normalised at a nominal state, and the final state of a
    2-step RK4 rollout (q̇ scaled by its step)."""
    _, damped, _ = VARIANTS[name]
    params = _relative({k: float(v) for k, v in damped.params.items()})
    n = damped.n_dof
    dt = rollout_dt(name)

    @jax.jit
    def dynamics_scaled(q, qd, s, scale_):
        pp = params(s)
        return jnp.concatenate([damped.mass_matrix(q, params=pp).ravel(), damped.bias(q, qd, params=pp)]) / scale_

    q0, qd0 = damped.sample_q(jax.random.PRNGKey(0)), scale(spec(name).qd, n)
    raw = np.abs(np.asarray(dynamics_scaled(q0, qd0, zero_params(name), jnp.ones(n * n + n))))
    norm = jnp.asarray(np.concatenate([np.full(n * n, raw[: n * n].max()), np.full(n, raw[n * n :].max())]))

    def dynamics(q, qd, s):
        return dynamics_scaled(q, qd, s, norm)

    @jax.jit
    def rollout(q, qd, s):
        tr = dynamo.simulate(damped, q, qd, dt=dt, steps=2, params=params(s), check_finite=False)
        return jnp.concatenate([tr.q[-1], tr.qd[-1] * dt])

    return dynamics, rollout


def zero_params(name):
    return {k: 0.0 for k in VARIANTS[name][1].params}


def drawn_state(name, seed):
    _, damped, _ = VARIANTS[name]
    key_q, key_v = jax.random.split(jax.random.PRNGKey(seed))
    q = damped.sample_q(key_q)
    qd = scale(spec(name).qd, damped.n_dof) * jax.random.uniform(key_v, (damped.n_dof,), minval=-1, maxval=1)
    return q, qd


#: central-difference step of check_grads. Its default 1e-4 leaves a truncation error (∝ step²)
#: up to ~1e-5 relative on the continuum at high curvature and speed (measured: 3.3e-6 at 1e-4,
#: 3.3e-8 at 1e-5, 2.5e-10 at 1e-6 against AD that agrees with itself to 1e-15), which is the
#: tolerance itself; at 1e-6 the comparison tests the derivatives, not the differences.
FD_STEP = 1e-6

#: step of the order-2 rollout checks' finite differences (thorough profile): there check_grads
#: differences the *first derivatives* of the 2-step rollout, whose third derivatives are large
#: at high curvature. At continuum_cc, seed=629 (curvatures up to 9.7 1/m), central differences of
#: the pullback at 1e-6 were 5e-4 off the AD JVP, at 3e-7 4.5e-5, at 1e-7 5e-6, at 3e-8 2e-6
#: (error ∝ step², Richardson from 1e-6 and 3e-7 equal to AD to 2e-7;
#: docs/thorough_runs/2026-12-18_continuum_cc_seed629_fd.log): the AD derivative is right.
FD_STEP_ROLLOUT_ORDER2 = 1e-7

#: systems whose rollout loss is checked in the ci profile too (forward mode, order 1): the
#: continuum's dynamics go through the branches of dynamo._core.series (sinc, cosc). The
#: others' rollout checks cost 15-50 s of compiling each and run in the thorough profile.
ROLLOUT_CI = ("continuum",)


#: check_grads modes of M and the bias. ci: reverse mode (what jax.grad uses; check_vjp
#: compares it with central differences). dynamo has no custom derivative rules, so forward
#: mode differentiates the same code; the thorough profile checks both modes at order 2.
DYNAMICS_MODES = ("fwd", "rev") if THOROUGH else ("rev",)


@functools.lru_cache(maxsize=None)
def _derivative(f, mode):
    """The function whose first derivatives ``check_grads`` checks at order 2, jitted.

    As in ``jax.test_util.check_grads``: "fwd" → ``(primals, tangents) ↦ jax.jvp(f, ...)``,
    "rev" → ``args ↦ vjp(f, args)(f(args))``. check_grads builds these as Python closures
    and differentiates them eagerly, which re-derives and recompiles the programs at every
    finite-difference evaluation (the thorough run ran out of memory mappings that way);
    jitted and cached per function they compile once.
    """
    if mode == "fwd":
        return jax.jit(lambda primals, tangents: jax.jvp(f, primals, tangents))

    def f_vjp(*args):
        out, pullback = jax.vjp(f, *args)
        return pullback(out)

    return jax.jit(f_vjp)


def check_grads_jitted(f, args, order, modes, eps, eps_derivative=None):
    """``jax.test_util.check_grads(f, args, order, modes, eps=eps)``, the same checks, with
    the derivative functions of order > 1 jitted once (:func:`_derivative`);
    ``eps_derivative`` (default ``eps``): the step of the checks of those derivative functions."""
    check_grads(f, args, order=1, modes=modes, eps=eps)
    if order > 1:
        step = eps if eps_derivative is None else eps_derivative
        for mode in modes:
            df = _derivative(f, mode)
            check_grads_jitted(df, (args, args) if mode == "fwd" else args, order - 1, modes, step)


def grad_check(name, q, qd):
    """check_grads of M and the bias at (q, qd) (order GRAD_ORDER, DYNAMICS_MODES), and of the
    rollout loss (thorough: both modes, order 2; ci: forward, order 1, ROLLOUT_CI only) where
    its two RK4 steps stay bounded (:data:`ROLLOUT_GROWTH_BOUND`; the states without it are counted)."""
    dynamics, roll = grad_functions(name)
    s = zero_params(name)
    check_grads_jitted(dynamics, (q, qd, s), GRAD_ORDER, DYNAMICS_MODES, FD_STEP)
    if THOROUGH or name in ROLLOUT_CI:
        if _rollout_bounded(name, roll(q, qd, s)):
            if THOROUGH:
                check_grads_jitted(roll, (q, qd, s), 2, ("fwd", "rev"), FD_STEP, FD_STEP_ROLLOUT_ORDER2)
            else:
                check_grads(roll, (q, qd, s), order=1, modes=("fwd",), eps=FD_STEP)
            _count(name, ROLLOUT_CHECKED)
        else:
            _count(
                name,
                f"count: states without the rollout-loss check (2-step RK4 diverged, |q̇| > {ROLLOUT_GROWTH_BOUND:g}x scale)",
            )
    _count(name, f"count: states passing check_grads (order {GRAD_ORDER})")


def rollout_dt(name):
    """Step of the 2-step RK4 rollout loss of :func:`grad_functions`, s."""
    return 10 * spec(name).dt


#: the rollout loss is checked only at states where its two RK4 steps stay bounded: final |q̇|
#: at most this many times the drawn speed scale. At many sampled continuum/continuum_cc states
#: (mass matrices with eig ratios 1e-6..1e-8) the steps of 1e-3 s diverge (400 drawn
#: continuum_cc states: 55 % grow past 100x, q̇ up to 1e20 and NaN). There the loss is a
#: blown-up integrator whose higher derivatives are of the same size, and central differences
#: at a fixed step are no oracle: at seed=124, q̇ reached 2e20, and FD along check_jvp's
#: tangent was 1.6 (relative) off the AD JVP at step 1e-6, 7e-3 at 1e-8 and 7e-4 at 3e-9,
#: converging to it as step² (docs/thorough_runs/2026-12-18_continuum_cc_seed124_fd.log).
#: phantom, carm and flexpar never come near the bound (2-step error vs 100x finer steps <= 1e-7).
ROLLOUT_GROWTH_BOUND = 100.0


def _rollout_bounded(name, out):
    n = VARIANTS[name][1].n_dof
    out = np.asarray(out)
    growth = np.abs(out[n:]) / rollout_dt(name) / np.asarray(scale(spec(name).qd, n))
    return bool(np.all(np.isfinite(out)) and growth.max() <= ROLLOUT_GROWTH_BOUND)


def _count(name, key):
    _COUNTS[name, key] = _COUNTS.get((name, key), 0) + 1
    record(name, key, _COUNTS[name, key])


_COUNTS: dict = {}


def _energy_rollout(name):
    """Passive RK4 rollouts (2 states, ENERGY_STEPS steps); drift |E − E0| / max_t T."""
    _, _, passive = VARIANTS[name]
    sp = spec(name)
    q0 = passive.sample_q(jax.random.PRNGKey(7), (2,))
    qd0 = scale(sp.energy_qd, passive.n_dof) * jax.random.uniform(
        jax.random.PRNGKey(8), (2, passive.n_dof), minval=-1, maxval=1
    )
    traj = dynamo.simulate(passive, q0, qd0, dt=sp.dt, steps=ENERGY_STEPS, save_every=100)
    return np.asarray(_drift(passive, traj.q, traj.qd)), float(jnp.max(jnp.abs(traj.q[:, -1] - traj.q[:, 0])))


def _drift(system, q, qd):
    # T = E(q, q̇) − E(q, 0) for a natural Lagrangian; compiled for compile speed
    def one(q, qd):
        E = jax.vmap(system.energy)(q, qd)
        T = E - jax.vmap(system.energy)(q, jnp.zeros_like(qd))
        return jnp.abs(E - E[0]) / jnp.max(T)

    f = jax.jit(jax.vmap(one))
    return f.lower(q, qd).compile(FAST_COMPILE)(q, qd)


# ------------------------------------------------------------------ the shared work pool
_POOL = None
_JOBS: dict = {}
_START = threading.Lock()


ROLLOUT_CHECKED = "count: states passing the rollout-loss check_grads"


def _first_grad_check(name):
    grad_check(name, *drawn_state(name, 0))  # also compiles the derivative programs
    # the bounded-rollout rule must never leave the rollout loss unchecked altogether
    if (THOROUGH or name in ROLLOUT_CI) and not _COUNTS.get((name, ROLLOUT_CHECKED)):
        raise AssertionError(f"{name}: the rollout loss diverged at the first state; no state checks it")


_KINDS = {"invariants": _compile_invariants, "energy": _energy_rollout, "grads": _first_grad_check}


def start(*kinds):
    """Queue the jobs of ``kinds`` for every system (each once per process), in that order."""
    global _POOL
    with _START:
        if _POOL is None:
            # thorough: one thread, so that only one order-2 program compiles at a time (each
            # takes minutes and thousands of memory mappings; see README "Testing")
            _POOL = ThreadPoolExecutor(max_workers=1 if THOROUGH else 2, thread_name_prefix="dynamo-compile")
            atexit.register(_POOL.shutdown, wait=False, cancel_futures=True)
        for kind in kinds:
            for name in NAMES:
                if (kind, name) not in _JOBS:
                    _JOBS[kind, name] = _POOL.submit(_KINDS[kind], name)


def job(kind, name):
    """The result of ``kind`` ("invariants": the compiled batch function, "energy": (drift,
    moved), "grads": None once the first check passed) for system ``name``; re-raises its error."""
    start(kind)
    return _JOBS[kind, name].result()
