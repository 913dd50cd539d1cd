"""The tree passes the project's linter and formatter: ``ruff check`` with the rules of
pyproject.toml (pyflakes, pycodestyle's errors, mutable defaults, and SLF001: no module
reads another module's underscore names, the API rule of docs/architecture.md), and
``ruff format --check``."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
TREE = ["dynamo", "tests", "benchmarks", "experiments", "notebooks", "tools"]


def _ruff(*args):
    return subprocess.run([sys.executable, "-m", "ruff", *args], capture_output=True, text=True, cwd=ROOT)


def test_ruff_check():
    out = _ruff("check", "--output-format", "concise", *TREE)
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_format():
    out = _ruff("format", "--check", *TREE)
    assert out.returncode == 0, out.stdout + out.stderr + "\n(run `ruff format` on these files)"


def test_ruff_catches_a_private_access(tmp_path):
    """The rule set really has SLF001 (an empty selection would pass everything)."""
    bad = tmp_path / "bad.py"
    bad.write_text("import dynamo\n\nprint(dynamo._fast)\n")
    out = _ruff("check", "--output-format", "concise", "--config", str(ROOT / "pyproject.toml"), str(bad))
    assert out.returncode == 1 and "SLF001" in out.stdout, out.stdout + out.stderr
