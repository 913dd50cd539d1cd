"""`dynamo verify`: each system's derived dynamics checked against its published closed forms.

A system's checks live in ``dynamo.verification.<system>`` and return
:class:`CheckResult` rows; :func:`run` collects them, :func:`write_report` writes the JSON
report and one plot per system. Everything runs in float64.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
from typing import Dict, List, Optional, Sequence

import numpy as np

from dynamo.errors import UnknownSystemError

__all__ = ["CheckResult", "run", "format_table", "write_report", "verifiable_systems"]

# system name -> module with `checks(n_states, seed) -> list[CheckResult]`
_CHECKS: Dict[str, str] = {
    "phantom": "dynamo.verification.phantom",
    "flexpar": "dynamo.verification.flexpar",
    "carm": "dynamo.verification.carm",
    "continuum": "dynamo.verification.continuum",
}


@dataclasses.dataclass
class CheckResult:
    """One verification row.

    ``errors`` holds the per-sample errors (for the plot); ``max_error`` is their max.
    For an erratum check ``passed`` means the printed form was shown to be wrong by more
    than the tolerance (the disagreement is reproduced and documented).
    """

    system: str
    check: str
    max_error: float
    tolerance: float
    passed: bool
    kind: str = "agreement"  # or "erratum"
    note: str = ""
    errors: Optional[np.ndarray] = dataclasses.field(default=None, repr=False)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("errors")
        d["n_samples"] = None if self.errors is None else int(np.size(self.errors))
        return d


def agreement(system: str, check: str, errors, tolerance: float, note: str = "") -> CheckResult:
    """Row that passes when every error is ≤ tolerance (NaN fails)."""
    errors = np.asarray(errors, dtype=float).ravel()
    worst = float(np.max(errors)) if errors.size else float("nan")
    ok = bool(errors.size) and bool(np.all(np.isfinite(errors))) and worst <= tolerance
    return CheckResult(system, check, worst, tolerance, ok, "agreement", note, errors)


def erratum(system: str, check: str, errors, threshold: float, note: str) -> CheckResult:
    """Row for a printed formula shown wrong: passes when the disagreement exceeds ``threshold``."""
    errors = np.asarray(errors, dtype=float).ravel()
    worst = float(np.max(errors))
    return CheckResult(system, check, worst, threshold, bool(worst > threshold), "erratum", note, errors)


def verifiable_systems() -> tuple:
    return tuple(sorted(_CHECKS))


def run(systems: Optional[Sequence[str]] = None, n_states: int = 1000, seed: int = 0) -> List[CheckResult]:
    """Run the checks of ``systems`` (default: all) in float64 and return the rows."""
    import jax

    jax.config.update("jax_enable_x64", True)
    systems = list(systems) if systems else list(verifiable_systems())
    for name in systems:
        if name not in _CHECKS:
            raise UnknownSystemError(
                f"no verification for system {name!r}; verifiable systems: {', '.join(verifiable_systems())}"
            )
    rows: List[CheckResult] = []
    for name in systems:
        rows.extend(importlib.import_module(_CHECKS[name]).checks(n_states=n_states, seed=seed))
    return rows


def format_table(rows: Sequence[CheckResult]) -> str:
    """Plain-text table: system, check, max error, tolerance, pass/fail."""
    header = ("system", "check", "max error", "tolerance", "result")
    body = []
    for r in rows:
        verdict = ("PASS" if r.passed else "FAIL") + (" (erratum)" if r.kind == "erratum" else "")
        cmp = "> " if r.kind == "erratum" else "<= "
        body.append((r.system, r.check, f"{r.max_error:.3e}", cmp + f"{r.tolerance:.0e}", verdict))
    widths = [max(len(x[i]) for x in [header, *body]) for i in range(len(header))]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    out = [line(header), line(["-" * w for w in widths])] + [line(b) for b in body]
    n_fail = sum(not r.passed for r in rows)
    out.append(f"{len(rows) - n_fail} passed, {n_fail} failed")
    return "\n".join(out)


def write_report(rows: Sequence[CheckResult], out_dir: str) -> List[str]:
    """Write ``report.json`` and ``<system>_errors.png`` under ``out_dir``; return the paths.

    Files are written to temporary names and renamed, so a crash leaves no partial file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    written = []
    report = {"checks": [r.as_dict() for r in rows], "all_passed": all(r.passed for r in rows)}
    path = os.path.join(out_dir, "report.json")
    _atomic_write_text(path, json.dumps(report, indent=2))
    written.append(path)
    for system in sorted({r.system for r in rows}):
        sys_rows = [r for r in rows if r.system == system and r.errors is not None and r.errors.size > 1]
        if not sys_rows:
            continue
        fig, ax = plt.subplots(figsize=(8, 0.45 * len(sys_rows) + 1.5))
        floor = 1e-18
        for i, r in enumerate(sys_rows):
            e = np.clip(r.errors, floor, None)
            ax.scatter(
                np.log10(e),
                np.full(e.shape, i) + np.random.default_rng(i).uniform(-0.25, 0.25, e.shape),
                s=2,
                alpha=0.3,
                color="C1" if r.kind == "erratum" else "C0",
            )
            ax.plot([np.log10(r.tolerance)] * 2, [i - 0.4, i + 0.4], color="k", lw=1.5)
        ax.set_yticks(range(len(sys_rows)), [r.check for r in sys_rows], fontsize=7)
        ax.set_xlabel("log10 error per sample (black bar: tolerance; orange: printed form shown wrong)")
        ax.set_title(f"dynamo verify {system}")
        fig.tight_layout()
        png = os.path.join(out_dir, f"{system}_errors.png")
        tmp = png + ".tmp.png"
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
        os.replace(tmp, png)
        written.append(png)
    return written


def _atomic_write_text(path: str, text: str) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)
