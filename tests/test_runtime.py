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


def test_configure_respects_user_settings(monkeypatch):
    from dynamo._runtime import configure_xla_cpu

    monkeypatch.setenv("PJRT_NPROC", "4")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
    configure_xla_cpu()
    assert os.environ["PJRT_NPROC"] == "4"
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true"


def test_two_concurrent_batched_solves_finish():
    """Two independent batched LU solves per scan step, in a fresh process with the entry
    points' settings (inherited from this one): it must finish, not wedge at 0 % CPU."""
    try:
        subprocess.run([sys.executable, SCRIPT, "--child"], env=dict(os.environ), timeout=240, check=True,
                       capture_output=True)
    except subprocess.TimeoutExpired:
        pytest.fail("the batched-solve program did not finish in 240 s: XLA:CPU deadlock (dynamo/_runtime.py)")
