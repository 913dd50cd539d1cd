"""Property-based invariants of every registered system (hypothesis), float64.

For each system in ``dynamo.systems.names()``, over states drawn from the system's own
sampler of valid configurations (``sample_q`` with hypothesis-drawn seeds: joint limits,
positive section lengths, the flexpar's assembled configurations away from its
singularities) and hypothesis-drawn velocities, accelerations and inputs:

* M symmetric positive definite (λ_min / λ_max > 0);
* the library's C equals the Christoffel symbols of ∂M/∂q (computed here from
  ``jax.jacfwd`` of M, independently of the engine's C), and Ṁ − 2C is skew (≤ 1e-12);
* C q̇ + G = bias and M q̈ + C q̇ + G − Q_passive = inverse dynamics (the library's
  inverse dynamics never forms M: one JVP of ∂L/∂q̇);
* forward ∘ inverse = identity and inverse ∘ forward = B u;
* power balance dE/dt = q̇·B u − dissipation, with the system's own damping, or a viscous
  damping added here for systems that have none, and random inputs;
* passive energy conservation under RK4: drift |E − E0| ≤ 1e-9 of the peak kinetic
  energy over 10⁴ steps at dt = 1e-4 s (``SPECS``; one jitted rollout of 2 states per system);
* gradients by ``jax.test_util.check_grads`` (forward and reverse) of M, the bias and a
  2-step rollout loss with respect to q, q̇ and the parameters (relative perturbations); the
  rollout loss at states where its two RK4 steps stay bounded (``ROLLOUT_GROWTH_BOUND`` in
  tests/_dynamics_kit.py: at a diverged integration central differences are no oracle).

flexpar is a closed chain: its ``System`` is the open tree (Lagrangian of the disconnected
chain) and every invariant above is checked on that tree. For the constrained dynamics
(Lagrange multipliers, ``flexpar.constrained_qdd``) at assembled configurations with
q̇ tangent to the constraints (A q̇ = 0) we check what still holds: the equation of motion
M q̈ + b = Q + Aᵀλ, the acceleration-level constraint A q̈ = −Ȧ q̇, and the power balance
dE/dt = q̇·Q (the constraint forces do no work). Forward ∘ inverse does not hold in the
plain form there (the multipliers absorb any component of τ in the range of Aᵀ).

Compile time dominates, so each system's functions are compiled once (tests/_dynamics_kit.py:
jitted and vmapped over a batch of ``BATCH`` states, on two threads — XLA compiles without
the GIL) and hypothesis feeds its examples through them.

Profiles (tests/conftest.py): ``ci`` (the default: few examples; check_grads of order 1 in
reverse mode for M and the bias; the rollout loss for the continuum only, forward order 1) and ``thorough`` (``pytest --hypothesis-profile=thorough``: many examples, and
every check_grads of order 2 in both modes, rollout loss included, as the issue asks —
order-2 reverse programs of these Lagrangians take minutes to compile, so it is run by hand).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import jax

from _dynamics_kit import (
    BATCH,
    ENERGY_STEPS,
    GRAD_EXAMPLES,
    NAMES,
    VARIANTS,
    check_residuals,
    drawn_state,
    grad_check,
    job,
    record,
    sampler,
    scale,
    spec,
    start,
)


@pytest.fixture(scope="module", autouse=True)
def _compile_everything_ahead():
    start("invariants", "energy", "grads")  # two worker threads; each test waits for its own


# exactly 0 (rest) or at least 1e-6 of the scale: far smaller speeds only measure underflow
ELEMENT = st.one_of(st.just(0.0), st.floats(1e-6, 1.0), st.floats(-1.0, -1e-6))


def unit(cols):
    return arrays(np.float64, (BATCH, cols), elements=ELEMENT)


@pytest.mark.parametrize("name", NAMES)
@given(data=st.data())
def test_invariants(name, data):
    """M SPD, C = Christoffel, Ṁ − 2C skew, C q̇ + G = bias, inverse/forward dynamics
    identities, power balance (and, for flexpar, the closed chain's) on BATCH drawn states."""
    compiled = job("invariants", name)
    _, damped, _ = VARIANTS[name]
    sp, n, m = spec(name), damped.n_dof, damped.n_inputs
    q = sampler(name)(jax.random.PRNGKey(data.draw(st.integers(0, 2**32 - 1), label="seed")))
    qd = data.draw(unit(n), label="qd") * np.asarray(scale(sp.qd, n))
    qdd = data.draw(unit(n), label="qdd") * np.asarray(scale(sp.qdd, n))
    u = data.draw(unit(m), label="u") * sp.u
    check_residuals(name, compiled(q, qd, qdd, u))


@pytest.mark.parametrize("name", NAMES)
def test_passive_rk4_conserves_energy(name):
    """10⁴ RK4 steps at dt = SPECS[name].dt (1e-4 s), 2 sampled states, no damping and no
    input: |E − E0| ≤ 1e-9 of the rollout's peak kinetic energy, and the motion is real."""
    drift, moved = job("energy", name)
    record(name, f"energy drift ({ENERGY_STEPS} RK4 steps, dt={spec(name).dt:g})", drift.max())
    assert drift.max() <= 1e-9, drift.max()
    assert moved > 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_check_grads_first_state(name):
    """check_grads at a first sampled state (this also compiles the derivative programs) ..."""
    job("grads", name)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=GRAD_EXAMPLES)
@given(seed=st.integers(1, 2**31 - 1))
def test_check_grads_drawn_states(name, seed):
    """... and at hypothesis-drawn states, through the same compiled programs."""
    job("grads", name)
    grad_check(name, *drawn_state(name, seed))
