"""The ``dynamo`` command line.

dynamo verify [SYSTEM ...] [--out DIR] [--states N]
dynamo verify --urdf ROBOT.urdf | --mjcf ROBOT.xml [--states N] [--out DIR]
dynamo run CONFIG.toml [--out DIR] [--force]
dynamo systems
dynamo export-mjcf SYSTEM | --urdf ROBOT.urdf | --mjcf ROBOT.xml -o OUT.xml [--check]
dynamo identify --robot ROBOT --data LOG --out DIR [--fit ...] [--cutoff-hz F] [--heldout 0.2] ...
dynamo excite --robot ROBOT --out TRAJ.csv [--harmonics 5] [--base-frequency 0.1] [--qd-max ...]
dynamo closed-form SYSTEM | ROBOT.urdf [--latex | --sympy | --c] [--symbolic params|base] [-o FILE]
dynamo bench [--quick] [--systems S,..] [--batches B,..] [--dtypes float32,float64] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import List, Optional

from dynamo.errors import DynamoError

EPILOG = """examples:
  dynamo verify                  check every system against its published closed forms
  dynamo verify phantom --out reports/verify
  dynamo verify --urdf robot.urdf   check your robot's file: dynamo vs MuJoCo and Pinocchio reading it
  dynamo run configs/phantom_rollout.toml --out runs/phantom
  dynamo systems                 list the registered systems
  dynamo export-mjcf carm -o carm.xml
  dynamo export-mjcf --urdf robot.urdf -o robot.xml --check
  dynamo excite --robot robot.urdf --out traj.csv    an optimized excitation trajectory for your robot
  dynamo identify --robot robot.urdf --data log.csv --out runs/ident   identify it from a recorded log
  dynamo closed-form phantom --latex --standalone -o phantom.tex   the exact M, C, G as an appendix
  dynamo closed-form carm --c -o carm.c                            ... as C99 (mass_matrix, bias, gravity)
  dynamo bench --quick           a < 2 min benchmark (JSON records, markdown table, plot)
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dynamo",
        description="dynamo: differentiable robot dynamics from Lagrangians (JAX).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    v = sub.add_parser(
        "verify",
        help="check derived dynamics against the published closed forms, or a robot file against MuJoCo and Pinocchio",
        description="Run each system's checks against its paper's printed equations "
        "(float64), print a table, write report.json and plots. "
        "With --urdf or --mjcf: load the file with dynamo and compare M, the bias, "
        "G, forward and inverse dynamics with MuJoCo and (if installed) Pinocchio "
        "reading the same file, joints matched by name. "
        "Exits 1 if any check fails (for a file: an error above 1e-9).",
    )
    v.add_argument("systems", nargs="*", metavar="SYSTEM", help="systems to check (default: all)")
    files = v.add_mutually_exclusive_group()
    files.add_argument("--urdf", default=None, metavar="PATH", help="check this URDF file instead")
    files.add_argument("--mjcf", default=None, metavar="PATH", help="check this MJCF file instead")
    v.add_argument("--out", default=None, help="report folder (default: reports/verify; for a file, none unless given)")
    v.add_argument("--states", type=int, default=1000, help="random states per check (default: 1000)")
    v.add_argument("--seed", type=int, default=0, help="PRNG seed of the random states")

    r = sub.add_parser(
        "run",
        help="run an experiment config",
        description=(
            "Validate CONFIG.toml, run it, and write its results folder (resolved config, "
            "metrics.json, plots) atomically."
        ),
    )
    r.add_argument("config", metavar="CONFIG.toml")
    r.add_argument("--out", default=None, help="results folder (default: a new folder under runs/)")
    r.add_argument(
        "--force", action="store_true", help="replace an existing results folder --out, once the new run has finished"
    )
    r.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    sub.add_parser("systems", help="list the registered systems")

    x = sub.add_parser(
        "export-mjcf",
        help="write a rigid system as a MuJoCo MJCF file",
        description=(
            "Write SYSTEM (a registered rigid system: carm, phantom) or the robot of a URDF/MJCF file as "
            "MJCF with its parameters (contact off, armature, damping and friction loss on the joints, one "
            "motor per joint, gear 1, ctrlrange from the effort limit where known), to open in MuJoCo's "
            "viewer as a controllable robot or simulate there. --check reads the file back with MuJoCo and "
            "compares M and the bias with dynamo's."
        ),
    )
    x.add_argument("system", metavar="SYSTEM", nargs="?", default=None)
    xfiles = x.add_mutually_exclusive_group()
    xfiles.add_argument("--urdf", default=None, metavar="PATH", help="export the robot of this URDF file")
    xfiles.add_argument("--mjcf", default=None, metavar="PATH", help="export the robot of this MJCF file")
    x.add_argument("-o", "--out", required=True, metavar="FILE", help="MJCF file to write")
    x.add_argument(
        "--check",
        action="store_true",
        help="read the file back with MuJoCo and compare M and the "
        "bias with dynamo's at random states (exit 1 above 1e-10)",
    )
    x.add_argument("--states", type=int, default=100, help="random states of --check (default: 100)")

    i = sub.add_parser(
        "identify",
        help="identify a robot's inertial and friction parameters from a recorded log",
        description="Read ROBOT (a URDF/MJCF path or a registered name) and LOG (CSV with a header "
        "row, or NPZ: columns t, q_<joint>, tau_<joint>, optional qd_<joint>, "
        "qdd_<joint>), filter and differentiate, fit the base parameters (OLS, WLS with "
        "standard errors) and a physically consistent full set, validate on the held-out "
        "end of the log, and write DIR atomically: metrics.json, parameters.json, "
        "summary.txt, plots, identified.urdf / identified.xml.",
    )
    i.add_argument("--robot", required=True, metavar="ROBOT", help="URDF or MJCF path, or a registered system name")
    i.add_argument("--data", required=True, metavar="LOG", help="the recorded log (CSV or NPZ)")
    i.add_argument("--out", required=True, metavar="DIR", help="report folder")
    i.add_argument(
        "--fit",
        default="inertial,armature,viscous,coulomb,offset",
        help="comma-separated groups to fit (default: inertial,armature,viscous,coulomb,offset)",
    )
    i.add_argument("--filter", default="butterworth", choices=("butterworth", "savgol"))
    i.add_argument("--cutoff-hz", type=float, default=None, help="low-pass cutoff (default: min(10 Hz, 0.2 fs))")
    i.add_argument("--filter-order", type=int, default=4)
    i.add_argument("--savgol-half-window", type=int, default=25, help="samples (filter = savgol)")
    i.add_argument("--trim", type=int, default=None, help="samples trimmed at each end after filtering")
    i.add_argument("--downsample", type=int, default=1, help="keep every k-th sample after filtering")
    i.add_argument("--heldout", type=float, default=0.2, help="fraction at the end of the log kept for validation")
    i.add_argument("--heldout-data", default=None, metavar="LOG2", help="validate on this log instead")
    i.add_argument(
        "--rank-tolerance",
        type=float,
        default=1e-6,
        help="smallest scaled singular value (relative) of an excited combination",
    )
    i.add_argument(
        "--min-speed",
        type=float,
        default=0.0,
        help="fit only equations of joints moving at least this fast (rad/s), e.g. to skip stiction",
    )
    i.add_argument(
        "--parallel-filter",
        action="store_true",
        help="fit the regressor low-passed as the torque is (Butterworth; Gautier's parallel filtering)",
    )
    i.add_argument("--physical-steps", type=int, default=4000, help="optax steps of the physically consistent fit")
    i.add_argument("--no-physical", action="store_true", help="skip the physically consistent fit")
    i.add_argument(
        "--true-params",
        default=None,
        metavar="JSON",
        help="a JSON file of true parameter values (simulated logs): adds the base-parameter errors",
    )
    i.add_argument("--force", action="store_true", help="replace an earlier report folder DIR")

    e = sub.add_parser(
        "excite",
        help="an optimized excitation trajectory for identification on a real robot",
        description="Optimize a finite Fourier trajectory (at rest at t = 0 and at each period's end) "
        "within the joint position, velocity and acceleration limits to minimize the "
        "condition number of the stacked base regressor; write it as CSV (t, q_<joint>) "
        "and print its condition number.",
    )
    e.add_argument("--robot", required=True, metavar="ROBOT", help="URDF or MJCF path, or a registered system name")
    e.add_argument("--out", required=True, metavar="TRAJ.csv")
    e.add_argument("--harmonics", type=int, default=5)
    e.add_argument("--base-frequency", type=float, default=0.1, help="Hz (the series repeats every 1/f s)")
    e.add_argument("--periods", type=int, default=1)
    e.add_argument("--rate", type=float, default=500.0, help="sample rate of the CSV, Hz")
    for flag, what in (("q-min", "rad or m"), ("q-max", "rad or m"), ("qd-max", "rad/s"), ("qdd-max", "rad/s²")):
        e.add_argument(
            f"--{flag}",
            default=None,
            help=f"one number or a comma-separated list per joint ({what}); default from the file",
        )
    e.add_argument(
        "--margin",
        type=float,
        default=0.1,
        help="fraction of each joint's range kept clear of its limits (default 0.1)",
    )
    e.add_argument("--fit", default="inertial,armature,viscous,coulomb,offset", help="the groups to be identified")
    e.add_argument("--steps", type=int, default=200, help="optax steps on the condition number")
    e.add_argument("--grid", type=int, default=200, help="points per period where the condition number is computed")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--derivatives", action="store_true", help="also write qd_<joint>, qdd_<joint> columns")

    c = sub.add_parser(
        "closed-form",
        help="the exact closed form of M, C and G as LaTeX, SymPy or C code",
        description="Write SYSTEM's (a registered name or a URDF/MJCF file) mass matrix, Christoffel "
        "matrix and gravity vector, entry by entry, as trigonometric polynomials in the "
        "joint angles (polynomials in prismatic coordinates), from its trigonometric "
        "plan: --latex (an appendix; --standalone: a document pdflatex compiles), --sympy "
        "(a Python script building SymPy matrices) or --c (a self-contained C99 file: "
        "mass_matrix, bias = C qd + G, gravity; numeric coefficients). To standard output, "
        "or -o FILE (written atomically). Coefficients numeric at the system's parameters, "
        "or with --symbolic affine in its identification parameters (params) or base "
        "parameters (base).",
    )
    c.add_argument("system", metavar="SYSTEM", help="a registered system name or a URDF/MJCF path")
    what = c.add_mutually_exclusive_group()
    what.add_argument("--latex", action="store_const", dest="format", const="latex", help="LaTeX (the default)")
    what.add_argument("--sympy", action="store_const", dest="format", const="sympy", help="a SymPy script")
    what.add_argument("--c", action="store_const", dest="format", const="c", help="C99 code (numeric coefficients)")
    c.add_argument(
        "--symbolic",
        default=None,
        choices=("params", "base"),
        help="coefficients affine in the identification parameters or the base parameters",
    )
    c.add_argument("--standalone", action="store_true", help="--latex: a complete document")
    c.add_argument("--no-shorthand", action="store_true", help="--latex: cos(θ3 + θ4) instead of C_{34}")
    c.add_argument("--digits", type=int, default=15, help="--latex: significant digits (default: 15)")
    c.add_argument("-o", "--out", default=None, metavar="FILE", help="file to write (default: standard output)")

    b = sub.add_parser(
        "bench",
        help="benchmark dynamics and rollouts against MJX, MuJoCo, Pinocchio",
        description="Measure M, bias, C, forward dynamics, RK4 rollouts, gradients and "
        "compile times of dynamo and its baselines on the same models; "
        "write bench.json (records), bench.md (ratios) and plots.",
    )
    b.add_argument("--quick", action="store_true", help="tiny batches and short runs (< 2 min on a CPU)")
    b.add_argument(
        "--systems",
        default=None,
        help="comma-separated: arm2..arm12, arm6 (the reference MJCF), "
        "phantom, carm, and the URDF robots panda, allegro (from the "
        "example-robot-data package) (default: arm6,phantom,carm)",
    )
    b.add_argument("--impls", default=None, help="comma-separated subset of dynamo,closed_form,mjx,mujoco,pinocchio")
    b.add_argument(
        "--pipelines",
        default=None,
        help="comma-separated subset of mass_matrix,bias,coriolis,forward_dynamics,rollout,grad (default: all)",
    )
    b.add_argument(
        "--variants",
        default=None,
        help="dynamo variants to run: engine, linearized, jacobian, "
        "jacobian_batch_last, aba, aba_batch_last, "
        "aba_sharded, aba_batch_last_sharded, trigonometric, "
        "trigonometric_batch_last, trigonometric_compact, "
        "trigonometric_compact_batch_last (default: all that apply)",
    )
    b.add_argument("--jsonl", default=None, metavar="FILE", help="also append each record to FILE as measured")
    b.add_argument("--batches", default=None, help="comma-separated batch sizes (default: 1,16,256,1024)")
    b.add_argument("--dtypes", default=None, help="float32 and/or float64 (default: float64)")
    b.add_argument("--steps", type=int, default=None, help="RK4 steps per rollout (default: 200)")
    b.add_argument("--grad-batch", dest="grad_batch", type=int, default=None, help="batch of the gradient run")
    b.add_argument("--grad-steps", dest="grad_steps", type=int, default=None, help="steps of the gradient run")
    b.add_argument(
        "--min-time",
        dest="min_time",
        type=float,
        default=None,
        help="seconds of repeated runs per measurement (default: 0.5)",
    )
    b.add_argument("--cache", default=None, metavar="DIR", help="JAX persistent compilation cache folder")
    b.add_argument("--out", default=None, help="results folder (default: runs/bench-<time>)")
    return p


