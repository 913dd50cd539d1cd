"""Sharded batches (issue 10): on 4 CPU devices the results equal the unsharded ones.

Rollouts (PHANToM: batches of 8, 10, 12, 64 tried when this was written; here a double
pendulum, which compiles quickly) are bit-identical. XLA compiles a
program per batch shape, and for some programs the per-device shape (B/4) is vectorised
differently from B: C-Arm rollouts and the stacked regressor then differ in the last bit
of a few entries (measured: ≤ 2.2e-16 absolute, one ulp), which the regressor case bounds.

XLA fixes the device count when its backend starts, so the 4-device runs happen in a
subprocess with ``--xla_force_host_platform_device_count=4``; this process checks errors.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import sharding
from dynamo.errors import InputError

# The rollout cases use a double pendulum: what is checked is the sharding machinery
# (padding, placement, gathering), and its rollouts compile in a second where the PHANToM's
# take ~15 s each. The regressor case uses the PHANToM (an identification spec).
PENDULUM = textwrap.dedent("""
    import jax.numpy as jnp
    from dynamo import System

    def _pendulum_lagrangian(q, qd, p):
        v2 = qd[0] ** 2 + (qd[0] + qd[1]) ** 2 + 2 * qd[0] * (qd[0] + qd[1]) * jnp.cos(q[1])
        kinetic = 0.5 * p["m1"] * qd[0] ** 2 + 0.5 * p["m2"] * v2  # unit lengths
        height = p["m1"] * jnp.cos(q[0]) + p["m2"] * (jnp.cos(q[0]) + jnp.cos(q[0] + q[1]))
        return kinetic + 9.81 * height

    PENDULUM = System("double_pendulum", ("a", "b"), _pendulum_lagrangian, {"m1": 1.0, "m2": 0.5})
""")

SCRIPT = (
    textwrap.dedent("""
    import json, jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import dynamo
    from dynamo import identify, systems
""")
    + PENDULUM
    + textwrap.dedent("""
    out = {"devices": len(jax.devices())}
    s = PENDULUM
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    q0 = jax.random.uniform(k[0], (10, 2), minval=-1.0, maxval=1.0)  # 10 states: not a multiple of 4 (padded)
    qd0 = jax.random.normal(k[1], (10, 2))
    p = s.check_params()
    scale = 1.0 + 0.1 * jax.random.uniform(k[2], (8,))
    batch_p = {kk: jnp.asarray(v) * jnp.ones(8) for kk, v in p.items()}
    batch_p["m1"] = batch_p["m1"] * scale                # 8 parameter sets: 2 per device

    def same(a, b):
        return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))

    kw = dict(dt=1e-3, steps=20)
    out["states"] = same(dynamo.simulate(s, q0, qd0, **kw), dynamo.simulate(s, q0, qd0, devices="all", **kw))
    out["params"] = same(dynamo.simulate(s, q0[0], qd0[0], params=batch_p, batch_params=True, **kw),
                         dynamo.simulate(s, q0[0], qd0[0], params=batch_p, batch_params=True, devices="all", **kw))
    traj = dynamo.simulate(s, q0[:8], qd0[:8], params=batch_p, batch_params=True,
                           devices=jax.devices()[:2], **kw)
    out["both"] = same(dynamo.simulate(s, q0[:8], qd0[:8], params=batch_p, batch_params=True, **kw), traj)
    out["stays_sharded"] = len(traj.q.sharding.device_set) == 2  # 8 divides over the 2 devices
    ph = systems.load("phantom")
    qp, qdp, qddp = ph.sample_q(k[3], (10,)), jax.random.normal(k[1], (10, 3)), jax.random.normal(k[2], (10, 3))
    Y4 = identify.stacked_regressor(ph, qp, qdp, qddp, devices="all")
    Yj = jax.jit(lambda a, b, c: identify.stacked_regressor(ph, a, b, c))(qp, qdp, qddp)
    out["regressor_ulps"] = float(np.max(np.abs(np.asarray(Yj) - np.asarray(Y4)) / np.spacing(np.abs(np.asarray(Yj)).max())))
    # dynamo.fast.rollout(devices="all") of a rigid chain (aba form), both layouts, with the
    # saved trajectory: 10 states over 4 devices (padded)
    from dynamo import fast
    from dynamo.systems import serial_arm
    arm = serial_arm.generate(2, seed=0)
    qa, qda = q0, qd0
    worst = 0.0
    for layout in ("batch_first", "batch_last"):
        a, b = (qa, qda) if layout == "batch_first" else (qa.T, qda.T)
        ref = fast.rollout(arm, a, b, dt=1e-3, steps=20, layout=layout, save=True)
        got = fast.rollout(arm, a, b, dt=1e-3, steps=20, layout=layout, save=True, devices="all")
        assert all(x.shape == y.shape for x, y in zip(ref, got)), [(x.shape, y.shape) for x, y in zip(ref, got)]
        worst = max(worst, max(float(np.max(np.abs(np.asarray(x) - np.asarray(y)) / np.spacing(np.abs(np.asarray(x)).max())))
                               for x, y in zip(ref, got)))
        u = 0.1 * b
        ref = fast.forward_dynamics(arm, a, b, u, layout=layout)
        got = fast.forward_dynamics(arm, a, b, u, layout=layout, devices="all")
        assert ref.shape == got.shape, (ref.shape, got.shape)
        worst = max(worst, float(np.max(np.abs(np.asarray(ref) - np.asarray(got)) / np.spacing(np.abs(np.asarray(ref)).max()))))
    out["fast_ulps"] = worst
    print("RESULT", json.dumps(out))
