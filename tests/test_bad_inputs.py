"""A catalogue of bad inputs (docs/errors.md): each gives a clear one-line error that names
what was wrong, raised before any work, and leaves no results behind.

API cases check the exception class and message; CLI cases run ``dynamo run`` (in process,
and two of them as a real subprocess) and check exit status 2, a single stderr line without
a traceback, and that neither the results folder nor its ``.NAME.incomplete`` staging folder
exists afterwards. Cases already in tests/test_cli.py (malformed TOML, unknown keys, wrong
types, unequal sweep lists, a file in the way of the output folder, ...) are not repeated.
"""

import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import cli, identify, systems
from dynamo.errors import InputError, ParameterError, UnknownSystemError
from dynamo.systems import flexpar as fp
from dynamo import flexpar_control as fc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PHANTOM = systems.load("phantom")
FLEXPAR = systems.load("flexpar")
CARM = systems.load("carm")


def one_line(err) -> str:
    text = str(err.value)
    assert "\n" not in text and text, text
    return text


# ----------------------------------------------------------------------------- API
API_CASES = [
    # (id, call, error class, message pattern)
    (
        "unknown system",
        lambda: systems.load("robotx"),
        UnknownSystemError,
        r"unknown system 'robotx'; known systems: carm, ",
    ),
    ("system name not a string", lambda: systems.load(3), UnknownSystemError, r"unknown system 3"),
    (
        "batches of different shapes",
        lambda: PHANTOM.bias(jnp.zeros((2, 3)), jnp.zeros((4, 3))),
        InputError,
        r"q, qd must have the same batch shape, got q \(2, 3\), qd \(4, 3\)",
    ),
    (
        "q of the wrong length",
        lambda: FLEXPAR.mass_matrix(jnp.zeros(5)),
        InputError,
        r"q must have shape \(8,\) or \(\.\.\., 8\) .*, got \(5,\)",
    ),
    (
        "q as text",
        lambda: PHANTOM.mass_matrix("0 0 0"),
        InputError,
        r"q must be a numeric array of shape \(\.\.\., 3\), got str .0 0 0.",
    ),
    (
        "complex dtype",
        lambda: PHANTOM.gravity(jnp.array([1j, 0j, 0j])),
        InputError,
        r"q must be a real floating-point array, got dtype complex",
    ),
    (
        "boolean dtype",
        lambda: PHANTOM.energy(jnp.zeros(3), jnp.array([True, False, True])),
        InputError,
        r"qd must be a real floating-point array, got dtype bool",
    ),
    (
        "NaN in q",
        lambda: CARM.mass_matrix(jnp.array([0.1, 0.0, np.nan, 0.0, 0.0, 0.0])),
        InputError,
        r"q contains a non-finite value \(NaN or inf\) at index \[2\]",
    ),
    (
        "inf in qdd",
        lambda: PHANTOM.inverse_dynamics(jnp.zeros(3), jnp.zeros(3), jnp.array([0.0, 0.0, np.inf])),
        InputError,
        r"qdd contains a non-finite value",
    ),
    (
        "input of the generalized-force size for an input-mapped system",
        lambda: FLEXPAR.forward_dynamics(jnp.zeros(8), jnp.zeros(8), jnp.zeros(8)),
        InputError,
        r"u must have shape \(3,\) or \(\.\.\., 3\) .*, got \(8,\)",
    ),
    (
        "missing param",
        lambda: PHANTOM.gravity(jnp.zeros(3), {k: v for k, v in PHANTOM.params.items() if k != "l1"}),
        ParameterError,
        r"params for system 'phantom' miss key\(s\): l1",
    ),
    (
        "extra param",
        lambda: CARM.gravity(jnp.zeros(6), {**CARM.params, "m7": 1.0}),
        ParameterError,
        r"unknown key\(s\): m7",
    ),
    (
        "negative mass",
        lambda: CARM.mass_matrix(jnp.zeros(6), params={**CARM.params, "m3": -2.0}),
        ParameterError,
        r"param 'm3' of system 'carm' must be positive, got -2.0",
    ),
    (
        "negative length",
        lambda: PHANTOM.mass_matrix(jnp.zeros(3), params={**PHANTOM.params, "l2": -0.1}),
        ParameterError,
        r"param 'l2' of system 'phantom' must be positive",
    ),
    (
        "param as text",
        lambda: FLEXPAR.gravity(jnp.zeros(8), {**FLEXPAR.params, "K1": "stiff"}),
        ParameterError,
        r"param 'K1' of system 'flexpar' must be a real number, got 'stiff'",
    ),
    (
        "NaN param",
        lambda: PHANTOM.gravity(jnp.zeros(3), {**PHANTOM.params, "g": float("nan")}),
        ParameterError,
        r"param 'g' of system 'phantom' must be finite",
    ),
    (
        "param with a batch axis in a one-state call",
        lambda: PHANTOM.mass_matrix(jnp.zeros(3), params={**PHANTOM.params, "ma": jnp.array([0.1, 0.2])}),
        ParameterError,
        r"param 'ma' of system 'phantom' must have shape \(\) for one state, got shape \(2,\)",
    ),
    (
        "simulate: dt as text",
        lambda: dynamo.simulate(PHANTOM, jnp.zeros(3), jnp.zeros(3), dt="1e-3", steps=2),
        InputError,
        r"dt must be a positive finite time step in s, got '1e-3'",
    ),
    (
        "simulate: policy returns the wrong shape",
        lambda: dynamo.simulate(PHANTOM, jnp.zeros(3), jnp.zeros(3), dt=1e-3, steps=2, policy=lambda t, x, p: x[:2]),
        InputError,
        r"policy\(t, x, policy_params\) must return the input u of shape \(3,\), got shape \(2,\)",
    ),
    (
        "simulate: policy returns text",
        lambda: dynamo.simulate(FLEXPAR, jnp.zeros(8), jnp.zeros(8), dt=1e-3, steps=2, policy=lambda t, x, p: "up"),
        InputError,
        r"policy\(t, x, policy_params\) must return the input u of shape \(3,\)",
    ),
    (
        "simulate: unknown integrator",
        lambda: dynamo.simulate(PHANTOM, jnp.zeros(3), jnp.zeros(3), dt=1e-3, steps=2, method="euler"),
        InputError,
        r"method must be one of rk4, rk38, midpoint, got 'euler'",
    ),
    (
        "non-positive-definite inertia to the identification API (PHANToM)",
        lambda: PHANTOM.identification.physical_inverse({**PHANTOM.params, "Iczz": 10.0}),
        ParameterError,
        r"phantom segment\(s\) C are not physically realizable",
    ),
    (
        "non-positive-definite inertia to the identification API (C-Arm)",
        lambda: CARM.identification.physical_inverse({**CARM.params, "I2xx": -1.0}),
        ParameterError,
        r"carm links \[2\] are not physically realizable",
    ),
    (
        "identification of a system without an identification spec",
        lambda: identify.true_pi(dynamo.System("bare", ("x",), lambda q, qd, p: 0.5 * qd @ qd, {})),
        ParameterError,
        r"system 'bare' declares no identification parameters",
    ),
    (
        "IK targets with NaN",
        lambda: dynamo.solve_ik(lambda q: jnp.eye(4), jnp.full((1, 4, 4), np.nan), [-1.0], [1.0]),
        InputError,
        r"targets contain NaN or inf",
    ),
]


