"""Repeated-call latency of the public API from plain Python, against JAX's own dispatch
floor measured in the same run (a trivial jitted function called the same way).

    python benchmarks/latency.py [OUT_DIR]

For each System method (PHANToM, C-arm, the 6-DOF arm read from its MJCF file, the UR5 and
the Panda read from the URDF files of ``example-robot-data``) and each
engine function on a user's Lagrangian (the README's cart-pole), at one float64 state:
10 warm-up calls, then the median of 101 timed calls (each blocks on its result; 15 gave
medians that moved by ±30 % between runs on the 2-core machine). Also the
first call of a registered robot in a fresh process with the plan cache warm (the second
of two fresh processes sharing one DYNAMO_PLAN_CACHE folder). Writes ``latency.json`` and
``latency.md`` to OUT_DIR (default ``benchmarks/results/cpu-<date>/latency``).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

FIRST_CALL = """
import time, jax
jax.config.update("jax_enable_x64", True)
t0 = time.perf_counter()
import numpy as np, dynamo
s = dynamo.systems.load({name!r})
q = np.full(s.n_dof, 0.3)
jax.block_until_ready(s.forward_dynamics(q, q, q))
print(time.perf_counter() - t0)
"""


def _median_call(fn, warm=10, reps=101):
    import jax

    for _ in range(warm):
        jax.block_until_ready(fn())
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    date = datetime.date.today().isoformat()
    out = argv[0] if argv else os.path.join(HERE, "results", f"cpu-{date}", "latency")
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import dynamo
    from dynamo.systems import serial_arm

    records = []
    trivial = jax.jit(lambda x: x + 1.0)
    x = np.zeros(3)
    floor = _median_call(lambda: trivial(x))
    records.append(dict(what="jax floor", call="jit(lambda x: x + 1)(x)", seconds=floor))

    def cart_pole(q, qd, p):
        x_, th = q
        xd, thd = qd
        T = (
            0.5 * (p["mc"] + p["mp"]) * xd**2
            + p["mp"] * p["l"] * xd * thd * jnp.cos(th)
            + 0.5 * p["mp"] * p["l"] ** 2 * thd**2
        )
        return T + p["mp"] * 9.81 * p["l"] * jnp.cos(th)

    p = {"mc": 1.0, "mp": 0.3, "l": 0.7}
    q2, qd2 = np.array([0.1, 0.4]), np.array([0.2, -0.3])
    for fn in ("mass_matrix", "coriolis_matrix", "bias", "energy"):
        f = getattr(dynamo, fn)
        records.append(
            dict(
                what="engine on a user L (cart-pole)",
                call=f"dynamo.{fn}(L, q, qd, p)",
                seconds=_median_call(lambda f=f: f(cart_pole, q2, qd2, p)),
            )
        )
    records.append(
        dict(
            what="engine on a user L (cart-pole)",
            call="dynamo.forward_dynamics(L, q, qd, tau, p)",
            seconds=_median_call(lambda: dynamo.forward_dynamics(cart_pole, q2, qd2, q2, p)),
        )
    )

    arm6 = serial_arm.from_mjcf(os.path.join(HERE, "models", "arm6.xml"), name="arm6").system
    robots = [
        ("phantom", dynamo.systems.load("phantom")),
        ("carm", dynamo.systems.load("carm")),
        ("arm6 (MJCF file)", arm6),
    ]
    try:  # URDF robots of example-robot-data, read by dynamo.systems.from_urdf (a RigidTree System)
        import importlib.metadata

        root = importlib.metadata.distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots"
        )
        for label, rel in (
            ("UR5 (URDF file)", "ur_description/urdf/ur5_robot.urdf"),
            ("Panda (URDF file)", "panda_description/urdf/panda.urdf"),
        ):
            robots.append((label, dynamo.systems.from_urdf(str(root / rel))))
    except importlib.metadata.PackageNotFoundError:
        print("note: example-robot-data is not installed: no URDF robots", file=sys.stderr)
    for label, s in robots:
        rng = np.random.default_rng(0)
        q, qd, u = (rng.uniform(-0.5, 0.5, s.n_dof) for _ in range(3))
        calls = {
            "mass_matrix": (q,),
            "bias": (q, qd),
            "gravity": (q,),
            "coriolis_matrix": (q, qd),
            "forward_dynamics": (q, qd, u),
            "inverse_dynamics": (q, qd, u),
            "energy": (q, qd),
        }
        for method, args in calls.items():
            f = getattr(s, method)
            t = _median_call(lambda f=f, args=args: f(*args))
            records.append(
                dict(what=f"System {label}", call=f"{method}{'(q)' if len(args) == 1 else '(...)'}", seconds=t)
            )
        batch = [np.tile(a, (100, 1)) for a in (q, qd, u)]
        t = _median_call(lambda: s.forward_dynamics(*batch))
        records.append(dict(what=f"System {label}", call="forward_dynamics of (100, n)", seconds=t))

    with tempfile.TemporaryDirectory() as cache:
        env = dict(
            os.environ,
            DYNAMO_PLAN_CACHE=cache,
            JAX_PLATFORMS="cpu",
            PYTHONPATH=os.path.dirname(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""),
        )
        for name in ("phantom", "carm"):
            runs = [
                float(
                    subprocess.run(
                        [sys.executable, "-c", FIRST_CALL.format(name=name)],
                        env=env,
                        check=True,
                        capture_output=True,
                        text=True,
                    ).stdout.split()[-1]
                )
                for _ in range(2)
            ]
            records.append(
                dict(
                    what=f"System {name}",
                    call="first forward_dynamics in a fresh process, cold plan cache",
                    seconds=runs[0],
                )
            )
            records.append(
                dict(
                    what=f"System {name}",
                    call="first forward_dynamics in a fresh process, warm plan cache",
                    seconds=runs[1],
                )
            )
    for r in records:
        r["x_floor"] = r["seconds"] / floor
    meta = dict(
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        machine=f"{platform.machine()} x{os.cpu_count()}",
        load_average=os.getloadavg(),
        jax=jax.__version__,
        python=platform.python_version(),
        dtype="float64",
    )
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "latency.json"), "w") as fh:
        json.dump(dict(meta=meta, records=records), fh, indent=1)
    lines = [
        f"Repeated-call latency, {meta['date']}, {meta['machine']}, load {meta['load_average']}, "
        f"jax {meta['jax']}, float64; median of 101 after 10 warm-ups\n",
        "| what | call | per call | × JAX floor |",
        "|---|---|---|---|",
    ]
    for r in records:
        lines.append(f"| {r['what']} | `{r['call']}` | {r['seconds'] * 1e6:.0f} µs | {r['x_floor']:.1f} |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "latency.md"), "w") as fh:
        fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
