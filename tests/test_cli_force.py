"""`dynamo run --force`: an existing results folder is replaced only once the new run has
finished (new results staged in `.NAME.incomplete`, old folder renamed aside, new one
renamed in, old one deleted); a failed run leaves the old folder as it was."""

import json
import os
import shutil

import pytest

from dynamo import cli
from dynamo.errors import DynamoError
from dynamo.experiments._results import ResultsDir

CONFIG = """
experiment = "rollout"
system = "phantom"
seed = {seed}
batch = 2

[rollout]
dt = 1e-3
steps = 100
save_every = 10
"""


def _config(tmp_path, seed):
    path = tmp_path / f"seed{seed}.toml"
    path.write_text(CONFIG.format(seed=seed))
    return str(path)


def _snapshot(folder):
    return {p: (folder / p).read_bytes() for p in sorted(os.listdir(folder))}


def _hidden(folder):
    return sorted(p for p in os.listdir(folder) if p.startswith("."))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run (seed 1) to be replaced; each test works on a copy."""
    tmp = tmp_path_factory.mktemp("force")
    out = tmp / "out"
    assert cli.main(["run", _config(tmp, 1), "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture
def old(finished, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    (out / "notes.txt").write_text("only in the old folder")
    return out


def test_force_replaces_a_finished_run(old, tmp_path, capsys):
    cfg = _config(tmp_path, 2)
    assert cli.main(["run", cfg, "--out", str(old), "--force", "--no-progress"]) == 0
    assert capsys.readouterr().out.strip() == f"results: {old}"
    assert not (old / "notes.txt").exists() and not (old / "INCOMPLETE").exists()
    assert "seed = 2" in (old / "config.toml").read_text()
    assert json.loads((old / "config.json").read_text())["seed"] == 2
    assert {"metrics.json", "q.png", "trajectory.npz"} <= set(os.listdir(old))
    assert _hidden(tmp_path) == []  # no staging or set-aside folder is left


@pytest.mark.parametrize("failure, code", [(DynamoError("plots failed"), 2), (KeyboardInterrupt(), 130)])
def test_a_failed_forced_run_leaves_the_old_folder_untouched(old, tmp_path, monkeypatch, capsys, failure, code):
    from dynamo.experiments import rollout

    def fail(*args, **kwargs):
        raise failure

    monkeypatch.setattr(rollout, "_plots", fail)
    before = _snapshot(old)
    assert cli.main(["run", _config(tmp_path, 2), "--out", str(old), "--force", "--no-progress"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("plots failed" in err or "interrupted" in err), err
    assert _snapshot(old) == before
    assert _hidden(tmp_path) == []


def test_force_replaces_only_a_results_folder(tmp_path, capsys):
    """A folder without config.json (not written by `dynamo run`) is never deleted."""
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    assert cli.main(["run", _config(tmp_path, 2), "--out", str(folder), "--force"]) == 2
    err = capsys.readouterr().err
    assert "is not a dynamo results folder (no config.json); not replacing it" in err and err.count("\n") == 1
    assert os.listdir(folder) == ["keep.txt"] and _hidden(tmp_path) == []

    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main(["run", _config(tmp_path, 2), "--out", str(blocker), "--force"]) == 2
    assert "exists and is not a folder; not replacing it" in capsys.readouterr().err
    assert blocker.read_text() == "x"


def test_without_force_the_error_names_the_option(old, tmp_path, capsys):
    before = _snapshot(old)
    assert cli.main(["run", _config(tmp_path, 2), "--out", str(old)]) == 2
    err = capsys.readouterr().err
    assert (
        err
        == f"dynamo run: error: output folder {old} already exists; choose another --out or use --force to replace it\n"
    )
    assert _snapshot(old) == before


def test_results_dir_swap_puts_the_old_folder_back_if_the_new_one_cannot_move_in(tmp_path, monkeypatch):
    old = tmp_path / "r"
    old.mkdir()
    (old / "config.json").write_text("{}")
    (old / "metrics.json").write_text("old")
    real_rename = os.rename

    def rename(src, dst):
        if str(src).endswith(".r.incomplete"):
            raise OSError(5, "Input/output error")
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OSError):
        with ResultsDir(str(old), replace=True) as res:
            res.write_json("metrics.json", {"new": 1})
    assert (old / "metrics.json").read_text() == "old" and sorted(os.listdir(tmp_path)) == ["r"]


def test_results_dir_replace_of_a_missing_folder_is_a_plain_run(tmp_path):
    with ResultsDir(str(tmp_path / "new"), replace=True) as res:
        res.write_text("config.json", "{}")
        res.write_npz("trajectory.npz", t=[0.0, 0.1], names=["a", "b"])
    assert sorted(os.listdir(tmp_path / "new")) == ["config.json", "trajectory.npz"]
    import numpy as np

    with np.load(tmp_path / "new" / "trajectory.npz") as d:  # no pickles: plain arrays and strings
        assert d["t"].tolist() == [0.0, 0.1] and d["names"].tolist() == ["a", "b"]
    with pytest.raises(ValueError, match="must end with .npz"):
        with ResultsDir(str(tmp_path / "other")) as res:
            res.write_npz("trajectory", t=[0.0])
    assert not (tmp_path / "other").exists()
