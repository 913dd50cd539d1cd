"""`dynamo bench`: record schema, markdown ratios, plot, and one-line errors on bad input.

Runs the --quick configuration (dynamo, closed form, MuJoCo C, Pinocchio) on the 2-link
generated arm and, for q̈ only, the PHANToM, with a batch of 4, so it stays small.
"""

import json
import os

import pytest

from dynamo import _bench
from dynamo.cli import main


def _run_bench(root, name, argv):
    out = str(root / name)
    assert main(["bench", "--quick", "--batches", "4", "--out", out] + argv) == 0
    with open(os.path.join(out, "bench.json")) as f:
        records = json.load(f)
    with open(os.path.join(out, "bench.md")) as f:
        md = f.read()
    return out, records, md


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """arm2 with every quick pipeline; the PHANToM's q̈ only (its compiles are the slow ones)."""
    root = tmp_path_factory.mktemp("bench")
    out, arm_records, arm_md = _run_bench(root, "arm", ["--systems", "arm2"])
    _, ph_records, ph_md = _run_bench(root, "phantom", ["--systems", "phantom", "--pipelines", "forward_dynamics"])
    return out, arm_records + ph_records, arm_md + ph_md


def test_records_have_the_schema(result):
    _, records, _ = result
    assert records
    for r in records:
        for key in _bench.REQUIRED_KEYS:
            assert key in r, key
        assert r["impl"] in _bench.IMPLS
        assert r["dtype"] in ("float32", "float64")
        assert isinstance(r["batch"], int) and r["batch"] >= 1
        assert isinstance(r["value"], float) and r["value"] > 0
        assert {"jax", "mujoco"} <= set(r["versions"])
    impls = {r["impl"] for r in records}
    assert impls == {"dynamo", "closed_form", "mujoco", "pinocchio"}
    metrics = {r["metric"] for r in records}
    assert {
        "rollout_steps_per_s",
        "forward_dynamics_states_per_s",
        "rollout_compile_s",
        "grad_rollout_s",
        "grad_rollout_peak_bytes",
    } <= metrics
    assert "compilation_cache" in records[0] and records[0]["steps"] == 10
    variants = {(r["system"], r["variant"]) for r in records if r["impl"] == "dynamo"}
    assert {
        ("arm2", "engine"),
        ("arm2", "jacobian"),
        ("arm2", "jacobian_batch_last"),
        ("arm2", "aba"),
        ("arm2", "aba_batch_last"),
        ("phantom", "engine"),
        ("phantom", "linearized"),
    } <= variants


def test_markdown_has_ratios_to_each_baseline(result):
    out, records, md = result
    header = next(line for line in md.splitlines() if line.startswith("| system"))
    for impl in ("closed_form", "mjx", "mujoco", "pinocchio"):
        assert impl in header
    rows = [line for line in md.splitlines() if line.startswith("| arm2 ") or line.startswith("| phantom ")]
    roll_arm = next(r for r in rows if r.startswith("| arm2 ") and "rollout_steps_per_s" in r)
    assert "×)" in roll_arm  # the MuJoCo C ratio
    fd_ph = next(r for r in rows if r.startswith("| phantom ") and "forward_dynamics_states_per_s" in r)
    assert "×)" in fd_ph  # the closed-form ratio
    assert os.path.getsize(os.path.join(out, "rollout_vs_batch.png")) > 1000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--systems", "robotX"], "unknown system 'robotX'"),
        (["--batches", "4,x"], "--batches must be comma-separated"),
        (["--batches", "0"], "--batches must be comma-separated integers"),
        (["--impls", "drake"], "unknown impl 'drake'"),
        (["--dtypes", "float16"], "unknown dtype 'float16'"),
        (["--variants", "fastest"], "unknown variant 'fastest'"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, argv, message):
    out = str(tmp_path / "never")
    assert main(["bench", "--quick", "--out", out] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not os.path.exists(out)


def test_sharded_variants_on_two_cpu_devices(tmp_path):
    """`dynamo bench` itself makes one CPU device per core; here two are forced (this machine
    may have one core) in a fresh process, where the *_sharded variants must be measured."""
    import subprocess
    import sys

    out = str(tmp_path / "sharded")
    env = dict(os.environ, JAX_NUM_CPU_DEVICES="2", JAX_PLATFORMS="cpu")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # 2-device programs: kept out of the run's shared cache
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "dynamo.cli",
            "bench",
            "--quick",
            "--systems",
            "arm2",
            "--impls",
            "dynamo",
            "--variants",
            "aba,aba_sharded,aba_batch_last_sharded",
            "--batches",
            "4",
            "--out",
            out,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    with open(os.path.join(out, "bench.json")) as f:
        records = json.load(f)
    got = {(r["variant"], r["metric"]) for r in records}
    for variant in ("aba_sharded", "aba_batch_last_sharded"):
        for metric in ("forward_dynamics_states_per_s", "rollout_steps_per_s", "rollout_compile_s"):
            assert (variant, metric) in got, (variant, metric)
    assert all(r["devices"] == 2 for r in records if r["variant"].endswith("_sharded"))
