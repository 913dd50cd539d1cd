"""A config may name a user's system as "module:attribute" (resolve_system): the module is
imported from sys.path plus the config file's own folder."""

import json
import sys

import numpy as np
import pytest

from dynamo import cli
from dynamo.errors import ConfigError
from dynamo.experiments import prepare_config
from dynamo.experiments._config import resolve_system

MODULE = "my_damped_pendulum"

PENDULUM = """
import jax.numpy as jnp

import dynamo


def lagrangian(q, qd, p):
    return 0.5 * p["m"] * p["l"] ** 2 * qd[0] ** 2 + p["m"] * p["g"] * p["l"] * jnp.cos(q[0])


def damping(q, qd, p):
    return -p["c"] * qd


pendulum = dynamo.System("pendulum", ("phi",), lagrangian, {"m": 1.0, "l": 0.5, "g": 9.81, "c": 0.0},
                         force=damping)


def make_pendulum():
    return pendulum


class Robots:
    arm = pendulum


not_a_system = 3


def returns_three():
    return 3


def raises():
    raise RuntimeError("no robot today")
"""

CONFIG = """
experiment = "rollout"
system = "{system}"
seed = 0
batch = 2

[rollout]
dt = 1e-3
steps = 100
save_every = 10

[initial]
q_low = [0.5]
q_high = [1.0]

[sweep]
"params.c" = [0.0, 0.5]
"""


@pytest.fixture
def folder(tmp_path):
    """tmp_path holding my_damped_pendulum.py (not on sys.path); the module is forgotten after."""
    (tmp_path / f"{MODULE}.py").write_text(PENDULUM)
    (tmp_path / "broken_robot.py").write_text("x = 1 / 0\n")
    (tmp_path / "needs_dep.py").write_text("import no_such_dependency_xyz\n")
    yield tmp_path
    for name in (MODULE, "broken_robot", "needs_dep"):
        sys.modules.pop(name, None)


def _config(folder, system, name="cfg.toml"):
    path = folder / name
    path.write_text(CONFIG.format(system=system))
    return str(path)


def _energy(q, qd, p):
    return 0.5 * p["m"] * p["l"] ** 2 * qd**2 - p["m"] * p["g"] * p["l"] * np.cos(q)


def test_rollout_of_a_user_system_end_to_end(folder):
    out = folder / "out"
    paths_before = list(sys.path)
    assert cli.main(["run", _config(folder, f"{MODULE}:pendulum"), "--out", str(out), "--no-progress"]) == 0
    assert sys.path == paths_before  # the config's folder was on sys.path only while importing
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["system"] == "pendulum" and metrics["n_rollouts"] == 4
    assert json.loads((out / "config.json").read_text())["system"] == f"{MODULE}:pendulum"
    p = {"m": 1.0, "l": 0.5, "g": 9.81}
    with np.load(out / "trajectory.npz") as d:
        assert d["q"].shape == d["qd"].shape == (2, 2, 11, 1)
        q0 = d["q"][0, :, 0, 0]
        assert np.all((0.5 <= q0) & (q0 <= 1.0))
        E = _energy(d["q"][..., 0], d["qd"][..., 0], p)  # (point, rollout, time)
    # c = 0: RK4 conserves the energy; c = 0.5: the damping takes energy out
    assert np.abs(E[0] - E[0][:, :1]).max() < 1e-9 * np.abs(E[0]).max()
    assert np.all(E[1][:, -1] < E[1][:, 0] - 1e-4)
    assert metrics["points"][0]["energy_drift_max"] < 1e-8 < metrics["points"][1]["energy_drift_max"]


@pytest.mark.parametrize("attr", ["pendulum", "make_pendulum", "Robots.arm"])
def test_a_system_a_factory_or_a_nested_attribute(folder, attr):
    _, prepared = prepare_config(_config(folder, f"{MODULE}:{attr}"))
    assert prepared["system"].name == "pendulum" and prepared["system"].q_names == ("phi",)


def test_registered_names_resolve_as_before(folder):
    from dynamo import systems

    assert resolve_system("phantom", str(folder / "any.toml")) is systems.load("phantom")


@pytest.mark.parametrize(
    "system, message",
    [
        ("no_such_module_xyz:robot", "'system': cannot import module 'no_such_module_xyz' (searched sys.path and "),
        (f"{MODULE}:missing", f"'system': module '{MODULE}' has no attribute 'missing'"),
        (
            f"{MODULE}:not_a_system",
            f"'system': {MODULE}:not_a_system must be a dynamo.System or a zero-argument "
            "callable returning one, got int",
        ),
        (f"{MODULE}:returns_three", f"'system': {MODULE}:returns_three() must return a dynamo.System, got int"),
        (f"{MODULE}:raises", f"'system': calling {MODULE}:raises() failed: RuntimeError: no robot today"),
        ("broken_robot:x", "'system': importing module 'broken_robot' failed: ZeroDivisionError: division by zero"),
        (
            "needs_dep:x",
            "'system': importing module 'needs_dep' failed: ModuleNotFoundError: "
            "No module named 'no_such_dependency_xyz'",
        ),
        (":pendulum", "'system' must be 'module:attribute' (e.g. 'my_robot:pendulum'), got ':pendulum'"),
        (f"{MODULE}:", "'system' must be 'module:attribute'"),
        ("my-robot:arm", "'system' must be 'module:attribute'"),
        ("phantomx", "'system': unknown system 'phantomx'; known systems: "),
    ],
)
def test_bad_system_one_line_error_and_no_output(folder, capsys, system, message):
    cfg = _config(folder, system)
    out = folder / "out"
    assert cli.main(["run", cfg, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dynamo run: error: {cfg}: ") and message in err and err.count("\n") == 1, err
    assert not out.exists() and not list(folder.glob(".*incomplete"))
    with pytest.raises(ConfigError):
        prepare_config(cfg)


def test_the_module_comes_from_the_config_folder_not_the_working_directory(folder, tmp_path_factory, monkeypatch):
    """The folder searched is the config file's, whatever the current directory is."""
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    monkeypatch.chdir(elsewhere)
    _, prepared = prepare_config(_config(folder, f"{MODULE}:pendulum"))
    assert prepared["system"].name == "pendulum"
    assert sys.modules[MODULE].__file__ == str(folder / f"{MODULE}.py")
