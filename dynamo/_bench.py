"""``dynamo bench``: throughput of dynamo's dynamics and rollouts against MJX, MuJoCo C,
Pinocchio and the jitted published closed forms, on the same models in the same run.

Systems: ``arm6`` (``benchmarks/models/arm6.xml``, the 6-DOF arm of the performance
issue's baseline figures), ``arm2`` … ``arm12`` (:func:`dynamo.systems.serial_arm.generate`
with seed 0: one MJCF, so MJX, MuJoCo and Pinocchio run the identical model), ``phantom``
and ``carm`` (dynamo's Lagrangians vs the published closed forms; ``carm`` also vs MJX,
MuJoCo and Pinocchio on its exported MJCF), and the rigid trees read from URDF (issue 26):
``panda`` (Franka Panda, 9 joints incl. the 2 prismatic fingers) and ``allegro`` (Allegro
right hand, 16 joints; read with ``check_inertia=False``: its file violates the triangle
inequality slightly) from the package ``example-robot-data``. For these, MuJoCo, MJX and
Pinocchio read the same URDF themselves (:mod:`dynamo._verify_file`: visuals stripped,
constraints and actuation disabled; for ``allegro`` MuJoCo needs ``balanceinertia="true"``,
so its inertias differ slightly from dynamo's and Pinocchio's: fine for timing); states are
matched by joint name. ``allegro`` is timed with its joint damping and friction loss zeroed
(dynamo's params, MuJoCo's ``dof_damping``; MuJoCo's friction loss is a constraint, disabled;
Pinocchio has neither): the file's 3–10 N m s/rad and its friction loss (dynamo's smooth
``tanh``) on links of about 10 g make explicit RK4 at dt = 1e-3 diverge (|λ dt| far above
RK4's 2.8), in either engine.

Implementations (``impl``) and their ``variant``:
  dynamo       ``engine`` (straightforward autodiff), ``linearized``, ``jacobian`` (vmapped),
               ``jacobian_batch_last`` (structure of arrays), ``aba`` and ``aba_batch_last``
               (articulated-body algorithm; q̈ and rollouts only) — see :mod:`dynamo.fast`;
               ``aba_sharded`` and ``aba_batch_last_sharded``: q̈ and rollouts with the batch
               split over every device (``devices="all"``; ``dynamo bench`` makes one CPU device
               per core), measured where there are several; ``trigonometric`` and
               ``trigonometric_batch_last`` (Lagrangian systems: M and V interpolated exactly
               as trigonometric polynomials, see :mod:`dynamo._core.trigpoly`, every term
               written out), ``trigonometric_compact`` and ``trigonometric_compact_batch_last``
               (the same sums as a few dense products: a program of fixed size);
  closed_form  the published M, C, G, jitted and vmapped; q̈ by the same unrolled Cholesky;
  mjx          ``mjx.forward`` (q̈) and ``mjx.step`` (the model's RK4) vmapped in ``lax.scan``;
  mujoco       ``mujoco.rollout`` with 1 thread and with every core (float64 only; the model's
               integrator set to RK4 and its timestep to ``dt``);
  pinocchio    ``crba``, ``rnea``, ``aba`` called state by state from Python (float64,
               ``state_by_state``, batch 1), and ``aba``/``rnea`` over the whole batch in C++
               (``abaInParallel``/``rneaInParallel`` with a ``ModelPool``: variants
               ``in_parallel_nthread1`` and ``in_parallel_nthread<cores>``, at each batch).

Metrics (``value`` units in the name): ``mass_matrix_states_per_s``, ``bias_states_per_s``,
``coriolis_states_per_s``, ``forward_dynamics_states_per_s``, ``rollout_steps_per_s``
(batch × steps / s), ``<pipeline>_compile_s`` (``jit(...).lower(...).compile()``),
``grad_rollout_s`` and ``grad_rollout_compile_s`` (∂/∂params of a rollout loss) and
``grad_rollout_peak_bytes`` (XLA's temp + argument + output bytes of the compiled gradient),
``trigonometric_plan_s`` and ``trigonometric_coefficients_s`` (the trigonometric form's
one-time setup per system and per parameter set, untimed elsewhere; recorded at batch 1).
Every timed value is the best of repeated runs after one warm-up.
"""

from __future__ import annotations

import copy
import datetime
import functools
import os
import platform
import sys
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from dynamo.errors import InputError

__all__ = ["run", "to_markdown", "plot", "SYSTEMS", "IMPLS", "METRICS", "PIPELINES", "parse_batches", "REQUIRED_KEYS"]

ARM_NAMES = tuple(f"arm{n}" for n in range(2, 13))
TREE_NAMES = ("panda", "allegro")
#: the URDF of each tree system, under example-robot-data's ``robots`` folder
TREE_URDFS = {
    "panda": "panda_description/urdf/panda.urdf",
    "allegro": "allegro_hand_description/urdf/allegro_right_hand.urdf",
}
SYSTEMS = ARM_NAMES + ("phantom", "carm") + TREE_NAMES
#: trees timed with their joint damping and friction loss zeroed, in every implementation: the
#: Allegro file's 3–10 N m s/rad (and its friction loss, smoothed) on links of about 10 g make
#: explicit RK4 at dt = 1e-3 unstable
UNDAMPED = ("allegro",)
IMPLS = ("dynamo", "closed_form", "mjx", "mujoco", "pinocchio")
DTYPES = ("float32", "float64")
METRICS = (
    "mass_matrix_states_per_s",
    "bias_states_per_s",
    "coriolis_states_per_s",
    "forward_dynamics_states_per_s",
    "rollout_steps_per_s",
    "grad_rollout_s",
    "grad_rollout_peak_bytes",
)
VARIANTS = (
    "engine",
    "linearized",
    "jacobian",
    "jacobian_batch_last",
    "aba",
    "aba_batch_last",
    "aba_sharded",
    "aba_batch_last_sharded",
    "trigonometric",
    "trigonometric_batch_last",
    "trigonometric_compact",
    "trigonometric_compact_batch_last",
)
PIPELINES = ("mass_matrix", "bias", "coriolis", "forward_dynamics", "rollout", "grad")
REQUIRED_KEYS = ("device", "system", "impl", "variant", "dtype", "batch", "metric", "value", "versions", "date")
ARM6_XML = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "models", "arm6.xml")
MAX_BATCH = 1 << 20


