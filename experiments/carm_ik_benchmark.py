"""Benchmark: C-Arm inverse kinematics, thesis method vs dynamo.solve_ik (Section 3.3).

    .venv/bin/python experiments/carm_ik_benchmark.py [--subsample K] [--offgrid N] [--skip-thesis]
                                                       [--autodiff] [--repeats R]

Issue #3 target: the batched dynamo solver solves the 15,900 validation points in < 2 s
after compilation, with ≥ 99.9 % success on 10,000 off-grid targets (position error
< 0.01 mm and rotation angle < 1e-5 rad, inside the joint limits).

Prints, per solver and data set, the Table 3.4 / 3.6-style error table, position and
rotation-angle errors, the success rate, and the time of one batched call after
compilation: wall-clock seconds AND process CPU seconds (``resource.getrusage``; the
machine is shared, so wall time depends on the load average, which is printed too), and
the speed-up over the thesis's 0.1 s per solve (Section 3.3).  The dls solver is the
C-Arm configuration of ``dynamo.experiments.carm_ik`` with the geometric Jacobian of the
link frames (``joint_frames``); ``--autodiff`` also runs it with the autodiff Jacobian.
"""

import argparse
import os
import resource
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dynamo.experiments import carm_ik as exp  # noqa: E402
from dynamo.experiments._config import validate  # noqa: E402

#: Section 3.3: "approximately 0.1 seconds" per solve for the thesis's MATLAB code.
THESIS_SECONDS_PER_SOLVE = 0.1


def cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def time_dls(solver, targets, key, repeats):
    """Compile, then ``repeats`` timed calls: (result of the last, [wall s], [cpu s])."""
    T = jnp.asarray(targets)
    solver.warmup(T, key)
    walls, cpus = [], []
    for i in range(repeats):
        c0, t0 = cpu_seconds(), time.perf_counter()
        res = solver(T, jax.random.fold_in(key, i + 1))
        jax.block_until_ready(res.q)
        walls.append(time.perf_counter() - t0)
        cpus.append(cpu_seconds() - c0)
    return res, walls, cpus


def report(label, name, q, targets, cfg, dt, cpu, extra):
    s, _ = exp.error_metrics(q, targets, cfg)
    t = s["table"]
    n = s["n"]
    cpu_txt = f", CPU {cpu:.3f} s" if cpu is not None else ""
    print(
        f"\n== {label} on {name}: {n} targets, wall {dt:.3f} s{cpu_txt} ({dt / n * 1e3:.3f} ms/target), "
        f"load {os.getloadavg()[0]:.1f}"
    )
    print(
        f"   vs thesis ({THESIS_SECONDS_PER_SOLVE} s/solve -> {n * THESIS_SECONDS_PER_SOLVE:.0f} s): "
        f"{n * THESIS_SECONDS_PER_SOLVE / dt:.0f}x faster (wall)"
        + (f", {n * THESIS_SECONDS_PER_SOLVE / cpu:.0f}x (CPU)" if cpu else "")
    )
    print(f"   {'':8s} {'J':>11s} {'pos-only':>14s} {'orient-only':>14s}")
    for row in ("J_max", "J_mean", "J_99.6%"):
        r = t[row]
        print(f"   {row:8s} {r['J']:11.3e} {r['position_only_nm']:11.3e} nm {r['orientation_only_deg']:11.3e} deg")
    print(
        f"   position error [mm]: max {s['position_error_mm']['max']:.3e} mean {s['position_error_mm']['mean']:.3e};"
        f" rotation angle [rad]: max {s['rotation_angle_error_rad']['max']:.3e}"
        f" mean {s['rotation_angle_error_rad']['mean']:.3e}"
    )
    print(
        f"   success (pos < 0.01 mm, rot < 1e-5 rad, in limits): {100 * s['success_rate']:.3f} %"
        f" ({s['failures']} failures); all in joint limits: {s['all_within_joint_limits']}"
    )
    print(f"   {extra}", flush=True)
    return s


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--subsample", type=int, default=1)
    ap.add_argument("--offgrid", type=int, default=10000)
    ap.add_argument("--skip-thesis", action="store_true")
    ap.add_argument("--autodiff", action="store_true", help="also time the autodiff-Jacobian solver")
    ap.add_argument("--repeats", type=int, default=3, help="timed dls calls per data set (best is reported)")
    args = ap.parse_args()
    cfg = validate(
        {"experiment": "carm_ik", "validation": {"subsample": args.subsample, "offgrid_targets": args.offgrid}},
        exp.SCHEMA,
        "<benchmark>",
    )
    data = exp.datasets(cfg)
    print(f"devices: {jax.devices()}  cpus: {os.cpu_count()}  load average: {os.getloadavg()}")
    variants = [("dls (geometric Jacobian)", {})]
    if args.autodiff:
        variants.append(("dls (autodiff Jacobian)", {"jacobian": "autodiff"}))
    key = jax.random.PRNGKey(cfg["seed"])
    for label, overrides in variants:
        solver = exp.make_carm_dls_solver(**{**cfg["dls"], **overrides})
        for name, (targets, _) in data.items():
            res, walls, cpus = time_dls(solver, targets, key, args.repeats)
            i = int(np.argmin(walls))
            extra = (
                f"wall per call {', '.join(f'{w:.3f}' for w in walls)} s; CPU {', '.join(f'{c:.3f}' for c in cpus)} s; "
                f"targets per stage (first pass, restarts): {[r[0] for r in solver.last_rounds]}; "
                f"solver success flag (1e-8 m, 1e-8 rad): {100 * float(np.mean(np.asarray(res.success))):.3f} %"
            )
            report(label, name, np.asarray(res.q), targets, cfg, walls[i], cpus[i], extra)
    if not args.skip_thesis:
        for name, (targets, q_true) in data.items():
            q, dt, extra = exp.solve("thesis", targets, q_true, cfg)
            report("thesis", name, q, targets, cfg, dt, None, extra)


if __name__ == "__main__":
    main()
