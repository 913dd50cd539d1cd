"""Optional dependencies: the core needs jax, numpy and optax; matplotlib, tqdm and mujoco are
extras, and where one is missing the CLI names the extra to install, in one line."""

import os
import subprocess
import sys
import tomllib

import pytest

from dynamo import cli
from dynamo.errors import DynamoError
from dynamo.experiments._results import pyplot, require

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SMALL = """
experiment = "rollout"
system = "phantom"
batch = 2
[rollout]
dt = 1e-3
steps = 20
save_every = 10
"""


def _missing(monkeypatch, *modules):
    """Make ``import module`` fail as if it were not installed."""
    for m in modules:
        monkeypatch.setitem(sys.modules, m, None)


def test_require_names_the_extra(monkeypatch):
    assert require("json", "plot").__name__ == "json"
    _missing(monkeypatch, "matplotlib")
    with pytest.raises(DynamoError) as err:
        require("matplotlib", "plot")
    assert str(err.value) == "plots need matplotlib: pip install 'dynamo[plot]'"
    with pytest.raises(DynamoError, match=r"^plots need matplotlib: pip install 'dynamo\[plot\]'$"):
        pyplot()
    with pytest.raises(DynamoError, match=r"^MJX baselines need mujoco: pip install 'dynamo\[mjx\]' \(or skip\)$"):
        _missing(monkeypatch, "mujoco", "mujoco.mjx")  # (an earlier test may have imported mujoco.mjx)
        require("mujoco.mjx", "mjx", alternative="skip")


@pytest.mark.parametrize(
    "missing, argv, message",
    [
        ("matplotlib", ["--no-progress"], "plots need matplotlib: pip install 'dynamo[plot]'"),
        ("tqdm", [], "progress bars need tqdm: pip install 'dynamo[progress]' (or pass --no-progress)"),
    ],
)
def test_run_names_the_missing_extra_before_any_work(tmp_path, monkeypatch, capsys, missing, argv, message):
    from dynamo.experiments import rollout

    def never(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(rollout, "run", never)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(SMALL)
    _missing(monkeypatch, missing)
    out = tmp_path / "out"
    assert cli.main(["run", str(cfg), "--out", str(out), *argv]) == 2
    assert capsys.readouterr().err == f"dynamo run: error: {message}\n"
    assert not out.exists() and not list(tmp_path.glob(".*"))


def test_export_mjcf_and_verify_name_the_missing_extra(tmp_path, monkeypatch, capsys):
    _missing(monkeypatch, "mujoco")
    assert cli.main(["export-mjcf", "carm", "-o", str(tmp_path / "carm.xml")]) == 2
    assert capsys.readouterr().err == (
        "dynamo export-mjcf: error: MJCF exports need mujoco: pip install 'dynamo[mujoco]'\n"
    )
    assert not (tmp_path / "carm.xml").exists()
    assert cli.main(["verify", "carm", "--out", str(tmp_path / "v")]) == 2
    assert capsys.readouterr().err == (
        "dynamo verify: error: the carm checks (against MuJoCo) need mujoco: "
        "pip install 'dynamo[mujoco]' (or verify other systems)\n"
    )
    _missing(monkeypatch, "matplotlib")
    assert cli.main(["verify", "phantom", "--out", str(tmp_path / "v")]) == 2
    assert capsys.readouterr().err == (
        "dynamo verify: error: the report's plots need matplotlib: pip install 'dynamo[plot]'\n"
    )
    assert not (tmp_path / "v").exists()


def test_identify_with_the_mujoco_engine_names_the_extra(tmp_path, monkeypatch):
    from dynamo.errors import ConfigError
    from dynamo.experiments import prepare_config

    _missing(monkeypatch, "mujoco")
    with pytest.raises(
        ConfigError,
        match=r"runs with tracking.engine = 'mujoco' need mujoco: "
        r"pip install 'dynamo\[mujoco\]'$",
    ):
        prepare_config(os.path.join(ROOT, "configs", "identify_carm.toml"))


def test_pyproject_extras():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        project = tomllib.load(f)["project"]
    name = lambda req: req.split("[")[0].split("=")[0].split(">")[0].split("<")[0].strip()  # noqa: E731
    assert sorted(map(name, project["dependencies"])) == ["jax", "numpy", "optax"]
    extras = {k: set(map(name, v)) for k, v in project["optional-dependencies"].items()}
    assert extras["mujoco"] == {"mujoco"} and extras["mjx"] == {"mujoco", "mujoco-mjx"}
    assert extras["plot"] == {"matplotlib"} and extras["progress"] == {"tqdm"}
    assert extras["bench"] == {"mujoco", "mujoco-mjx", "pin", "matplotlib"}
    assert extras["closed-form"] == {"sympy"}
    # every feature's extra is in "all"; "docs" builds the site and "test" runs the suite
    optional = set().union(*(v for k, v in extras.items() if k not in ("test", "all", "docs")))
    assert extras["docs"] <= extras["test"]  # the suite builds the site
    assert extras["all"] == optional
    assert optional <= extras["test"]  # `pip install -e ".[test]"` still installs everything the tests use
    assert project["optional-dependencies"]["mujoco"] == ["mujoco==4.0.*"]
    assert set(project["optional-dependencies"]["mjx"]) == {"mujoco==4.0.*", "mujoco-mjx==3.17.*"}


def test_the_core_runs_without_the_extras():
    """`import dynamo` and a rollout need none of matplotlib, tqdm, mujoco, pinocchio."""
    code = (
        "import sys\n"
        "for m in ('matplotlib', 'tqdm', 'mujoco', 'pinocchio'):\n"
        "    sys.modules[m] = None\n"
        "import jax.numpy as jnp\n"
        "import dynamo\n"
        "s = dynamo.systems.load('phantom')\n"
        "tr = dynamo.simulate(s, jnp.zeros(3), jnp.ones(3), dt=1e-3, steps=4)\n"
        "assert tr.q.shape == (5, 3)\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]