def parse_batches(text: str) -> List[int]:
    """``"1,64,1024"`` → ``[1, 64, 1024]``; one-line InputError on anything else."""
    try:
        out = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        raise InputError(f"--batches must be comma-separated positive integers, got {text!r}") from None
    if not out or any(b < 1 or b > MAX_BATCH for b in out):
        raise InputError(f"--batches must be comma-separated integers in 1..{MAX_BATCH}, got {text!r}")
    return out


def _check_list(values, allowed, what):
    bad = [v for v in values if v not in allowed]
    if bad:
        raise InputError(f"unknown {what} {', '.join(map(repr, bad))}; known: {', '.join(allowed)}")
    return list(values)


def versions() -> Dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "numpy", "mujoco", "mujoco-mjx", "pin", "dynamo"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            pass
    return out


def device_info() -> Dict[str, str]:
    import jax

    d = jax.devices()[0]
    info = {"device": f"{d.platform}:{getattr(d, 'device_kind', '') or d.platform}"}
    if d.platform == "cpu":
        info["device"] = f"cpu:{platform.processor() or platform.machine()} x{os.cpu_count()}"
        try:
            info["load_average"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
        except OSError:
            pass
    return info


# ---------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------


def _block(x):
    import jax

    return jax.block_until_ready(x)


def _compile(fn, *args):
    """``(compiled, seconds)`` for ``jax.jit(fn)`` at these arguments."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _best(call, min_time: float, min_reps: int = 2) -> float:
    call()  # warm-up
    best, total, reps = np.inf, 0.0, 0
    while reps < min_reps or total < min_time:
        t0 = time.perf_counter()
        call()
        dt = time.perf_counter() - t0
        best, total, reps = min(best, dt), total + dt, reps + 1
    return best


def _peak_bytes(compiled) -> Optional[int]:
    try:
        ma = compiled.memory_analysis()
        return int(ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes)
    except Exception:  # noqa: BLE001  (not every backend reports it)
        return None


# ---------------------------------------------------------------------------
# models
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _arm(name: str):
    from dynamo.systems import serial_arm

    if name == "arm6":
        return serial_arm.from_mjcf(ARM6_XML, name="arm6")
    return serial_arm.generate(int(name[3:]), seed=0)


def _urdf_path(name: str) -> str:
    """The example-robot-data URDF of a tree system (one-line InputError if not installed)."""
    import importlib.metadata as md

    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        raise InputError(
            f"system {name!r} needs the package example-robot-data (pip install example-robot-data)"
        ) from None
    path = str(
        dist.locate_file(os.path.join("cmeel.prefix", "share", "example-robot-data", "robots", TREE_URDFS[name]))
    )
    if not os.path.isfile(path):
        raise InputError(f"system {name!r}: example-robot-data has no {TREE_URDFS[name]}")
    return path


@functools.lru_cache(maxsize=None)
def _tree(name: str):
    from dynamo import systems

    return systems.from_urdf(_urdf_path(name), check_inertia=name != "allegro")


def _bench_params(name, system):
    """The parameters dynamo is timed at: the published ones (None), or those with the joint
    damping and friction loss zeroed (:data:`UNDAMPED`)."""
    if name not in UNDAMPED:
        return None
    return {k: (0.0 if k.endswith(("/damping", "/friction")) else v) for k, v in system.params.items()}


@functools.lru_cache(maxsize=None)
def _mujoco_model(name: str):
    """``(MjModel, note)`` of a system for the MuJoCo and MJX baselines (None where it has no
    MJCF): the arms and ``carm`` from their MJCF; a tree from its URDF as
    :func:`dynamo._verify_file.mujoco_model` reads it (constraints and actuation disabled),
    with ``balanceinertia="true"`` where MuJoCo refuses the file's inertias."""
    import mujoco

    if name in TREE_NAMES:
        from dynamo import _verify_file

        system = _tree(name)
        try:
            return _verify_file.mujoco_model(system), ""
        except InputError as err:
            if "balanceinertia" not in str(err):
                raise
        text = _verify_file.mujoco_urdf(system.chain.source[1]).replace(
            'balanceinertia="false"', 'balanceinertia="true"'
        )
        m = mujoco.MjModel.from_xml_string(text)
        m.opt.gravity[:] = [float(system.params[f"g{a}"]) for a in "xyz"]
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        return m, "balanceinertia"
    mjcf = _model(name)[2]
    return (None, "") if mjcf is None else (mujoco.MjModel.from_xml_string(mjcf), "")


def _mujoco_order(m, name):
    """``(qpos addresses, dof addresses)`` of dynamo's coordinates in MuJoCo's model (by joint
    name for a tree; the identity otherwise)."""
    import mujoco

    if name not in TREE_NAMES:
        return np.arange(m.nq), np.arange(m.nv)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in _tree(name).q_names]
    return np.array([m.jnt_qposadr[i] for i in ids]), np.array([m.jnt_dofadr[i] for i in ids])


