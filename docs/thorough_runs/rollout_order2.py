"""The thorough profile's order-2 rollout-loss check_grads (fwd and rev, FD step
FD_STEP_ROLLOUT_ORDER2) of one system at the first state and N drawn states, on their own:
usage: python rollout_order2.py NAME N."""
import sys, time
sys.path.insert(0, "tests")
import conftest  # noqa: F401  (x64 and the XLA:CPU settings of the test process)
from hypothesis import settings
settings.load_profile("thorough")
import numpy as np
import _dynamics_kit as K
name, n_states = sys.argv[1], int(sys.argv[2])
assert K.THOROUGH
print(f"{time.strftime('%T')} {name}: order-2 rollout check_grads, fwd+rev, eps={K.FD_STEP}, "
      f"derivative eps={K.FD_STEP_ROLLOUT_ORDER2}", flush=True)
_, roll = K.grad_functions(name)
s = K.zero_params(name)
seeds = [0] + [int(x) for x in np.random.default_rng(20261218).integers(1, 2**31 - 1, n_states)]
failed = 0
for seed in seeds:
    q, qd = K.drawn_state(name, seed)
    t = time.time()
    try:
        K.check_grads_jitted(roll, (q, qd, s), 2, ("fwd", "rev"), K.FD_STEP, K.FD_STEP_ROLLOUT_ORDER2)
        print(f"{time.strftime('%T')} seed={seed}: passed ({time.time() - t:.1f} s)", flush=True)
    except AssertionError as e:
        failed += 1
        print(f"{time.strftime('%T')} seed={seed}: FAILED ({time.time() - t:.1f} s)\n{str(e)[:2000]}", flush=True)
print(f"{name}: {len(seeds) - failed} of {len(seeds)} states passed", flush=True)
sys.exit(1 if failed else 0)
