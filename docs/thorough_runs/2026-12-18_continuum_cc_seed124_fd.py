"""continuum_cc, hypothesis seed=124 (thorough run 2026-12-18, continuum_cc4): the rollout loss's
order-1 forward check failed. Here: the state, its mass matrix, the 2-step rollout, and the AD JVP
against central differences at several steps along check_jvp's tangent (run from the repo root,
XLA_FLAGS as in the thorough run); see the .log next to it."""
import sys, time
sys.path.insert(0, "tests"); sys.path.insert(0, ".")
from dynamo._runtime import configure_xla_cpu
configure_xla_cpu()
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from functools import partial
from jax._src.public_test_util import rand_like, numerical_jvp
import dynamo
import _dynamics_kit as K
np.set_printoptions(precision=6, linewidth=200)
name = "continuum_cc"
_, damped, _ = K.VARIANTS[name]
q, qd = K.drawn_state(name, 124)
s = K.zero_params(name)
args = (q, qd, s)
print("q", np.asarray(q), "\nqd", np.asarray(qd))
M = np.asarray(damped.mass_matrix(q))
ev = np.linalg.eigvalsh(M)
print("eig(M)", ev, "min/max", ev[0] / ev[-1])
dt = 10 * K.spec(name).dt
tr = dynamo.simulate(damped, q, qd, dt=dt, steps=2, check_finite=False)
print("rollout q", np.asarray(tr.q), "\nrollout qd", np.asarray(tr.qd))
for dt_ in (dt, dt / 10, dt / 100):
    steps = int(round(2 * dt / dt_))
    t2 = dynamo.simulate(damped, q, qd, dt=dt_, steps=steps, check_finite=False)
    print(f"dt={dt_:g} x {steps}: final q {np.asarray(t2.q[-1])} max|qd| {np.abs(np.asarray(t2.qd)).max():.3e}")
_, roll = K.grad_functions(name)
rng = np.random.RandomState(0)
tangent = jax.tree_util.tree_map(partial(rand_like, rng), args)
t0 = time.time()
_, ad = jax.jvp(roll, args, tangent)
ad = np.asarray(ad)
print(f"AD JVP ({time.time() - t0:.0f} s incl. compile/load):", ad, flush=True)
fd = {}
for eps in [1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9]:
    fd[eps] = np.asarray(numerical_jvp(roll, args, tangent, eps=eps))
    rel = np.abs(fd[eps] - ad) / np.abs(ad)
    print(f"eps {eps:.0e}: max rel err {rel.max():.2e} (q part {rel[:6].max():.1e}, qd part {rel[6:].max():.1e})", flush=True)
for a, b in ((1e-6, 3e-7), (3e-7, 1e-7), (1e-7, 3e-8)):
    r = (a / b) ** 2
    rich = (r * fd[b] - fd[a]) / (r - 1)
    print(f"Richardson({a:.0e},{b:.0e}) vs AD: max rel {np.max(np.abs(rich - ad) / np.abs(ad)):.2e}")