def _model(name: str):
    """``(fast model, System, MJCF text or None)``."""
    from dynamo import systems

    if name in TREE_NAMES:
        s = _tree(name)
        return s, s, None
    if name in ARM_NAMES:
        arm = _arm(name)
        return arm, arm.system, arm.mjcf
    s = systems.load(name)
    mjcf = None
    if name == "carm":
        from dynamo import _mjcf

        mjcf = _mjcf.export_mjcf("carm")
    return s, s, mjcf


def _states(system, batch, dtype, seed=0):
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(seed)
    n = system.n_dof
    if system.sample_q is not None:
        q = np.asarray(system.sample_q(jax.random.PRNGKey(seed), (batch,)), float)
    else:
        q = rng.uniform(-1, 1, (batch, n))
    qd = rng.uniform(-1, 1, (batch, n))
    return jnp.asarray(q, dtype), jnp.asarray(qd, dtype)


def _closed_form(name):
    """Per-state ``(M(q, p), bias(q, qd, p))`` transcriptions of the published forms."""
    if name == "phantom":
        from dynamo.published import phantom as pub

        return (
            lambda q, p: pub.mass_matrix(q, p),
            lambda q, qd, p: pub.coriolis_matrix_corrected(q, qd, p) @ qd + pub.gravity_vector(q, p),
        )
    if name == "carm":
        from dynamo.published import carm as pub_carm

        return (
            lambda q, p: pub_carm.mass_matrix_eq2_25(q, p),
            lambda q, qd, p: (
                pub_carm.coriolis_vector_eq2_26(q, qd, p) + pub_carm.gravity_vector_eq2_27(q, p, com_homogeneous=1.0)
            ),
        )
    return None


# ---------------------------------------------------------------------------
# the measurements
# ---------------------------------------------------------------------------


class _Recorder:
    def __init__(self, base, log):
        self.base, self.records, self.log = base, [], log
        self.setup = set()  # one-time setups already recorded

    jsonl: Optional[str] = None

    def add(self, system, impl, variant, dtype, batch, metric, value, **extra):
        if value is None:
            return
        rec = dict(
            self.base,
            system=system,
            impl=impl,
            variant=variant,
            dtype=dtype,
            batch=int(batch),
            metric=metric,
            value=float(value),
            **extra,
        )
        self.records.append(rec)
        if self.jsonl:  # survives a killed run
            import json

            with open(self.jsonl, "a") as f:
                f.write(json.dumps(rec) + "\n")
        self.log(f"  {system:8s} {impl:11s} {variant:20s} {dtype} B={batch:<7d} {metric:32s} {value:.4g}")


def _rk4_rollout(qdd, n, steps, dt):
    """RK4 ``lax.scan`` rollout of ``x (B, 2n)`` under the per-state ``qdd(q, qd)``."""
    import jax
    import jax.numpy as jnp

    from dynamo._core.integrators import explicit_rk_step

    def vf(t, x):
        return jnp.concatenate([x[n:], qdd(x[:n], x[n:])])

    def roll(x0):
        step = jax.vmap(lambda x: explicit_rk_step(vf, jnp.zeros((), x.dtype), x, dt, "rk4"))
        return jax.lax.scan(lambda x, _: (step(x), None), x0, None, length=steps)[0]

    return roll


def _dynamo_variants(name, model):
    from dynamo.systems.serial_arm import SerialArm

    if name in TREE_NAMES:  # rigid trees: the tree algorithms and the Jacobian form (no engine)
        return [
            ("jacobian", "jacobian", "batch_first"),
            ("jacobian_batch_last", "jacobian", "batch_last"),
            ("aba", "aba", "batch_first"),
            ("aba_batch_last", "aba", "batch_last"),
            ("aba_sharded", "aba", "batch_first"),
            ("aba_batch_last_sharded", "aba", "batch_last"),
        ]
    if isinstance(model, SerialArm):
        return [
            ("engine", "engine", "batch_first"),
            ("jacobian", "jacobian", "batch_first"),
            ("jacobian_batch_last", "jacobian", "batch_last"),
            ("aba", "aba", "batch_first"),
            ("aba_batch_last", "aba", "batch_last"),
            ("aba_sharded", "aba", "batch_first"),
            ("aba_batch_last_sharded", "aba", "batch_last"),
        ]
    return [
        ("engine", "engine", "batch_first"),
        ("linearized", "linearized", "batch_first"),
        ("trigonometric", "trigonometric", "batch_first"),
        ("trigonometric_batch_last", "trigonometric", "batch_last"),
        ("trigonometric_compact", "trigonometric_compact", "batch_first"),
        ("trigonometric_compact_batch_last", "trigonometric_compact", "batch_last"),
    ]


