"""XLA:CPU's YNNPACK reduce fusions against its own loop fusions, on dynamo's CPU kernels.

jaxlib 0.10.2 hands reductions to YNNPACK ("__ynn_fusion" custom fusions in the compiled
HLO). On dynamo's batch-last kernels (broadcast products reduced over axes of length 3-6)
that made forward dynamics and rollouts several times slower on a 2-core CPU;
``--xla_cpu_experimental_ynn_fusion_type=-reduce`` keeps those reductions in XLA's own loop
fusions. This script measures both settings, each in a fresh process (XLA reads its flags
once), on the 6-DOF reference arm (benchmarks/models/arm6.xml), float64:

    python benchmarks/xla_cpu_ynn.py            # the table (a few minutes on 2 cores)

Timings are of the compiled executable alone (no Python dispatch), best of 10 calls, with
XLA's default threading (no PJRT_NPROC, no Eigen flag).
"""

import json
import os
import subprocess
import sys

from _compiled_timing import compile_and_time  # benchmarks/

FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARM6 = os.path.join(ROOT, "benchmarks", "models", "arm6.xml")
CASES = [
    ("engine", "batch_first"),
    ("jacobian", "batch_first"),
    ("jacobian", "batch_last"),
    ("aba", "batch_first"),
    ("aba", "batch_last"),
]
BATCHES = (256, 4096)
STEPS = 20


def child():
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, ROOT)
    from dynamo import compiled, forms
    from dynamo._compiled import batched
    from dynamo._fast import rollout_program
    from dynamo.systems import serial_arm

    arm = serial_arm.from_mjcf(ARM6)
    rng = np.random.default_rng(0)
    out = []
    for form, layout in CASES:
        for B in BATCHES:
            q, qd = (jnp.asarray(rng.uniform(-1, 1, (B, 6))) for _ in range(2))
            if layout == "batch_last":
                q, qd = q.T, qd.T
            f, p = forms.get(form), compiled(arm, form, jnp.float64).prepare()
            fd = batched(lambda a, b: f.forward_dynamics(arm, p, a, b, jnp.zeros_like(a)), f, arm, layout, 2)
            roll = rollout_program(arm, f, layout, STEPS, False, False, 2)
            x0 = jnp.concatenate([q, qd], axis=0 if layout == "batch_last" else 1)
            dt = jnp.asarray(1e-3)
            for metric, fn, args, count in (
                ("forward_dynamics_states_per_s", fd, (q, qd), B),
                ("rollout_steps_per_s", lambda x: roll(p, x, dt)[0], (x0,), B * STEPS),
            ):
                compiled, compile_s, best = compile_and_time(fn, args)
                ynn = compiled.as_text().count('"__ynn_fusion"')
                out.append(
                    dict(
                        form=form,
                        layout=layout,
                        batch=B,
                        metric=metric,
                        value=count / best,
                        compile_s=compile_s,
                        ynn_fusions=ynn,
                    )
                )
                print(json.dumps(out[-1]), flush=True)


def main():
    rows = {}
    for label, flags in (("default", ""), ("-reduce", FLAG)):
        env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + flags).strip())
        env.pop("PJRT_NPROC", None)
        res = subprocess.run([sys.executable, __file__, "--child"], env=env, capture_output=True, text=True, check=True)
        for line in res.stdout.splitlines():
            r = json.loads(line)
            rows.setdefault((r["form"], r["layout"], r["batch"], r["metric"]), {})[label] = r
    print(
        f"jaxlib {__import__('jaxlib').__version__}, {os.cpu_count()} CPUs, load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}\n"
    )
    print(
        "| form | layout | batch | metric | default | YNN fusions | -reduce | ratio | compile s (default / -reduce) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (form, layout, B, metric), r in rows.items():
        d, f = r["default"], r["-reduce"]
        print(
            f"| {form} | {layout} | {B} | {metric} | {d['value']:.3g} | {d['ynn_fusions']} | {f['value']:.3g} | "
            f"{f['value'] / d['value']:.2f}× | {d['compile_s']:.1f} / {f['compile_s']:.1f} |"
        )


if __name__ == "__main__":
    child() if "--child" in sys.argv else main()
