"""Regenerate each ``notebooks/<name>.ipynb`` from its jupytext script ``<name>.py`` and
execute it, writing the outputs into the committed notebook (what ``make notebooks`` runs;
the documentation site renders them without executing).

    python tools/execute_notebooks.py [NAME ...]     # default: every notebook

The kernels get dynamo's XLA:CPU process settings (``dynamo._runtime.configure_xla_cpu``,
as the CLI and the test suite do). A notebook that fails is not written.
"""

from __future__ import annotations

import glob
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    sys.path.insert(0, ROOT)
    from dynamo._runtime import configure_xla_cpu

    configure_xla_cpu()  # in os.environ, inherited by the kernels
    import jupytext
    import nbclient
    import nbformat

    names = (sys.argv[1:] if argv is None else argv) or sorted(
        os.path.basename(p)[:-3] for p in glob.glob(os.path.join(ROOT, "notebooks", "*.py"))
    )
    for name in names:
        script = os.path.join(ROOT, "notebooks", f"{name}.py")
        if not os.path.exists(script):
            print(f"error: no notebook script {script}", file=sys.stderr)
            return 2
        nb = jupytext.read(script)
        nb.metadata.setdefault("kernelspec", {"name": "python3", "display_name": "Python 3", "language": "python"})
        t0 = time.perf_counter()
        nbclient.NotebookClient(
            nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": os.path.dirname(script)}}
        ).execute()
        nbformat.write(nb, script[:-3] + ".ipynb")
        print(f"{name}: executed in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
