"""Probe of what XLA makes of dynamo's rollout on the device at hand: the optimized HLO of
the RK4 rollout of ``arm6`` (one program per form and layout), with the number of fusions
(kernels) in its loop body, so a GPU run says where the time per step goes.

    python benchmarks/gpu_probe.py OUT_DIR [--batch 16384] [--dtype float32]

Writes ``OUT_DIR/probe_<variant>_<dtype>.hlo.txt`` and prints one line per variant.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def loop_fusions(hlo: str) -> dict:
    """Count kernels per computation: ``fusion`` / ``custom-call`` / other ops at top level
    of each while body (what runs once per step)."""
    bodies = re.findall(r"while\(.*?body=%?([\w.\-]+)", hlo)
    out = {}
    for body in bodies:
        m = re.search(r"\n%?" + re.escape(body) + r" .*?\{\n(.*?)\n\}", hlo, re.S)
        if not m:
            continue
        lines = m.group(1).splitlines()
        out[body] = dict(
            fusions=sum(" fusion(" in ln for ln in lines),
            custom_calls=sum("custom-call(" in ln for ln in lines),
            ops=len(lines),
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--batch", type=int, default=16384)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from dynamo import compiled as compiled_dynamics, forms
    from dynamo._fast import rollout_program
    from dynamo.systems import serial_arm

    here = os.path.dirname(os.path.abspath(__file__))
    with jax.enable_x64(args.dtype == "float64"):
        model = serial_arm.from_mjcf(os.path.join(here, "models", "arm6.xml"), name="arm6")
        rng = np.random.default_rng(0)
        q, qd = (jnp.asarray(rng.uniform(-1, 1, (args.batch, 6)), args.dtype) for _ in range(2))
        for variant, form, layout in (
            ("aba", "aba", "batch_first"),
            ("aba_batch_last", "aba", "batch_last"),
            ("jacobian_batch_last", "jacobian", "batch_last"),
        ):
            p = compiled_dynamics(model, form, args.dtype).prepare()
            x0 = jnp.concatenate([q.T, qd.T], 0) if layout == "batch_last" else jnp.concatenate([q, qd], 1)
            roll = rollout_program(model, forms.get(form), layout, args.steps, False, False, 2)
            fn = lambda pp, x: roll(pp, x, jnp.asarray(1e-3, args.dtype))[0]  # noqa: E731
            t0 = time.perf_counter()
            compiled = jax.jit(fn).lower(p, x0).compile()
            tc = time.perf_counter() - t0
            hlo = compiled.as_text()
            with open(os.path.join(args.out, f"probe_{variant}_{args.dtype}.hlo.txt"), "w") as f:
                f.write(hlo)
            print(
                f"{variant:22s} {args.dtype} B={args.batch} compile {tc:.1f}s loop bodies {loop_fusions(hlo)}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
