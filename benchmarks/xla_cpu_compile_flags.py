"""XLA:CPU compile time and throughput of dynamo's pipelines under candidate XLA flags.

The issue's target is a compile time of <= 5 s per system pipeline on the CPU. Most of it is
XLA compiling, not tracing; this script measures, each setting in a fresh process (XLA reads
its flags once), the compile time (``jit(...).lower(...).compile()``, no persistent cache)
and the throughput of the compiled program (best of 10 calls) of

- q̈ and a 20-step RK4 rollout of the C-arm and the PHANToM in the trigonometric form,
- q̈ of both in the linearized form,
- q̈ and the rollout of the 6-DOF reference arm (benchmarks/models/arm6.xml) in the aba form,

at batch 1024, float64, and prints each setting's figures as ratios to the first setting
(the flags dynamo's entry points already pass):

    python benchmarks/xla_cpu_compile_flags.py     # a few minutes on 2 cores
"""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
from _compiled_timing import compile_and_time  # noqa: E402  (benchmarks/)
from dynamo._runtime import YNN_FLAG  # noqa: E402

SETTINGS = (
    ("entry-point flags", YNN_FLAG),
    ("+ no fusion emitters", YNN_FLAG + " --xla_cpu_use_fusion_emitters=false"),
    ("+ one codegen split", YNN_FLAG + " --xla_cpu_parallel_codegen_split_count=1"),
)
CASES = [
    ("carm", "trigonometric"),
    ("phantom", "trigonometric"),
    ("carm", "linearized"),
    ("phantom", "linearized"),
    ("arm6", "aba"),
]
BATCH = 1024
STEPS = 20


def child():
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from dynamo import compiled, forms, systems
    from dynamo._compiled import batched
    from dynamo._fast import rollout_program
    from dynamo.systems import serial_arm

    rng = np.random.default_rng(0)
    for name, form in CASES:
        model = (
            serial_arm.from_mjcf(os.path.join(ROOT, "benchmarks", "models", "arm6.xml"))
            if name == "arm6"
            else systems.load(name)
        )
        n = getattr(model, "system", model).n_dof
        p = compiled(model, form, jnp.float64).prepare()  # one-time setup, untimed
        f = forms.get(form)
        q, qd, u = (jnp.asarray(rng.uniform(-1, 1, (BATCH, n))) for _ in range(3))
        fd = batched(lambda a, b, c: f.forward_dynamics(model, p, a, b, c), f, model, "batch_first", 2)
        roll = rollout_program(model, f, "batch_first", STEPS, False, False, 2)
        x0, dt = jnp.concatenate([q, qd], axis=1), jnp.asarray(1e-3)
        pipes = [("forward_dynamics", fd, (q, qd, u), BATCH)]
        if form != "linearized":
            pipes.append(("rollout", lambda x: roll(p, x, dt)[0], (x0,), BATCH * STEPS))
        for pipeline, fn, args, count in pipes:
            _, compile_s, best = compile_and_time(fn, args)
            print(
                json.dumps(dict(system=name, form=form, pipeline=pipeline, compile_s=compile_s, per_s=count / best)),
                flush=True,
            )


def main():
    rows, labels = {}, [label for label, _ in SETTINGS]
    for label, flags in SETTINGS:
        env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + flags).strip())
        for var in ("JAX_COMPILATION_CACHE_DIR", "PJRT_NPROC"):
            env.pop(var, None)
        res = subprocess.run([sys.executable, __file__, "--child"], env=env, capture_output=True, text=True)
        if res.returncode:
            sys.exit(f"setting {label!r} failed:\n{res.stderr[-2000:]}")
        for line in res.stdout.splitlines():
            r = json.loads(line)
            rows.setdefault((r["system"], r["form"], r["pipeline"]), {})[label] = r
    print(
        f"jaxlib {__import__('jaxlib').__version__}, {os.cpu_count()} CPUs, batch {BATCH}, float64, "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n"
    )
    head = " | ".join(f"{lab}: compile s, per s" for lab in labels)
    print(f"| system | form | pipeline | {head} |")
    print("|---|---|---|" + "---|" * len(labels))
    for (system, form, pipeline), r in rows.items():
        base = r[labels[0]]
        cells = [f"{base['compile_s']:.2f} s, {base['per_s']:.3g}"]
        for lab in labels[1:]:
            x = r[lab]
            cells.append(
                f"{x['compile_s']:.2f} s ({x['compile_s'] / base['compile_s']:.2f}×), "
                f"{x['per_s']:.3g} ({x['per_s'] / base['per_s']:.2f}×)"
            )
        print(f"| {system} | {form} | {pipeline} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    child() if "--child" in sys.argv else main()
