"""dynamo._runtime: the XLA:CPU settings of dynamo's entry points prevent the batched-LAPACK
deadlock (benchmarks/xla_cpu_deadlock.py; on this project's 2-core machines it hangs 3 of 3
times with XLA's default intra-op pool)."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "benchmarks", "xla_cpu_deadlock.py")


def test_entry_point_settings_are_applied():
    # conftest.py calls configure_xla_cpu() like the CLI does
    assert os.environ.get("PJRT_NPROC") == "1"
    assert "--xla_cpu_multi_thread_eigen=false" in os.environ.get("XLA_FLAGS", "")
    assert os.environ.get("JAX_CPU_ENABLE_ASYNC_DISPATCH") == "false"
    assert "--xla_cpu_experimental_ynn_fusion_type=-reduce" in os.environ.get("XLA_FLAGS", "")


def test_configure_respects_user_settings(monkeypatch):
    from dynamo._runtime import configure_xla_cpu

    monkeypatch.setenv("PJRT_NPROC", "4")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true --xla_cpu_experimental_ynn_fusion_type=")
    configure_xla_cpu()
    assert os.environ["PJRT_NPROC"] == "4"
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true --xla_cpu_experimental_ynn_fusion_type="


def test_benchmark_settings_keep_the_default_threading(monkeypatch):
    from dynamo._runtime import configure_xla_cpu

    for name in ("PJRT_NPROC", "JAX_CPU_ENABLE_ASYNC_DISPATCH", "XLA_FLAGS"):
        monkeypatch.delenv(name, raising=False)
    configure_xla_cpu(threading=False)  # what `dynamo bench` does
    assert "PJRT_NPROC" not in os.environ and "JAX_CPU_ENABLE_ASYNC_DISPATCH" not in os.environ
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_experimental_ynn_fusion_type=-reduce"


def test_two_concurrent_batched_solves_finish():
    """Two independent batched LU solves per scan step, in a fresh process with the entry
    points' settings (inherited from this one): it must finish, not wedge at 0 % CPU."""
    try:
        subprocess.run(
            [sys.executable, SCRIPT, "--child"], env=dict(os.environ), timeout=240, check=True, capture_output=True
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the batched-solve program did not finish in 240 s: XLA:CPU deadlock (dynamo/_runtime.py)")


CPU_DEVICES = (
    "from dynamo._runtime import one_cpu_device_per_core; set_it = one_cpu_device_per_core(); "
    "import jax; print(set_it, len(jax.devices()))"
)


@pytest.mark.parametrize(
    "user_setting, expected",
    [
        ({}, f"True {os.cpu_count()}"),  # what `dynamo bench` does: one CPU device per core
        ({"JAX_NUM_CPU_DEVICES": "3"}, "False 3"),  # a user's own setting wins
    ],
)
def test_one_cpu_device_per_core(user_setting, expected):
    env = {k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"}
    env.update(user_setting, JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "-c", CPU_DEVICES], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split("\n")[-2] == expected


def test_one_cpu_device_per_core_is_a_no_op_once_jax_has_started():
    import jax

    from dynamo._runtime import one_cpu_device_per_core

    n = len(jax.devices())
    assert one_cpu_device_per_core() is False and len(jax.devices()) == n