def _bench(args) -> int:
    from dynamo import _bench

    return _bench.main(args)


def _verify_file(args) -> int:
    from dynamo import _verify_file

    if args.systems:
        raise DynamoError(f"give either systems ({' '.join(args.systems)}) or a file (--urdf/--mjcf), not both")
    kind, path = ("urdf", args.urdf) if args.urdf else ("mjcf", args.mjcf)
    report = _verify_file.check_file(path, kind, n_states=args.states, seed=args.seed)
    print(_verify_file.format_report(report))
    if args.out:
        from dynamo import verification
        from dynamo.experiments._results import require

        require("matplotlib", "plot", "the report's plots")
        print(f"report: {verification.write_report(_verify_file.check_rows(report), args.out)[0]}")
    return 0 if report.passed else 1


def _verify(args) -> int:
    from dynamo import verification
    from dynamo.experiments._results import require

    if args.states < 1:
        raise DynamoError(f"--states must be a positive integer, got {args.states}")
    if args.urdf or args.mjcf:
        return _verify_file(args)
    args.out = args.out or "reports/verify"
    require("matplotlib", "plot", "the report's plots")
    if not args.systems or "carm" in args.systems:
        require("mujoco", "mujoco", "the carm checks (against MuJoCo)", alternative="verify other systems")
    rows = verification.run(args.systems, n_states=args.states, seed=args.seed)
    print(verification.format_table(rows))
    paths = verification.write_report(rows, args.out)
    print(f"report: {paths[0]}")
    return 0 if all(r.passed for r in rows) else 1


