"""Results folders written atomically.

A run writes into a hidden sibling ``.<name>.incomplete`` folder and renames it to its final
name only when everything is written, so an interrupted run (crash, Ctrl-C, SIGKILL) never
leaves a folder that looks complete; a rerun with the same ``--out`` replaces the stale
incomplete folder and completes the run.

An existing results folder is refused unless ``replace=True`` (``dynamo run --force``): the
new results are still written in the hidden staging folder, and only when the run has
finished is the old folder renamed aside (``.<name>.replaced``), the new one renamed in and
the old one deleted. A run that fails leaves the old folder untouched. Only a folder that
holds ``config.json`` (every ``dynamo run`` results folder does) is replaced, so that a
mistyped ``--out`` cannot delete an unrelated folder.

:func:`require` imports an optional dependency or raises a one-line :class:`DynamoError`
naming the extra that installs it (``pip install 'dynamo[plot]'``).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from typing import Any, Optional

from dynamo.errors import ConfigError

__all__ = ["ResultsDir", "default_out_dir", "to_jsonable", "require", "pyplot", "EXTRAS"]

#: The optional extras of ``pyproject.toml`` and what they are for (the subject of
#: :func:`require`'s message).
from dynamo._core.extras import EXTRAS, require  # noqa: E402,F401  (the one implementation)


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (:func:`require`: the
    ``plot`` extra)."""
    matplotlib = require("matplotlib", "plot")
    matplotlib.use("Agg")
    return require("matplotlib.pyplot", "plot")


def default_out_dir(config_path: str, root: str = "runs") -> str:
    """``runs/<config stem>-<UTC timestamp>``: a new folder for every run."""
    stem = os.path.splitext(os.path.basename(config_path))[0]
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S-%f")
    return os.path.join(root, f"{stem}-{stamp}")


def to_jsonable(obj: Any):
    """Convert numpy/jax scalars and arrays inside ``obj`` to plain Python for JSON."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return np.asarray(obj).tolist()
    return obj


class ResultsDir:
    """Context manager for an atomically published results folder.

    >>> with ResultsDir("runs/x") as res:
    ...     res.write_json("metrics.json", {...}); res.savefig("q.png", fig)
    On a clean exit the folder appears at its final path; on an exception it is removed.
    With ``replace=True`` an existing results folder (one holding ``marker``) is swapped
    out on a clean exit and left untouched on an exception. ``force_option`` names the
    command-line option that sets ``replace`` (for the "already exists" message).
    """

    def __init__(
        self, final: str, replace: bool = False, marker: str = "config.json", force_option: Optional[str] = None
    ):
        self.final = os.path.abspath(final)
        self.replace = False  # True once an existing folder is to be swapped out on exit
        parent = os.path.dirname(self.final)
        if os.path.lexists(self.final):
            if not replace:
                hint = f" or use {force_option} to replace it" if force_option else ""
                raise ConfigError(f"output folder {final} already exists; choose another --out{hint}")
            if os.path.islink(self.final) or not os.path.isdir(self.final):
                raise ConfigError(f"output folder {final} exists and is not a folder; not replacing it")
            if not os.path.isfile(os.path.join(self.final, marker)):
                raise ConfigError(
                    f"output folder {final} is not a dynamo results folder (no {marker}); not replacing it"
                )
            self.replace = True
        try:
            os.makedirs(parent, exist_ok=True)
        except OSError as err:
            raise ConfigError(f"cannot create output folder {parent}: {err.strerror}") from None
        if not os.access(parent, os.W_OK):
            raise ConfigError(f"output folder {parent} is not writable")
        self.staging = os.path.join(parent, f".{os.path.basename(self.final)}.incomplete")
        self.path = self.staging

    def __enter__(self) -> "ResultsDir":
        try:
            if os.path.exists(self.staging):  # left by an interrupted earlier run
                shutil.rmtree(self.staging)
            os.makedirs(self.staging)
            with open(os.path.join(self.staging, "INCOMPLETE"), "w") as f:
                f.write("this run did not finish; rerun the same command to complete it\n")
        except OSError as err:  # e.g. a read-only file system (os.access says yes to root)
            shutil.rmtree(self.staging, ignore_errors=True)
            raise ConfigError(f"output folder {os.path.dirname(self.final)} is not writable: {err.strerror}") from None
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            return False
        os.remove(os.path.join(self.staging, "INCOMPLETE"))
        if self.replace and os.path.lexists(self.final):
            self._swap()
        else:
            os.rename(self.staging, self.final)
        self.path = self.final
        return False

    def _swap(self) -> None:
        """Old folder aside, new one in, old one deleted. If the new one cannot be renamed in,
        the old one is put back and the new one removed (as for a failed run)."""
        aside = os.path.join(os.path.dirname(self.final), f".{os.path.basename(self.final)}.replaced")
        try:
            if os.path.lexists(aside):  # left by a swap that was killed between its renames
                shutil.rmtree(aside)
            os.rename(self.final, aside)
        except BaseException:
            shutil.rmtree(self.staging, ignore_errors=True)
            raise
        try:
            os.rename(self.staging, self.final)
        except BaseException:
            os.rename(aside, self.final)
            shutil.rmtree(self.staging, ignore_errors=True)
            raise
        shutil.rmtree(aside, ignore_errors=True)

    def file(self, name: str) -> str:
        return os.path.join(self.staging, name)

    def write_json(self, name: str, data: Any) -> None:
        with open(self.file(name), "w") as f:
            json.dump(to_jsonable(data), f, indent=2, sort_keys=True)
            f.write("\n")

    def write_text(self, name: str, text: str) -> None:
        with open(self.file(name), "w") as f:
            f.write(text)

    def write_npz(self, name: str, **arrays) -> None:
        """Save ``arrays`` (NumPy or JAX arrays, numbers, lists of strings) as ``name``, an
        uncompressed ``.npz`` (:func:`numpy.savez`; load with ``numpy.load``)."""
        import numpy as np

        if not name.endswith(".npz"):
            raise ValueError(f"write_npz: name must end with .npz, got {name!r}")
        with open(self.file(name), "wb") as f:  # a file object: savez adds no suffix
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})

    def savefig(self, name: str, fig) -> None:
        plt = pyplot()
        # A fixed metadata block keeps PNGs byte-identical between identical runs.
        fig.savefig(self.file(name), dpi=110, metadata={"Software": None})
        plt.close(fig)
