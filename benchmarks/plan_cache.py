"""Start-up cost of the trigonometric forms with and without the plan cache (DYNAMO_PLAN_CACHE).

Each system runs in fresh processes (what a `dynamo run`, a notebook kernel or a script pays
on its first call): `auto`'s choice of form (which finds or loads the plan), then the first
`dynamo.fast.forward_dynamics` of 4 states (the coefficients at the published parameters,
found or loaded, and the compile). Three processes per system, in order: without a cache,
with an empty cache (it finds and writes), with the cache written (it loads). float64, the
default XLA settings of dynamo's entry points.

    python benchmarks/plan_cache.py [SYSTEM ...]     # default: phantom carm arm6; ~1 min
"""

import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARM6 = os.path.join(ROOT, "benchmarks", "models", "arm6.xml")

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from dynamo._runtime import configure_xla_cpu
configure_xla_cpu()
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from dynamo import fast, forms, systems
from dynamo.systems import serial_arm
name, arm6 = sys.argv[1], sys.argv[2]
system = serial_arm.from_mjcf(arm6).system if name == "arm6" else systems.load(name)
jax.block_until_ready(jnp.zeros(1) + 1)  # the backend started, outside the timings
t1 = time.perf_counter()
form = forms.auto(system).name
t2 = time.perf_counter()
q = jnp.full((4, system.n_dof), 0.3)
jax.block_until_ready(fast.forward_dynamics(system, q, q, q))
t3 = time.perf_counter()
print(json.dumps({"form": form, "auto_form_s": t2 - t1, "first_forward_dynamics_s": t3 - t2,
                  "import_s": t1 - t0}))
"""


def run(name, cache):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("DYNAMO_PLAN_CACHE", None)
    if cache is not None:
        env["DYNAMO_PLAN_CACHE"] = cache
    out = subprocess.run([sys.executable, "-c", CHILD, name, ARM6], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(names):
    print("| system | form | process | auto form (plan) | first q̈, 4 states | sum | vs no cache |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        with tempfile.TemporaryDirectory(prefix="dynamo-plan-cache-") as cache:
            rows = [
                ("no cache", run(name, None)),
                ("cache empty (writes)", run(name, cache)),
                ("cache written (loads)", run(name, cache)),
            ]
        base = rows[0][1]["auto_form_s"] + rows[0][1]["first_forward_dynamics_s"]
        for label, r in rows:
            total = r["auto_form_s"] + r["first_forward_dynamics_s"]
            print(
                f"| {name} | {r['form']} | {label} | {r['auto_form_s']:.2f} s | "
                f"{r['first_forward_dynamics_s']:.2f} s | {total:.2f} s | {total / base:.2f}× |",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:] or ["phantom", "carm", "arm6"])