def _run(args) -> int:
    from dynamo.experiments import run_config

    out = run_config(args.config, args.out, progress=not args.no_progress, force=args.force)
    print(f"results: {out}")
    return 0


def _systems(args) -> int:
    from dynamo import systems

    for name in systems.names():
        s = systems.load(name)
        print(f"{name:12s} n_dof={s.n_dof}  q={', '.join(s.q_names)}  {s.description}")
    print()
    print("your robot, from its file (any kinematic tree of revolute, continuous and prismatic joints):")
    print('  dynamo.systems.from_urdf("robot.urdf")    a URDF (meshes are not read)')
    print('  dynamo.systems.from_mjcf("robot.xml")     an MJCF (compiled by MuJoCo)')
    print("  dynamo verify --urdf robot.urdf           check it against MuJoCo and Pinocchio (or --mjcf robot.xml)")
    print("  dynamo export-mjcf --urdf robot.urdf -o robot.xml   write it as MJCF for MuJoCo's viewer")
    return 0


def _export_mjcf(args) -> int:
    from dynamo import _mjcf
    from dynamo.experiments._results import require

    require("mujoco", "mujoco", "MJCF exports")
    given = [x for x in (args.system, args.urdf and "--urdf", args.mjcf and "--mjcf") if x]
    if len(given) != 1:
        raise DynamoError(
            "give one of SYSTEM, --urdf PATH or --mjcf PATH"
            if not given
            else f"give one of SYSTEM, --urdf PATH or --mjcf PATH, not {' and '.join(given)}"
        )
    if args.states < 1:
        raise DynamoError(f"--states must be a positive integer, got {args.states}")
    if args.system:
        system = args.system
    else:
        from dynamo import _verify_file

        system = _verify_file.load(args.urdf or args.mjcf, "urdf" if args.urdf else "mjcf")
    _mjcf.export_mjcf(system, args.out)
    print(f"mjcf: {args.out}")
    if not args.check:
        return 0
    errors = _mjcf.check_export(system, args.out, n_states=args.states)
    for key, err in errors.items():
        print(f"  read back by MuJoCo: {key:4s} max relative error {err:.2e}")
    ok = all(e <= _mjcf.EXPORT_TOLERANCE for e in errors.values())
    print(("PASS" if ok else "FAIL") + f": tolerance {_mjcf.EXPORT_TOLERANCE:.0e}")
    return 0 if ok else 1


