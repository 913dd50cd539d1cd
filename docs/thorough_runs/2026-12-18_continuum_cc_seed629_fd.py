"""Finite differences of continuum_cc's rollout pullback at seed=629 at several steps (run from the repo root,
XLA_FLAGS as in the thorough run); see the .log next to it."""
import os, sys, time
sys.path.insert(0, "tests"); sys.path.insert(0, ".")
from dynamo._runtime import configure_xla_cpu
configure_xla_cpu()
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from functools import partial
from jax._src.public_test_util import rand_like, numerical_jvp
import _dynamics_kit as K
name = "continuum_cc"
q, qd = K.drawn_state(name, 629)
s = K.zero_params(name)
args = (q, qd, s)
print("q", np.asarray(q), "qd", np.asarray(qd), flush=True)
dyn, roll = K.grad_functions(name)
f = K._derivative(roll, "rev")
t0 = time.time(); out = f(*args); jax.block_until_ready(out); print("compile+run", time.time() - t0, flush=True)
print("f_vjp leaves:", [np.asarray(x).shape for x in jax.tree_util.tree_leaves(out)], flush=True)
rng = np.random.RandomState(0)
tangent = jax.tree_util.tree_map(partial(rand_like, rng), args)
for eps in [1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8]:
    t = numerical_jvp(f, args, tangent, eps=eps)
    leaves = jax.tree_util.tree_leaves(t)
    print(f"eps {eps:.0e}:", " | ".join(np.array2string(np.asarray(l), precision=10, max_line_width=400) for l in leaves), flush=True)