def _on_devices(fn, params, *args):
    """``(fn with its batch-first args split over every device and the parameters
    replicated, the arguments placed there)``: the program of
    :func:`dynamo.sharding.shard_batched`, without its host-side padding."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec

    from dynamo._core.sharding import AXIS, batch_mesh, sharded_program

    mesh = batch_mesh("all")
    placed = (jax.device_put(params, NamedSharding(mesh, PartitionSpec())),)
    placed += tuple(jax.device_put(a, NamedSharding(mesh, PartitionSpec(AXIS))) for a in args)
    return sharded_program(fn, mesh, (False,) + (True,) * len(args)), placed


def _bench_dynamo(rec, name, dtype, batches, steps, dt, min_time, grad_batch, grad_steps, pipes, quick):
    import jax
    import jax.numpy as jnp

    from dynamo import forms
    from dynamo._compiled import compiled
    from dynamo._core.fastdyn import UNROLL_MAX
    from dynamo._fast import rollout_program, sharded_forward_dynamics_program, sharded_rollout_program
    from dynamo._forms import PLAN_CACHE_ENV, trig_plan

    model, system, _ = _model(name)
    n_devices = len(jax.devices())
    p_published = {k: jnp.asarray(v, dtype) for k, v in (_bench_params(name, system) or system.params).items()}
    for variant, form_name, layout in _dynamo_variants(name, model):
        if rec.variants and variant not in rec.variants:
            continue
        form = forms.get(form_name)
        dyn = compiled(model, form, dtype)
        if isinstance(form, forms.Trigonometric):
            # one-time setup, outside the timed pipelines: the plan (the structure of M and V,
            # found and checked once per system) and the coefficients at these parameters
            t0 = time.perf_counter()
            plan = trig_plan(model)
            t1 = time.perf_counter()
            _block(dyn.prepare(None).coefficients)
            t2 = time.perf_counter()
            if name not in rec.setup:  # the first use of the plan in this process built it
                rec.add(
                    name,
                    "dynamo",
                    variant,
                    dtype,
                    1,
                    "trigonometric_plan_s",
                    t1 - t0,
                    form=form_name,
                    terms=plan.n_terms,
                    one_time=True,
                    plan_cache=bool(os.environ.get(PLAN_CACHE_ENV)),
                )  # loaded, if kept
            if (name, dtype) not in rec.setup:
                rec.add(
                    name,
                    "dynamo",
                    variant,
                    dtype,
                    1,
                    "trigonometric_coefficients_s",
                    t2 - t1,
                    form=form_name,
                    one_time=True,
                    plan_cache=bool(os.environ.get(PLAN_CACHE_ENV)),
                )
            rec.setup.update({name, (name, dtype)})
        # the parameters (and the trigonometric coefficients) are an argument of each
        # program, as in the System methods: closed over, XLA would fold them in as
        # constants, which is not the program a user's call compiles (nor its speed)
        data = dyn.prepare(_bench_params(name, system))
        sharded = variant.endswith("_sharded")
        if sharded and n_devices == 1:
            if rec.variants:
                rec.log(f"note: {variant} skipped (one device: on a CPU, jax_num_cpu_devices sets one per core)")
            continue
        for B in batches:
            if sharded:  # q̈ and rollouts with the batch split over every device (dynamo.fast's devices=)
                if B % n_devices:
                    continue
                q, qd = _states(system, B, dtype)
                fd = sharded_forward_dynamics_program(model, form, layout)
                roll = sharded_rollout_program(model, form, layout, steps, False, False)
                dt_arr = jnp.asarray(dt, dtype)
                sharded_pipes = {  # the parameters an argument, replicated
                    "forward_dynamics": (_on_devices(fd, data, q, qd, jnp.zeros_like(q)), B),
                    "rollout": (
                        _on_devices(lambda pp, x: roll(pp, x, dt_arr)[0], data, jnp.concatenate([q, qd], axis=1)),
                        B * steps,
                    ),
                }
                for pname, ((fn, args), count) in sharded_pipes.items():
                    if pname not in pipes:
                        continue
                    compiled_fn, tc = _compile(fn, *args)
                    t = _best(lambda: _block(compiled_fn(*args)), min_time)
                    metric = "rollout_steps_per_s" if pname == "rollout" else f"{pname}_states_per_s"
                    extra = dict(form=form_name, layout=layout, devices=n_devices)
                    rec.add(name, "dynamo", variant, dtype, B, metric, count / t, **extra)
                    rec.add(name, "dynamo", variant, dtype, B, f"{pname}_compile_s", tc, **extra)
                continue
            q, qd = _states(system, B, dtype)
            if layout == "batch_last":
                q, qd = q.T, qd.T
            u = jnp.zeros_like(q)
            pipelines = {
                "mass_matrix": (dyn.program("mass_matrix", layout), (q,), B),
                "bias": (dyn.program("bias", layout), (q, qd), B),
                "forward_dynamics": (dyn.program("forward_dynamics", layout), (q, qd, u), B),
            }
            if form == forms.Engine():
                pipelines["coriolis"] = (dyn.program("coriolis_matrix", layout), (q, qd), B)
            roll = rollout_program(model, form, layout, steps, False, False, 2)
            axis = 0 if layout == "batch_last" else 1
            x0 = jnp.concatenate([q, qd], axis=axis)
            pipelines["rollout"] = (lambda pp, x: roll(pp, x, jnp.asarray(dt, dtype))[0], (x0,), B * steps)
            for pname, (fn, args, count) in pipelines.items():
                if pname not in pipes or (not form.gives_mass_matrix and pname in ("mass_matrix", "bias")):
                    continue  # the articulated-body algorithm gives q̈ only
                if (
                    layout == "batch_last"
                    and form_name != "aba"
                    and system.n_dof > UNROLL_MAX
                    and pname in ("forward_dynamics", "rollout")
                ):
                    # q̈ = M⁻¹(τ − b) by fastdyn.solve: unrolled up to UNROLL_MAX, LAPACK (one state) beyond
                    rec.log(
                        f"note: {name} {variant} {pname} skipped (n = {system.n_dof} > {UNROLL_MAX}: "
                        "the batch-last solve is unrolled only up to that)"
                    )
                    continue
                args = (data,) + args
                compiled_fn, tc = _compile(fn, *args)
                t = _best(lambda: _block(compiled_fn(*args)), min_time)
                metric = "rollout_steps_per_s" if pname == "rollout" else f"{pname}_states_per_s"
                rec.add(name, "dynamo", variant, dtype, B, metric, count / t, form=form_name, layout=layout)
                rec.add(name, "dynamo", variant, dtype, B, f"{pname}_compile_s", tc, form=form_name, layout=layout)
        # gradient of a rollout loss with respect to every parameter
        if "grad" not in pipes or sharded or (quick and variant != "jacobian"):
            continue
        if layout == "batch_last" and form_name != "aba" and system.n_dof > UNROLL_MAX:
            continue  # (as above: no batch-last solve beyond UNROLL_MAX)
        q, qd = _states(system, grad_batch, dtype, seed=1)
        if layout == "batch_last":
            q, qd = q.T, qd.T
        x0 = jnp.concatenate([q, qd], axis=0 if layout == "batch_last" else 1)
        roll = rollout_program(model, form, layout, grad_steps, False, False, 2)
        # of the published parameters (the trigonometric form's coefficients in the graph)
        loss = lambda pp: jnp.sum(roll(form.prepare(model, pp), x0, jnp.asarray(dt, dtype))[0] ** 2)  # noqa: E731
        g = jax.grad(loss)
        compiled_fn, tc = _compile(g, p_published)
        t = _best(lambda: _block(compiled_fn(p_published)), min_time, min_reps=1)
        extra = dict(form=form_name, layout=layout, steps=grad_steps)
        rec.add(name, "dynamo", variant, dtype, grad_batch, "grad_rollout_s", t, **extra)
        rec.add(name, "dynamo", variant, dtype, grad_batch, "grad_rollout_compile_s", tc, **extra)
        rec.add(
            name, "dynamo", variant, dtype, grad_batch, "grad_rollout_peak_bytes", _peak_bytes(compiled_fn), **extra
        )


def _bench_closed_form(rec, name, dtype, batches, steps, dt, min_time, pipes):
    import jax
    import jax.numpy as jnp

    from dynamo._core import fastdyn

    forms = _closed_form(name)
    if forms is None:
        return
    M_fn, b_fn = forms
    model, system, _ = _model(name)
    p = {k: jnp.asarray(v, dtype) for k, v in system.params.items()}
    n = system.n_dof
    qdd = lambda pp, a, b: fastdyn.cholesky_solve(M_fn(a, pp), -b_fn(a, b, pp))  # noqa: E731
    for B in batches:
        q, qd = _states(system, B, dtype)
        x0 = jnp.concatenate([q, qd], axis=1)
        pipelines = {  # the parameters are an argument, as for dynamo's pipelines
            "mass_matrix": (lambda pp, a: jax.vmap(lambda a_: M_fn(a_, pp))(a), (q,), B),
            "bias": (lambda pp, a, b: jax.vmap(lambda a_, b_: b_fn(a_, b_, pp))(a, b), (q, qd), B),
            "forward_dynamics": (lambda pp, a, b: jax.vmap(lambda a_, b_: qdd(pp, a_, b_))(a, b), (q, qd), B),
            "rollout": (
                lambda pp, x: _rk4_rollout(lambda a, b: qdd(pp, a, b), n, steps, jnp.asarray(dt, dtype))(x),
                (x0,),
                B * steps,
            ),
        }
        for pname, (fn, args, count) in pipelines.items():
            if pname not in pipes:
                continue
            args = (p,) + args
            compiled, tc = _compile(fn, *args)
            t = _best(lambda: _block(compiled(*args)), min_time)
            metric = "rollout_steps_per_s" if pname == "rollout" else f"{pname}_states_per_s"
            rec.add(name, "closed_form", "published", dtype, B, metric, count / t)
            rec.add(name, "closed_form", "published", dtype, B, f"{pname}_compile_s", tc)


def _bench_mjx(rec, name, dtype, batches, steps, min_time, grad_batch, grad_steps, pipes, quick):
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx

    _, system, _ = _model(name)
    m = _mujoco_model(name)[0]
    if m is None:
        return
    m = copy.copy(m)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    if name in UNDAMPED:
        m.dof_damping[:] = 0.0
    mx = mjx.put_model(m)
    dx0 = mjx.put_data(m, mujoco.MjData(m))
    qadr, dadr = _mujoco_order(m, name)

    def place(q, qd):  # dynamo's coordinates into MuJoCo's, by joint name
        qpos = jnp.broadcast_to(dx0.qpos, (q.shape[0],) + dx0.qpos.shape).at[:, qadr].set(q.astype(dx0.qpos.dtype))
        qvel = jnp.zeros((q.shape[0],) + dx0.qvel.shape, dx0.qvel.dtype).at[:, dadr].set(qd.astype(dx0.qvel.dtype))
        return jax.vmap(lambda a, b: dx0.replace(qpos=a, qvel=b))(qpos, qvel)

    for B in batches:
        q, qd = _states(system, B, dtype)
        dxb = place(q, qd)
        fwd = lambda d: jax.vmap(mjx.forward, in_axes=(None, 0))(mx, d).qacc  # noqa: E731
        roll = lambda d: (
            jax.lax.scan(  # noqa: E731
                lambda d, _: (jax.vmap(mjx.step, in_axes=(None, 0))(mx, d), None), d, None, length=steps
            )[0].qpos
        )
        real = str(dx0.qpos.dtype)
        for pname, fn, count in (("forward_dynamics", fwd, B), ("rollout", roll, B * steps)):
            if pname not in pipes:
                continue
            compiled, tc = _compile(fn, dxb)
            t = _best(lambda: _block(compiled(dxb)), min_time)
            metric = "rollout_steps_per_s" if pname == "rollout" else f"{pname}_states_per_s"
            rec.add(name, "mjx", "rk4", real, B, metric, count / t)
            rec.add(name, "mjx", "rk4", real, B, f"{pname}_compile_s", tc)
    # gradient of the same loss with respect to the body masses
    if "grad" not in pipes or quick:
        return
    q, qd = _states(system, grad_batch, dtype, seed=1)
    dxb = place(q, qd)

    def loss(mass):
        mm = mx.replace(body_mass=mass)
        d = jax.lax.scan(
            lambda d, _: (jax.vmap(mjx.step, in_axes=(None, 0))(mm, d), None), dxb, None, length=grad_steps
        )[0]
        return jnp.sum(d.qpos**2) + jnp.sum(d.qvel**2)

    try:
        compiled, tc = _compile(jax.grad(loss), mx.body_mass)
        t = _best(lambda: _block(compiled(mx.body_mass)), min_time, min_reps=1)
    except Exception as err:  # noqa: BLE001  (MJX gradients are not guaranteed)
        rec.log(f"  {name} mjx gradient skipped: {type(err).__name__}: {str(err).splitlines()[0][:120]}")
        return
    real = str(dx0.qpos.dtype)
    rec.add(name, "mjx", "rk4", real, grad_batch, "grad_rollout_s", t, steps=grad_steps)
    rec.add(name, "mjx", "rk4", real, grad_batch, "grad_rollout_compile_s", tc, steps=grad_steps)
    rec.add(name, "mjx", "rk4", real, grad_batch, "grad_rollout_peak_bytes", _peak_bytes(compiled), steps=grad_steps)


def _bench_mujoco(rec, name, batches, steps, dt, min_time):
    import mujoco
    from mujoco import rollout as mj_rollout

    _, system, _ = _model(name)
    m, note = _mujoco_model(name)
    if m is None:
        return
    m = copy.copy(m)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.timestep = dt
    if name in UNDAMPED:
        m.dof_damping[:] = 0.0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    nstate = mujoco.mj_stateSize(m, spec)
    cores = os.cpu_count() or 1
    qadr, dadr = _mujoco_order(m, name)
    extra = dict(model_note=note) if note else {}
    for B in batches:
        q, qd = (np.asarray(x, float) for x in _states(system, B, "float64"))
        x0 = np.zeros((B, nstate))
        for k in range(B):
            d.qpos[:], d.qvel[:] = m.qpos0, 0.0
            d.qpos[qadr], d.qvel[dadr] = q[k], qd[k]
            mujoco.mj_getState(m, d, x0[k], spec)
        for threads in sorted({1, cores}):
            datas = [mujoco.MjData(m) for _ in range(threads)]
            with mj_rollout.Rollout(nthread=threads) as r:
                call = lambda: r.rollout(m, datas, x0, nstep=steps)  # noqa: E731
                t = _best(call, min_time)
            rec.add(
                name,
                "mujoco",
                f"rollout_nthread{threads}",
                "float64",
                B,
                "rollout_steps_per_s",
                B * steps / t,
                nthread=threads,
                **extra,
            )


def _bench_pinocchio(rec, name, n_states, min_time, pipes, batches=()):
    import pinocchio as pin

    _, system, mjcf = _model(name)
    if name in TREE_NAMES:
        from dynamo import _verify_file

        model = _verify_file.pinocchio_model(system)  # Pinocchio reads the same URDF
    elif mjcf is None:
        return
    elif name in ARM_NAMES:
        model = _arm(name).pinocchio_model()
    else:
        import tempfile

        import mujoco

        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, f"{name}.xml")
            with open(path, "w") as f:
                f.write(mjcf)
            model = pin.buildModelFromMJCF(path)
        model.gravity.linear = np.asarray(mujoco.MjModel.from_xml_string(mjcf).opt.gravity)
    data = model.createData()
    if name in TREE_NAMES:  # dynamo's coordinates in Pinocchio's, by joint name
        ids = [model.getJointId(j) for j in system.q_names]
        qadr = np.array([model.joints[i].idx_q for i in ids])
        vadr = np.array([model.joints[i].idx_v for i in ids])
    else:
        qadr = vadr = np.arange(system.n_dof)

    def states(count):
        a, b = (np.asarray(x, float) for x in _states(system, count, "float64"))
        q, qd = np.zeros((count, model.nq)), np.zeros((count, model.nv))
        q[:, qadr], qd[:, vadr] = a, b
        return q, qd

    q, qd = states(n_states)
    tau = np.zeros(model.nv)
    calls = {
        "mass_matrix": lambda k: pin.crba(model, data, q[k]),
        "bias": lambda k: pin.rnea(model, data, q[k], qd[k], tau),
        "forward_dynamics": lambda k: pin.aba(model, data, q[k], qd[k], tau),
    }
    for pname, f in calls.items():
        if pname not in pipes:
            continue

        def loop(f=f):
            for k in range(n_states):
                f(k)

        t = _best(loop, min_time)
        rec.add(
            name, "pinocchio", "state_by_state", "float64", 1, f"{pname}_states_per_s", n_states / t, states=n_states
        )
    # the whole batch in one call, looped over in C++ (OpenMP threads over a pool of datas)
    parallel = {"forward_dynamics": getattr(pin, "abaInParallel", None), "bias": getattr(pin, "rneaInParallel", None)}
    if not any(parallel.values()) or not hasattr(pin, "ModelPool"):
        return
    cores = os.cpu_count() or 1
    pool = pin.ModelPool(model, cores)
    for B in batches:
        qb, qdb = (np.asfortranarray(x.T) for x in states(B))
        zeros = np.zeros((model.nv, B), order="F")
        out = np.zeros((model.nv, B), order="F")
        for pname, f in parallel.items():
            if pname not in pipes or f is None:
                continue
            for threads in sorted({1, cores}):
                t = _best(lambda: f(threads, pool, qb, qdb, zeros, out), min_time)
                rec.add(
                    name,
                    "pinocchio",
                    f"in_parallel_nthread{threads}",
                    "float64",
                    B,
                    f"{pname}_states_per_s",
                    B / t,
                    nthread=threads,
                )


def run(
    systems: Sequence[str] = ("arm6", "phantom", "carm"),
    impls: Sequence[str] = IMPLS,
    dtypes: Sequence[str] = ("float64",),
    batches: Sequence[int] = (1, 16, 256, 1024),
    steps: int = 200,
    dt: float = 1e-3,
    min_time: float = 0.5,
    grad_batch: int = 64,
    grad_steps: int = 50,
    pinocchio_states: int = 1000,
    cache_dir: Optional[str] = None,
    pipelines: Sequence[str] = PIPELINES,
    quick: bool = False,
    variants: Sequence[str] = (),
    jsonl: Optional[str] = None,
    log=print,
) -> List[dict]:
    """Measure and return the records (a list of dicts with :data:`REQUIRED_KEYS`).

    Missing optional packages (mujoco-mjx, pinocchio) skip that implementation with a note.
    ``cache_dir`` turns on JAX's persistent compilation cache (then ``*_compile_s`` of a
    second run measure cache hits; every record carries ``compilation_cache``).
    """
    import jax

    systems = _check_list(systems, SYSTEMS, "system")
    for name in systems:
        if name in TREE_NAMES:
            _urdf_path(name)  # a one-line error before any work if example-robot-data is missing
    impls = _check_list(impls, IMPLS, "impl")
    dtypes = _check_list(dtypes, DTYPES, "dtype")
    pipes = set(_check_list(pipelines, PIPELINES, "pipeline"))
    batches = [int(b) for b in batches]
    if not batches or any(b < 1 or b > MAX_BATCH for b in batches):
        raise InputError(f"batches must be integers in 1..{MAX_BATCH}, got {batches}")
    for label, v in (
        ("steps", steps),
        ("grad_batch", grad_batch),
        ("grad_steps", grad_steps),
        ("pinocchio_states", pinocchio_states),
    ):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"{label} must be a positive integer, got {v!r}")
    if cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    base = dict(
        device_info(),
        versions=versions(),
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        compilation_cache=bool(cache_dir),
        steps=steps,
        dt=dt,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        pjrt_nproc=os.environ.get("PJRT_NPROC", ""),
    )
    rec = _Recorder(base, log)
    rec.jsonl, rec.variants = jsonl, tuple(variants)
    t_start = time.perf_counter()
    available = set(impls)
    for impl, module in (("mjx", "mujoco.mjx"), ("mujoco", "mujoco"), ("pinocchio", "pinocchio")):
        if impl in available:
            try:
                __import__(module)
            except ImportError:
                log(f"note: {impl} skipped ({module} is not installed)")
                available.discard(impl)
    for name in systems:
        log(f"{name}: (t = {time.perf_counter() - t_start:.0f} s)")
        for dtype in dtypes:
            with jax.enable_x64(dtype == "float64"):
                if "dynamo" in available:
                    _bench_dynamo(rec, name, dtype, batches, steps, dt, min_time, grad_batch, grad_steps, pipes, quick)
                if "closed_form" in available:
                    _bench_closed_form(rec, name, dtype, batches, steps, dt, min_time, pipes)
                if "mjx" in available:
                    _bench_mjx(rec, name, dtype, batches, steps, min_time, grad_batch, grad_steps, pipes, quick)
        with jax.enable_x64(True):
            if "mujoco" in available and "rollout" in pipes:
                _bench_mujoco(rec, name, batches, steps, dt, min_time)
            if "pinocchio" in available:
                _bench_pinocchio(rec, name, pinocchio_states, min_time, pipes, batches)
    return rec.records


# ---------------------------------------------------------------------------
# reports
# ---------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.2e}"


def to_markdown(records: List[dict]) -> str:
    """A markdown table per device: dynamo's best variant against every baseline.

    Throughputs: ratio = dynamo / baseline (> 1: dynamo faster); the baseline at the same
    batch and dtype, or its state-by-state rate (Pinocchio, batch 1). Compile times and
    gradient times: ratio = baseline / dynamo (> 1: dynamo faster), same batch.
    """
    if not records:
        return "_no records_\n"
    lines = []
    baselines = [i for i in IMPLS if i != "dynamo"]
    by_key = {}
    for r in records:
        by_key.setdefault((r["device"], r["system"], r["dtype"], r["batch"], r["metric"], r["impl"]), []).append(r)
    devices = sorted({r["device"] for r in records})
    for device in devices:
        recs = [r for r in records if r["device"] == device]
        lines.append(f"### {device}\n")
        first = recs[0]
        note = f"versions: {', '.join(f'{k} {v}' for k, v in sorted(first['versions'].items()))}; date {first['date']}"
        if "load_average" in first:
            note += f"; load average {first['load_average']}"
        if first.get("xla_flags"):
            note += f"; XLA_FLAGS {first['xla_flags']}"
        lines.append(note + "\n")
        lines.append("| system | dtype | batch | metric | dynamo (best variant) | " + " | ".join(baselines) + " |")
        lines.append("|---" * (5 + len(baselines)) + "|")
        rows = sorted(
            {(r["system"], r["dtype"], r["batch"], r["metric"]) for r in recs if r["impl"] == "dynamo"},
            key=lambda k: (k[0], k[3], k[1], k[2]),
        )
        for system, dtype, batch, metric in rows:
            lower_better = metric.endswith("_s") and not metric.endswith("per_s") or metric.endswith("_bytes")
            mine = by_key[(device, system, dtype, batch, metric, "dynamo")]
            best = (min if lower_better else max)(mine, key=lambda r: r["value"])
            cells = []
            for impl in baselines:
                cand = by_key.get((device, system, dtype, batch, metric, impl))
                if not cand and impl in ("mujoco", "pinocchio"):  # float64 only: the same batch, else
                    cand = by_key.get((device, system, "float64", batch, metric, impl)) or (
                        by_key.get((device, system, "float64", 1, metric, impl)) if impl == "pinocchio" else None
                    )
                if not cand:
                    cells.append("")
                    continue
                ref = (min if lower_better else max)(cand, key=lambda r: r["value"])
                ratio = ref["value"] / best["value"] if lower_better else best["value"] / ref["value"]
                cells.append(f"{_fmt(ref['value'])} ({ratio:.2f}×)")
            lines.append(
                f"| {system} | {dtype} | {batch} | {metric} | {_fmt(best['value'])} ({best['variant']}) | "
                + " | ".join(cells)
                + " |"
            )
        lines.append("")
    lines.append(
        "Ratios: throughputs dynamo/baseline, times and bytes baseline/dynamo — above 1 dynamo is "
        "ahead. MuJoCo C: the faster of 1 thread and all cores; Pinocchio: the faster of its C++ batch loop "
        "(abaInParallel/rneaInParallel, 1 thread or all cores) at the same batch, else state by state "
        "from Python. Both run in float64: a float32 row is set against their float64 figure.\n"
    )
    return "\n".join(lines)


def plot(records: List[dict], path: str, metric: str = "rollout_steps_per_s") -> Optional[str]:
    """Log-log plot of ``metric`` against batch size, one line per (system, impl, variant, dtype).
    ``None`` (no plot) where matplotlib is not installed: the records and tables do not need it."""
    try:
        import matplotlib
    except ImportError:
        return None

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [r for r in records if r["metric"] == metric]
    if not recs:
        return None
    fig, ax = plt.subplots(figsize=(8, 5))
    groups = {}
    for r in recs:
        groups.setdefault((r["system"], r["impl"], r["variant"], r["dtype"]), []).append((r["batch"], r["value"]))
    for (system, impl, variant, dtype), pts in sorted(groups.items()):
        pts.sort()
        ax.plot(
            [p[0] for p in pts],
            [p[1] for p in pts],
            marker="o",
            linestyle="-" if impl == "dynamo" else "--",
            label=f"{system} {impl} {variant} {dtype}",
        )
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("batch size")
    ax.set_ylabel(metric.replace("_", " "))
    ax.set_title(f"{metric} — {recs[0]['device']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: ``--quick``: one small batch, q̈ and rollouts, one gradient (the jacobian form), no MJX (its CPU
#: compile is slow, docs/performance.md#mjx-compile; the GPU run measures it).
QUICK = dict(
    systems=("arm6", "phantom"),
    impls=("dynamo", "closed_form", "mujoco", "pinocchio"),
    batches=(16,),
    steps=10,
    min_time=0.02,
    grad_batch=4,
    grad_steps=5,
    pinocchio_states=50,
    pipelines=("forward_dynamics", "rollout", "grad"),
    quick=True,
)


def main(args) -> int:
    """The ``dynamo bench`` command (arguments parsed in :mod:`dynamo.cli`)."""
    from dynamo.experiments._results import ResultsDir

    kw = dict(QUICK) if args.quick else {}
    if args.systems:
        kw["systems"] = tuple(s.strip() for s in args.systems.split(",") if s.strip())
    if args.batches:
        kw["batches"] = parse_batches(args.batches)
    if args.impls:
        kw["impls"] = tuple(s.strip() for s in args.impls.split(",") if s.strip())
    if args.pipelines:
        kw["pipelines"] = tuple(s.strip() for s in args.pipelines.split(",") if s.strip())
    if args.variants:
        kw["variants"] = tuple(s.strip() for s in args.variants.split(",") if s.strip())
    if args.jsonl:
        kw["jsonl"] = args.jsonl
    if args.dtypes:
        kw["dtypes"] = tuple(s.strip() for s in args.dtypes.split(",") if s.strip())
    for key in ("steps", "grad_batch", "grad_steps"):
        if getattr(args, key) is not None:
            kw[key] = getattr(args, key)
    if args.min_time is not None:
        kw["min_time"] = args.min_time
    # validate everything before any work
    for name in _check_list(kw.get("systems", ("arm6",)), SYSTEMS, "system"):
        if name in TREE_NAMES:
            _urdf_path(name)
    _check_list(kw.get("impls", IMPLS), IMPLS, "impl")
    _check_list(kw.get("dtypes", ("float64",)), DTYPES, "dtype")
    _check_list(kw.get("pipelines", PIPELINES), PIPELINES, "pipeline")
    _check_list(kw.get("variants", ()), VARIANTS, "variant")
    out = args.out or os.path.join("runs", "bench-" + datetime.datetime.now().strftime("%Y%m%dT%H%M%S"))
    with ResultsDir(out) as res:
        records = run(cache_dir=args.cache, log=lambda s: print(s, flush=True), **kw)
        res.write_json("bench.json", records)
        md = to_markdown(records)
        res.write_text("bench.md", md)
        plot(records, res.file("rollout_vs_batch.png"))
        plot(records, res.file("forward_dynamics_vs_batch.png"), metric="forward_dynamics_states_per_s")
    print(md)
    print(f"results: {res.path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    from dynamo.cli import main as cli_main

    sys.exit(cli_main(["bench"] + sys.argv[1:]))