def _identify(args) -> int:
    import json

    from dynamo import _identify_data

    true = None
    if args.true_params:
        try:
            with open(args.true_params) as f:
                true = json.load(f)
        except (OSError, ValueError) as err:
            raise DynamoError(f"--true-params {args.true_params}: cannot read a JSON object: {err}") from None
    system = _identify_data.load_robot(args.robot)
    offsets = true.pop("offsets", None) if isinstance(true, dict) else None
    result = _identify_data.from_log(
        system,
        args.data,
        fit=args.fit,
        filter=args.filter,
        cutoff_hz=args.cutoff_hz,
        filter_order=args.filter_order,
        savgol_half_window=args.savgol_half_window,
        trim=args.trim,
        heldout=args.heldout,
        heldout_log=args.heldout_data,
        rank_tolerance=args.rank_tolerance,
        downsample=args.downsample,
        true_params=true,
        true_offsets=offsets,
        physical=not args.no_physical,
        physical_steps=args.physical_steps,
        min_speed=args.min_speed,
        parallel_filter=args.parallel_filter,
    )
    result.write(args.out, force=args.force)
    print(result.summary())
    print(f"results: {args.out}")
    return 0


def _numbers(text):
    if text is None:
        return None
    try:
        v = [float(x) for x in str(text).split(",")]
    except ValueError:
        raise DynamoError(f"expected a number or a comma-separated list of numbers, got {text!r}") from None
    return v[0] if len(v) == 1 else v