@pytest.mark.parametrize("call, cls, message", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_bad_input(call, cls, message):
    with pytest.raises(cls, match=message) as err:
        call()
    one_line(err)
    assert isinstance(err.value, dynamo.errors.DynamoError)


def test_catalogue_is_documented():
    """Every case of this module has a row in docs/errors.md."""
    text = open(os.path.join(ROOT, "docs", "errors.md")).read()
    ids = [c[0] for c in API_CASES] + [c[0] for c in CONFIG_CASES] + list(CONTROLLER_IDS)
    missing = [i for i in ids if i not in text]
    assert not missing, missing
    assert len(ids) >= 20


# ------------------------------------------------------------- the flexpar controller
def _leg1_stretched():
    """An assembled configuration with θ3 = 0 (leg 1 stretched: an IK singularity, eq 5.156)."""
    p = FLEXPAR.check_params()
    theta = fp.forward_kinematics(jnp.array([1.8, 2.0, 0.0]), p)
    assert float(jnp.max(jnp.abs(fp.constraints(theta, p)))) < 1e-12
    return p, theta


CONTROLLER_IDS = (
    "singular pose given to the parallel manipulator's controller",
    "unreachable pose given to the parallel manipulator's controller",
    "parallel manipulator that cannot be assembled",
)


def test_singular_pose_to_the_controller():
    p, theta = _leg1_stretched()
    x = fp.task_coordinates(theta, p)
    plant = fp.make_system("correct", fast=True)
    with pytest.raises(fp.SingularityError, match=r"controller pose x = \(.*\) is at the ik_leg1 singularity") as err:
        fc.snap_matrices(plant, jnp.zeros((4, 3)).at[0].set(x), p)
    one_line(err)
    fc.check_pose(fp.task_coordinates(fp.initial_configuration(p), p), p)  # the thesis's start is fine


def test_unreachable_pose_to_the_controller():
    p = FLEXPAR.check_params()
    plant = fp.make_system("correct", fast=True)
    with pytest.raises(InputError, match=r"controller pose x = \(5, 5, 0\) is out of reach") as err:
        fc.snap_matrices(plant, jnp.zeros((4, 3)).at[0].set(jnp.array([5.0, 5.0, 0.0])), p)
    one_line(err)


def test_controller_rejects_a_plant_that_cannot_be_assembled():
    """Short legs 4 and 5 cannot close the loop at the thesis's start: InputError before any
    compilation (forward kinematics alone would silently return an open chain)."""
    with pytest.raises(InputError, match=r"flexpar cannot be assembled .* miss each other at F by") as err:
        fc.simulate_ct(30.0, False, 0.0, params={**fp.PARAMS, "L4": 0.3, "L5": 0.3}, t_stop=0.003)
    one_line(err)


# ------------------------------------------------------------------ configs and the CLI
SMALL = """
experiment = "rollout"
system = "phantom"
seed = 3
batch = 2

[rollout]
dt = 1e-3
steps = 20
save_every = 10

[initial]
qd_max = 0.5
"""

CONFIG_CASES = [
    # (id, config text, --out (None: tmp/out), message on stderr)
    (
        "NaN in a config",
        SMALL.replace("qd_max = 0.5", "qd_max = nan"),
        None,
        "'initial.qd_max' must be a finite number, got nan",
    ),
    (
        "infinity in a sweep",
        SMALL + '[sweep]\n"initial.qd_max" = [0.5, inf]\n',
        None,
        "'sweep.initial.qd_max[1]' must be a finite number, got inf",
    ),
    (
        "negative mass in a config",
        SMALL + "[params]\nmbe = -0.2\n",
        None,
        "param 'mbe' of system 'phantom' must be positive, got -0.2",
    ),
    (
        "negative length in a sweep",
        SMALL + '[sweep]\n"params.l1" = [0.2, -0.2]\n',
        None,
        "param 'l1' of system 'phantom' must be positive, got -0.2 (sweep point 1)",
    ),
    (
        "text among the initial bounds",
        SMALL.replace("qd_max = 0.5", 'qd_max = 0.5\nq_low = ["a", 0, 0]\nq_high = [1, 1, 1]'),
        None,
        "'initial.q_low[0]' must be a number, got 'a'",
    ),
    (
        "initial bounds the wrong way round",
        SMALL.replace("qd_max = 0.5", "qd_max = 0.5\nq_low = [0, 0.5, 0]\nq_high = [1, 0.2, 1]"),
        None,
        "'initial.q_low[1]' = 0.5 exceeds 'initial.q_high[1]' = 0.2",
    ),
    (
        "integer key given a fraction",
        SMALL.replace("steps = 20", "steps = 20.5"),
        None,
        "'rollout.steps' must be an integer, got 20.5",
    ),
    (
        "malformed TOML: unterminated string",
        SMALL.replace('system = "phantom"', 'system = "phantom'),
        None,
        "malformed TOML",
    ),
    (
        "unknown key in another experiment kind",
        'experiment = "flexpar"\n[simulation]\ndtt = 1e-4\n',
        None,
        "unknown key 'simulation.dtt'",
    ),
    (
        "sweep lists of different length (product mode does not need equal lengths, zip does)",
        SMALL + '[sweep]\n"params.mbe" = [0.2, 0.3]\n"params.l1" = [0.2, 0.21, 0.22]\n',
        None,
        "sweep lists must have equal lengths with sweep_mode = 'zip' (params.mbe: 2, params.l1: 3)",
    ),
    (
        "unwritable output folder (a read-only file system)",
        SMALL,
        "/sys/dynamo-test-out",
        "output folder /sys is not writable",
    ),
]


def _write(tmp_path, text):
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    return str(path)


def _nothing_left(tmp_path, out):
    assert not os.path.exists(out), out
    parent = os.path.dirname(out)
    assert not os.path.exists(os.path.join(parent, f".{os.path.basename(out)}.incomplete"))
    assert sorted(os.listdir(tmp_path)) == ["cfg.toml"]


@pytest.mark.parametrize("text, out, message", [c[1:] for c in CONFIG_CASES], ids=[c[0] for c in CONFIG_CASES])
def test_cli_bad_config(tmp_path, capsys, text, out, message):
    cfg = _write(tmp_path, text)
    out = out or str(tmp_path / "out")
    assert cli.main(["run", cfg, "--out", out, "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and captured.err.startswith("dynamo run: error: "), captured.err
    assert message in captured.err, captured.err
    assert "Traceback" not in captured.err + captured.out
    _nothing_left(tmp_path, out)


@pytest.mark.parametrize("case", [0, 10], ids=["NaN in a config", "unwritable output folder"])
def test_cli_subprocess_exit_status_and_one_line(tmp_path, case):
    """The real command: exit status 2, one stderr line, no traceback, nothing written."""
    _, text, out, message = CONFIG_CASES[case]
    cfg = _write(tmp_path, text)
    out = out or str(tmp_path / "out")
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-m", "dynamo.cli", "run", cfg, "--out", out, "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(tmp_path),
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and message in proc.stderr, proc.stderr
    assert proc.stdout == ""
    _nothing_left(tmp_path, out)