""")
)


@pytest.fixture(scope="module")
def four_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env["JAX_PLATFORMS"] = "cpu"
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # programs for 4 devices: kept out of the run's shared cache
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def test_four_cpu_devices(four_devices):
    assert four_devices["devices"] == 4


@pytest.mark.parametrize("case", ["states", "params", "both"])
def test_sharded_rollout_equals_unsharded_exactly(four_devices, case):
    assert four_devices[case] is True


def test_sharded_regressor_equals_unsharded_to_the_last_bit(four_devices):
    # within one unit in the last place of the largest entry (XLA's shape-dependent codegen)
    assert four_devices["regressor_ulps"] <= 1.0


def test_sharded_fast_paths_equal_unsharded(four_devices):
    # dynamo.fast.rollout and forward_dynamics(devices="all"): final states, trajectories and
    # q̈ within one ulp of the largest entry (XLA vectorises the per-device shape B/4
    # differently from B)
    assert four_devices["fast_ulps"] <= 1.0


def test_result_stays_sharded_when_batch_divides(four_devices):
    assert four_devices["stays_sharded"] is True


def test_one_device_and_bad_devices():
    scope = {}
    exec(PENDULUM, scope)
    pendulum = scope["PENDULUM"]
    q0 = jnp.zeros((3, 2)) + 0.3
    a = dynamo.simulate(pendulum, q0, q0 * 0, dt=1e-3, steps=5)
    b = dynamo.simulate(pendulum, q0, q0 * 0, dt=1e-3, steps=5, devices="all")
    np.testing.assert_array_equal(np.asarray(a.q), np.asarray(b.q))
    with pytest.raises(InputError, match="devices must be"):
        dynamo.simulate(pendulum, q0, q0, dt=1e-3, steps=5, devices="gpus")
    with pytest.raises(InputError, match="devices= shards a batch"):
        dynamo.simulate(pendulum, q0[0], q0[0], dt=1e-3, steps=5, devices="all")
    with pytest.raises(InputError, match="non-empty list"):
        sharding.batch_mesh([])
    with pytest.raises(InputError, match="disagree on the batch size"):
        sharding.shard_batched(lambda a, b: a + b, (jnp.ones(3), jnp.ones(4)), (True, True))


def test_fast_rollout_devices_one_device_and_bad_input():
    from dynamo import fast
    from dynamo.systems import serial_arm

    arm = serial_arm.generate(2, seed=0)
    q0 = jnp.full((3, 2), 0.3)
    a = fast.rollout(arm, q0, -q0, dt=1e-3, steps=5)
    b = fast.rollout(arm, q0, -q0, dt=1e-3, steps=5, devices="all")
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(
        np.asarray(fast.forward_dynamics(arm, q0, -q0, q0)),
        np.asarray(fast.forward_dynamics(arm, q0, -q0, q0, devices="all")),
    )
    with pytest.raises(InputError, match="devices= shards a batch"):
        fast.forward_dynamics(arm, q0[0], q0[0], q0[0], devices="all")
    with pytest.raises(InputError, match="devices= shards a batch: give states of shape"):
        fast.rollout(arm, q0[0], q0[0], dt=1e-3, steps=5, devices="all")
    with pytest.raises(InputError, match="devices must be"):
        fast.rollout(arm, q0, q0, dt=1e-3, steps=5, devices="cores")
