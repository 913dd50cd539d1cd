"""The command line, experiment configs and results folders."""

import glob
import json
import os

import pytest

from dynamo import cli
from dynamo.errors import ConfigError
from dynamo.experiments import prepare_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SMALL = """
experiment = "rollout"
system = "phantom"
seed = 3
batch = 2
sweep_mode = "zip"

[rollout]
dt = 1e-3
steps = 200
save_every = 10

[initial]
qd_max = 0.5

[sweep]
"params.mbe" = [0.2359, 0.5]
"initial.qd_max" = [0.5, 1.0]
"""


def write(tmp_path, text, name="cfg.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for word in ("verify", "run", "systems", "examples"):
        assert word in out


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "usage: dynamo" in capsys.readouterr().out


def test_verify_phantom_table_and_report(tmp_path, capsys):
    out = tmp_path / "verify"
    assert cli.main(["verify", "phantom", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "system" in text and "tolerance" in text and "0 failed" in text
    report = json.loads((out / "report.json").read_text())
    assert report["all_passed"] and len(report["checks"]) >= 15
    assert all(c["n_samples"] for c in report["checks"])
    assert (out / "phantom_errors.png").stat().st_size > 10_000


def test_verify_unknown_system(capsys):
    assert cli.main(["verify", "robotx"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no verification for system 'robotx'" in err


def test_systems_lists_phantom(capsys):
    assert cli.main(["systems"]) == 0
    assert "phantom" in capsys.readouterr().out


@pytest.mark.parametrize("path", sorted(glob.glob(os.path.join(ROOT, "configs", "*.toml"))))
def test_shipped_configs_validate(path):
    module, prepared = prepare_config(path)
    assert prepared["config"]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    cfg = write(tmp, SMALL)
    out = tmp / "out"
    assert cli.main(["run", cfg, "--out", str(out), "--no-progress"]) == 0
    return tmp, cfg, out


def test_run_writes_complete_results(small_run):
    tmp, _, out = small_run
    assert sorted(os.listdir(out)) == [
        "config.json",
        "config.toml",
        "energy_drift.png",
        "metrics.json",
        "q.png",
        "trajectory.npz",
    ]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_rollouts"] == 4  # 2 sweep points (zip) x batch 2, one vmapped batch
    assert [p["values"] for p in metrics["points"]] == [
        {"params.mbe": 0.2359, "initial.qd_max": 0.5},
        {"params.mbe": 0.5, "initial.qd_max": 1.0},
    ]
    # RK4 at dt = 1 ms over 0.2 s conserves energy to ~1e-10 of the kinetic energy scale
    assert metrics["energy_drift_max"] < 1e-8
    resolved = json.loads((out / "config.json").read_text())
    assert resolved["rollout"]["save_every"] == 10 and resolved["output"]["plot_rollouts"] == 4
    assert not [p for p in os.listdir(tmp) if p.endswith(".incomplete")]


def test_run_is_reproducible(small_run):
    tmp, cfg, out = small_run
    out2 = tmp / "out2"
    assert cli.main(["run", cfg, "--out", str(out2), "--no-progress"]) == 0
    assert (out / "metrics.json").read_bytes() == (out2 / "metrics.json").read_bytes()
    assert (out / "q.png").read_bytes() == (out2 / "q.png").read_bytes()
    assert (out / "trajectory.npz").read_bytes() == (out2 / "trajectory.npz").read_bytes()


def test_run_keeps_the_trajectories(small_run):
    """trajectory.npz: t (T,), q, qd, u (P, B, T, n) with the sweep point axis first, and the
    energy drift the metrics summarize."""
    import numpy as np

    _, _, out = small_run
    with np.load(out / "trajectory.npz") as d:
        assert set(d.files) == {"t", "q", "qd", "u", "energy_drift", "sweep_keys", "sweep_values"}
        T = 200 // 10 + 1
        assert d["t"].shape == (T,) and d["t"][-1] == pytest.approx(0.2)
        for k in ("q", "qd", "u"):
            assert d[k].shape == (2, 2, T, 3) and d[k].dtype == np.float64
        assert d["energy_drift"].shape == (2, 2, T)
        assert list(d["sweep_keys"]) == ["params.mbe", "initial.qd_max"]
        np.testing.assert_array_equal(d["sweep_values"], [[0.2359, 0.5], [0.5, 1.0]])
        # common random numbers: both points start at the same q0, q̇0 scaled by qd_max
        np.testing.assert_array_equal(d["q"][0, :, 0], d["q"][1, :, 0])
        np.testing.assert_allclose(d["qd"][1, :, 0], 2.0 * d["qd"][0, :, 0], rtol=1e-15)
        metrics = json.loads((out / "metrics.json").read_text())
        assert float(d["energy_drift"].max()) == metrics["energy_drift_max"]
        assert [float(d["energy_drift"][i].max()) for i in range(2)] == [
            p["energy_drift_max"] for p in metrics["points"]
        ]


def test_refuses_to_overwrite(small_run, capsys):
    _, cfg, out = small_run
    assert cli.main(["run", cfg, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "use --force to replace it" in err and err.count("\n") == 1


BAD_CONFIGS = [
    (SMALL.replace("batch = 2", "batch = 2\nbatchsize = 3"), "unknown key 'batchsize'"),
    (SMALL.replace("steps = 200", "steps = 200\nstep = 1"), "unknown key 'rollout.step'"),
    (SMALL.replace("batch = 2", 'batch = "two"'), "'batch' must be an integer, got 'two'"),
    (SMALL.replace("dt = 1e-3", "dt = -1e-3"), "'rollout.dt' must be positive"),
    (SMALL.replace("dt = 1e-3\n", ""), "missing required key 'rollout.dt'"),
    (SMALL.replace('system = "phantom"', 'system = "phantomx"'), "unknown system 'phantomx'"),
    (SMALL.replace("[initial]", "[params]\nmass = 1.0\n[initial]"), "unknown key 'params.mass'"),
    (SMALL.replace("[0.5, 1.0]", "[0.5, 1.0, 2.0]"), "sweep lists must have equal lengths"),
    (SMALL.replace('"params.mbe"', '"rollout.dt"'), "cannot sweep 'sweep.rollout.dt'"),
    (SMALL.replace('experiment = "rollout"', 'experiment = "dance"'), "'experiment' must be one of"),
    (SMALL.replace("[rollout]", "[rollout"), "malformed TOML"),
    (SMALL.replace("save_every = 10", "save_every = 7"), "'rollout.save_every' must divide"),
]


@pytest.mark.parametrize("text,message", BAD_CONFIGS)
def test_bad_config_one_line_error_and_no_output(tmp_path, capsys, text, message):
    cfg = write(tmp_path, text)
    out = tmp_path / "out"
    assert cli.main(["run", cfg, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert cfg in err or "unknown system" in err or "already" in err
    assert not out.exists() and not list(tmp_path.glob(".*incomplete"))


def test_missing_config_file(tmp_path, capsys):
    assert cli.main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "config file not found" in capsys.readouterr().err


def test_unwritable_output(tmp_path, capsys):
    cfg = write(tmp_path, SMALL)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main(["run", cfg, "--out", str(blocker / "sub")]) == 2
    assert "cannot create output folder" in capsys.readouterr().err


def test_interrupted_run_leaves_nothing_that_looks_complete(tmp_path, monkeypatch, capsys):
    """A crash mid-run removes the staging folder; the final folder never appears."""
    from dynamo.experiments import rollout

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rollout, "_plots", crash)
    cfg = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert cli.main(["run", cfg, "--out", str(out), "--no-progress"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".*incomplete"))


def test_stale_incomplete_folder_is_replaced(tmp_path, small_run):
    """A folder left by a killed run (hidden, marked INCOMPLETE) is replaced on rerun."""
    _, cfg, _ = small_run
    out = tmp_path / "out"
    stale = tmp_path / ".out.incomplete"
    stale.mkdir()
    (stale / "INCOMPLETE").write_text("killed")
    (stale / "metrics.json").write_text("{half")
    assert cli.main(["run", cfg, "--out", str(out), "--no-progress"]) == 0
    assert not stale.exists() and json.loads((out / "metrics.json").read_text())["n_rollouts"] == 4


def test_config_error_type():
    with pytest.raises(ConfigError):
        prepare_config(os.path.join(ROOT, "README.md"))


def test_run_and_verify_keep_plans_in_the_user_cache_by_default(tmp_path, monkeypatch, capsys):
    """`dynamo run` / `dynamo verify` default DYNAMO_PLAN_CACHE to
    $XDG_CACHE_HOME/dynamo/trig-plans; a folder already set is kept; other commands set none."""
    from dynamo import fast

    monkeypatch.delenv(fast.PLAN_CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cli.main(["systems"]) == 0
    assert fast.PLAN_CACHE_ENV not in os.environ
    assert cli.main(["run", str(tmp_path / "missing.toml")]) == 2  # fails after the default is set
    assert os.environ[fast.PLAN_CACHE_ENV] == os.path.join(str(tmp_path), "dynamo", "trig-plans")
    monkeypatch.setenv(fast.PLAN_CACHE_ENV, str(tmp_path / "mine"))
    assert cli.main(["verify", "no_such_system"]) != 0
    assert os.environ[fast.PLAN_CACHE_ENV] == str(tmp_path / "mine")
