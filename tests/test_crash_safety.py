"""Reproducible and crash-safe runs of ``dynamo run``, as real subprocesses.

* The same config run twice, in two processes, writes a bit-identical ``metrics.json``
  (the in-process check is tests/test_cli.py::test_run_is_reproducible).
* A run interrupted part-way with SIGINT (Ctrl-C) removes its staging folder and publishes
  nothing; a run killed with SIGKILL leaves only the hidden ``.NAME.incomplete`` folder
  with its ``INCOMPLETE`` marker, never a folder that looks complete; rerunning the same
  command replaces it and completes the run.

The processes share a JAX compilation cache in a temporary folder, so only the first
compiles (the results do not depend on it: the same executable either way). Each signal
is sent once the run has created its staging folder and written the resolved config
into it, i.e. while the experiment itself is running.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CONFIG = """
experiment = "rollout"
system = "phantom"
seed = 11
batch = 2

[rollout]
dt = 1e-4
steps = 2000
save_every = 100

[initial]
qd_max = 1.0

[sweep]
"params.mbe" = [0.2359, 0.3]
"""


def _start(tmp, out):
    env = {
        **os.environ,
        "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
        "JAX_COMPILATION_CACHE_DIR": str(tmp / "jax-cache"),
        "JAX_PLATFORMS": "cpu",
    }
    # the CLI with SIGINT raising KeyboardInterrupt, as in a terminal: a child inherits an
    # ignored SIGINT, and Python then installs no handler. In the full suite the pytest worker
    # had SIGINT ignored by the time this file ran, and the SIGINT'd run completed (exit 0,
    # results published); running this file from a parent that ignores SIGINT reproduces
    # it. (Set in the child's own code rather than a preexec_fn, which forks a threaded process.)
    launcher = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "sys.argv = ['dynamo'] + sys.argv[1:]; runpy.run_module('dynamo.cli', run_name='__main__')"
    )
    return subprocess.Popen(
        [sys.executable, "-c", launcher, "run", str(tmp / "slow.toml"), "--out", str(out), "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=str(tmp),
    )


def _staging(out):
    return out.parent / f".{out.name}.incomplete"


def _wait_until_running(proc, out, timeout=240.0):
    """Until the staging folder holds the resolved config (the experiment's run step has begun)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if (_staging(out) / "config.toml").exists():
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before it could be interrupted: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError("the run never started its results folder")


def _looks_complete(path):
    return path.exists() and (path / "metrics.json").exists() and not (path / "INCOMPLETE").exists()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("crash")
    (tmp / "slow.toml").write_text(CONFIG)
    ref = _start(tmp, tmp / "reference")  # complete run (fills the compilation cache)
    ref_out, ref_err = ref.communicate(timeout=600)
    assert ref.returncode == 0, ref_err
    interrupted, killed = _start(tmp, tmp / "interrupted"), _start(tmp, tmp / "killed")
    _wait_until_running(interrupted, tmp / "interrupted")
    interrupted.send_signal(signal.SIGINT)
    _wait_until_running(killed, tmp / "killed")
    killed.send_signal(signal.SIGKILL)
    int_out, int_err = interrupted.communicate(timeout=600)
    killed.communicate(timeout=600)
    after_kill = {p.name: sorted(os.listdir(p)) for p in tmp.iterdir() if p.name.endswith("killed.incomplete")}
    rerun = _start(tmp, tmp / "killed")  # the same command again
    rerun_out, rerun_err = rerun.communicate(timeout=600)
    return dict(
        tmp=tmp,
        ref=(ref.returncode, ref_out, ref_err),
        interrupted=(interrupted.returncode, int_out, int_err),
        killed=killed.returncode,
        after_kill=after_kill,
        rerun=(rerun.returncode, rerun_out, rerun_err),
    )


def test_sigint_publishes_nothing(runs):
    tmp = runs["tmp"]
    code, _, err = runs["interrupted"]
    assert code == 130 and "interrupted; no results were published" in err, (code, err)
    assert not (tmp / "interrupted").exists() and not _staging(tmp / "interrupted").exists()


def test_sigkill_leaves_only_a_hidden_folder_marked_incomplete(runs):
    assert runs["killed"] == -signal.SIGKILL
    ((name, files),) = runs["after_kill"].items()
    assert name == ".killed.incomplete" and "INCOMPLETE" in files and "config.toml" in files, files


def test_rerun_completes_and_is_bit_identical(runs):
    tmp = runs["tmp"]
    code, out, err = runs["rerun"]
    assert code == 0, err
    assert out.strip() == f"results: {tmp / 'killed'}"
    assert _looks_complete(tmp / "killed") and not _staging(tmp / "killed").exists()
    assert sorted(os.listdir(tmp / "killed")) == sorted(os.listdir(tmp / "reference"))
    # two processes, the same config: the same bytes (seeds come from the config)
    assert (tmp / "killed" / "metrics.json").read_bytes() == (tmp / "reference" / "metrics.json").read_bytes()
    assert (tmp / "killed" / "q.png").read_bytes() == (tmp / "reference" / "q.png").read_bytes()
    metrics = json.loads((tmp / "killed" / "metrics.json").read_text())
    assert metrics["n_rollouts"] == 4 and metrics["energy_drift_max"] < 1e-9
    # nothing else was left behind by the three other runs
    assert sorted(p.name for p in tmp.iterdir() if p.name != "jax-cache") == ["killed", "reference", "slow.toml"]
