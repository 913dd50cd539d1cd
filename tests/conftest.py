"""Test configuration: float64 everywhere (verification standard), shared fixtures."""

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")

# One persistent compilation cache per test run, fresh each run, shared through the
# environment by the xdist workers, the notebook kernels and the CLI subprocesses: the same
# program (e.g. a verification batch) compiled in one of them is loaded by the others.
# Compilation dominates the suite's time. A run given JAX_COMPILATION_CACHE_DIR uses that.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="dynamo-test-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)  # by the process that made it

# Trigonometric plans likewise (dynamo.fast.PLAN_CACHE_ENV): found once per run, loaded by
# the other processes; fresh each run, and never the user's ~/.cache.
if "DYNAMO_PLAN_CACHE" not in os.environ:
    _plans = tempfile.mkdtemp(prefix="dynamo-test-plans-")
    os.environ["DYNAMO_PLAN_CACHE"] = _plans
    atexit.register(shutil.rmtree, _plans, ignore_errors=True)

# The suite's time is mostly XLA compiling (LLVM optimizing machine code for programs that
# then run for milliseconds). LLVM's -O0 leaves the XLA program, its fusions and its
# floating-point semantics as they are and only skips machine-code optimization, so the
# suite compiles faster (docs/runtime.md#test-suite-compile-level). Inherited by the notebook
# kernels and CLI subprocesses; DYNAMO_TEST_XLA_OPTIMIZE=1 (or a level in XLA_FLAGS) keeps
# XLA's default.
if os.environ.get("DYNAMO_TEST_XLA_OPTIMIZE") != "1" and "xla_backend_optimization_level" not in os.environ.get(
    "XLA_FLAGS", ""
):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

from dynamo._runtime import configure_xla_cpu  # noqa: E402

configure_xla_cpu()  # XLA:CPU deadlock workarounds (dynamo/_runtime.py), before the backend starts

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Hypothesis profiles (tests/test_properties.py): "ci" is the default (few examples,
# reproducible); `pytest --hypothesis-profile=thorough` runs many more examples and the
# order-2 gradient checks.
settings.register_profile("ci", max_examples=8, deadline=None, derandomize=True, database=None)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def phantom():
    from dynamo import systems

    return systems.load("phantom")


# -- parallel runs (`make test`: pytest -n 2 --dist loadgroup) ------------------------------
# Each file is one unit of work (its module-scoped fixtures and compiled programs are built
# once), except that files sharing tests/_dynamics_kit.py's compiled programs go to the same
# worker. Files are queued heaviest first (by run time, docs/runtime.md#test-file-order) so
# the two workers finish together.
_SHARED_GROUPS = {
    "test_properties.py": "dynamics_kit",
    "test_edge_cases.py": "dynamics_kit",
    "test_cli.py": "phantom_verification",
    "test_phantom.py": "phantom_verification",
}
_HEAVY_FIRST = (
    "test_properties.py",
    "test_edge_cases.py",
    "test_notebooks.py",
    "test_identify.py",
    "test_identify_carm.py",
    "test_sharding.py",
    "test_identify_continuum.py",
    "test_flexpar.py",
    "test_identify_flexpar.py",
    "test_crash_safety.py",
    "test_tune.py",
    "test_continuum.py",
    "test_cli.py",
    "test_fast.py",
    "test_bench.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(_HEAVY_FIRST)}

    def file_of(item):
        return item.nodeid.split("::", 1)[0].rsplit("/", 1)[-1]

    for item in items:
        name = file_of(item)
        item.add_marker(pytest.mark.xdist_group(_SHARED_GROUPS.get(name, name)))
    items.sort(key=lambda item: rank.get(file_of(item), len(rank)))  # stable: order within a file kept


# -- memory maps of compiled programs -------------------------------------------------------
# XLA:CPU maps each compiled program's code and data as separate memory regions (about 3
# per object, ~6 per program), freed only when the program is. A worker that runs a few
# hundred tests accumulates tens of thousands of them; at the kernel's vm.max_map_count
# (65530 by default) the next mmap fails inside LLVM and the worker dies with a fatal
# signal (the CI crash that showed it: docs/runtime.md#memory-maps). So once a
# worker holds more than _MAP_LIMIT regions, drop every compiled program between tests
# (jax.clear_caches frees them even while the jitted functions live on; the persistent
# compilation cache makes the few recompilations cheap).
_MAPS = "/proc/self/maps"


def _default_map_limit() -> int:
    """Under half the kernel's per-process limit: the count is checked between tests only, and
    one test can map thousands of regions more."""
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            return max(30000, int(f.read()) * 45 // 100)
    except (OSError, ValueError):
        return 30000


_MAP_LIMIT = int(os.environ.get("DYNAMO_TEST_MAP_LIMIT", _default_map_limit()))


def _map_count() -> int:
    try:
        with open(_MAPS, "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux: no such limit to guard
        return 0


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    yield
    if _map_count() > _MAP_LIMIT:
        import gc

        jax.clear_caches()
        gc.collect()


# -- where the suite's time goes (opt-in) ---------------------------------------------------
# DYNAMO_TEST_COMPILE_LOG=path appends one JSON line per test: its wall time and the seconds
# JAX spent tracing, lowering and compiling (backend) during it, in this process (the CLI
# subprocesses and notebook kernels a test starts are not counted). docs/testing.md says
# how the figures were used.
_COMPILE_LOG = os.environ.get("DYNAMO_TEST_COMPILE_LOG")
if _COMPILE_LOG:
    import json
    import threading
    import time

    _EVENTS = {
        "/jax/core/compile/backend_compile_duration": "backend",
        "/jax/core/compile/jaxpr_trace_duration": "trace",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    }
    _totals = {v: 0.0 for v in _EVENTS.values()}
    _totals_lock = threading.Lock()

    def _listen(event, duration, **kw):
        key = _EVENTS.get(event)
        if key is not None:
            with _totals_lock:
                _totals[key] += duration

    jax.monitoring.register_event_duration_secs_listener(_listen)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        with _totals_lock:
            before = dict(_totals)
        t0 = time.perf_counter()
        yield
        with _totals_lock:
            after = dict(_totals)
        record = dict(
            test=item.nodeid,
            wall=time.perf_counter() - t0,
            worker=os.environ.get("PYTEST_XDIST_WORKER", ""),
            **{k: after[k] - before[k] for k in after},
        )
        with open(_COMPILE_LOG, "a", encoding="utf-8") as f:
            f.write(json.dumps(record) + "\n")
