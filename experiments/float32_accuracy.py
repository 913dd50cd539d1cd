"""What float32 costs: the PHANToM's M, bias, q̈ and a rollout in float32 vs float64.

Run: .venv/bin/python experiments/float32_accuracy.py
Prints the worst relative error over 1000 random states of each quantity, and the energy
drift of a 1 s passive rollout (dt = 1e-4) in each dtype.
"""

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

import dynamo  # noqa: E402

phantom = dynamo.systems.load("phantom")
L = phantom.lagrangian
key = jax.random.PRNGKey(0)
q = phantom.sample_q(key, (1000,))
qd = jax.random.uniform(jax.random.PRNGKey(1), (1000, 3), minval=-2, maxval=2)
tau = jax.random.uniform(jax.random.PRNGKey(2), (1000, 3), minval=-0.1, maxval=0.1)


def quantities(q, qd, tau, p):
    return {
        "M": dynamo.mass_matrix(L, q, qd, p),
        "bias": dynamo.bias(L, q, qd, p),
        "C": dynamo.coriolis_matrix(L, q, qd, p),
        "qdd": dynamo.forward_dynamics(L, q, qd, tau, p),
    }


f = jax.jit(jax.vmap(quantities, in_axes=(0, 0, 0, None)))
p64 = {k: jnp.asarray(v, jnp.float64) for k, v in phantom.params.items()}
p32 = {k: jnp.asarray(v, jnp.float32) for k, v in phantom.params.items()}
ref = f(q, qd, tau, p64)
low = f(q.astype(jnp.float32), qd.astype(jnp.float32), tau.astype(jnp.float32), p32)
print("float32 vs float64, worst over 1000 states of max|Δ| / max|ref| per state:")
for k in ref:
    axes = tuple(range(1, ref[k].ndim))
    rel = jnp.max(jnp.abs(low[k].astype(jnp.float64) - ref[k]), axis=axes) / jnp.max(jnp.abs(ref[k]), axis=axes)
    print(f"  {k:5s} {float(rel.max()):.2e}  (median {float(jnp.median(rel)):.2e})")

for dtype in (jnp.float64, jnp.float32):
    q0 = q[:8].astype(dtype)
    traj = dynamo.simulate(phantom, q0, jnp.zeros_like(q0), dt=1e-4, steps=10_000, save_every=100)
    drift = dynamo.energy_drift(phantom, traj)
    print(f"passive rollout, 1 s at dt = 1e-4, {jnp.dtype(dtype).name}: worst energy drift {float(drift.max()):.2e}")