def _excite(args) -> int:
    from dynamo import _identify_data

    traj = _identify_data.excite(
        args.robot,
        harmonics=args.harmonics,
        base_frequency=args.base_frequency,
        periods=args.periods,
        rate=args.rate,
        q_min=_numbers(args.q_min),
        q_max=_numbers(args.q_max),
        qd_max=_numbers(args.qd_max),
        qdd_max=_numbers(args.qdd_max),
        margin=args.margin,
        fit=args.fit,
        steps=args.steps,
        grid=args.grid,
        seed=args.seed,
    )
    _identify_data.write_trajectory_csv(args.out, traj, derivatives=args.derivatives)
    print(
        f"condition number {traj['condition_number']:.4g} (random start {traj['condition_number_initial']:.4g}), "
        f"{traj['n_base_params']} base parameters, {traj['t'].size} samples over {traj['t'][-1]:.4g} s"
    )
    print(f"trajectory: {args.out}")
    return 0


def _closed_form(args) -> int:
    from dynamo import _closed_form

    fmt = args.format or "latex"
    if fmt == "c" and args.symbolic:
        raise DynamoError("--c writes numeric coefficients (at the system's parameters); drop --symbolic")
    if fmt != "latex" and (args.standalone or args.no_shorthand or args.digits != 15):
        raise DynamoError("--standalone, --no-shorthand and --digits apply to --latex only")
    if not 1 <= args.digits <= 17:
        raise DynamoError(f"--digits must be between 1 and 17, got {args.digits}")
    cf = _closed_form.closed_form(args.system, symbolic=args.symbolic or False)
    if fmt == "latex":
        text = cf.latex(standalone=args.standalone, shorthand=not args.no_shorthand, digits=args.digits)
    else:
        text = cf.c_code() if fmt == "c" else cf.sympy_code()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    _closed_form.write_text(args.out, text)
    counts = cf.n_terms
    print(
        f"closed form of {cf.name}: {counts['mass_matrix']} terms in M, {counts['coriolis_matrix']} in C, "
        f"{counts['gravity']} in G ({cf.n_plan_terms} plan terms); {fmt}: {args.out}",
        file=sys.stderr,
    )
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    from dynamo._runtime import configure_xla_cpu, one_cpu_device_per_core

    parser = _parser()
    args = parser.parse_args(argv)
    # before any computation (dynamo/_runtime.py); benchmarks measure XLA's default threading
    configure_xla_cpu(threading=args.command != "bench")
    if args.command in ("run", "verify", "identify", "excite", "closed-form"):  # not bench: it measures the plan's cost
        from dynamo import _fast

        os.environ.setdefault(_fast.PLAN_CACHE_ENV, _fast.default_plan_cache())
    if args.command == "bench":
        one_cpu_device_per_core()  # for the sharded variants; single-device runs use device 0
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return {
            "verify": _verify,
            "run": _run,
            "systems": _systems,
            "export-mjcf": _export_mjcf,
            "bench": _bench,
            "identify": _identify,
            "excite": _excite,
            "closed-form": _closed_form,
        }[args.command](args)
    except DynamoError as err:
        print(f"dynamo {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dynamo {args.command}: interrupted; no results were published", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
