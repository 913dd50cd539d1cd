"""The documentation: the README's examples run, and the site builds with warnings as
errors (a broken link, a missing page or a docstring that names a parameter the signature
lacks fails here)."""

import os
import pathlib
import re
import subprocess
import sys

import numpy as np

import dynamo

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _python_blocks(path):
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)


def test_readme_first_examples_run():
    """The Lagrangian example and the System example run as printed, and what they compute
    is right: M of the cart-pole against its hand-derived closed form."""
    blocks = _python_blocks(ROOT / "README.md")
    scope = {}
    exec(compile(blocks[0], "README.md[0]", "exec"), scope)
    exec(compile(blocks[1], "README.md[1]", "exec"), scope)
    p, th = scope["p"], float(scope["q"][1])
    expected = np.array(
        [[p["M"] + p["m"], p["m"] * p["l"] * np.cos(th)], [p["m"] * p["l"] * np.cos(th), p["m"] * p["l"] ** 2]]
    )
    assert np.asarray(scope["M"]).shape == (100, 2, 2)
    np.testing.assert_allclose(
        np.asarray(dynamo.mass_matrix(scope["L"], scope["q"], scope["qd"], p)), expected, rtol=1e-14
    )
    assert scope["traj"].q.shape == (1001, 2)


def test_readme_robot_example_names_the_api():
    """The robot-file block (it needs the user's files) names functions that exist."""
    block = _python_blocks(ROOT / "README.md")[2]
    from dynamo import identify, systems

    for name in re.findall(r"systems\.(\w+)\(", block):
        assert hasattr(systems, name), name
    for name in re.findall(r"dynamo\.identify\.(\w+)\(", block):
        assert hasattr(identify, name), name
    for name in re.findall(r"panda\.(\w+)\(", block):
        assert hasattr(dynamo.System, name), name


def test_site_builds_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    api = (tmp_path / "site" / "api" / "dynamo.forms" / "index.html").read_text(encoding="utf-8")
    assert "ArticulatedBody" in api and "auto" in api  # the reference is rendered from the docstrings
    nb = (tmp_path / "site" / "notebooks" / "phantom" / "index.html").read_text(encoding="utf-8")
    assert "<img" in nb or "image/png" in nb  # a notebook page carries its outputs (plots)
