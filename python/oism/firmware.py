"""``oism export CTRL.json --rust FILE.rs | --c DIR``: a saved controller as firmware source.

The exporter is ``oism_design::export`` (through :meth:`oism.Controller.export`); this module is
the command line only. See docs/embedded.md.

Exit codes: 0 written (the report is printed: the design, the bytes of each table, and with
``--max-bytes`` what coarsening costs); 1 written, but with ``--f32`` the single-precision loop
fails on the design's x(0) (it diverges, its estimator falls back to the prior where f64's does
not, or the worst cost moves by more than 1 %; the warning is printed on stderr); 2 a usage error or a bad input — a file that cannot be
read or is not a controller, an estimator the firmware loop does not run, a budget that cannot
hold the fixed tables, a path that cannot be written — one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ._errors import OismError, OismWarning

__all__ = ["add_arguments", "run"]


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of bytes, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"a flash budget must be > 0 bytes, got {v}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``oism export``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The subcommand's parser.
    """
    parser.add_argument("controller", type=Path, metavar="CTRL.json",
                        help="a controller saved by Controller.save (format oism-controller)")
    parser.add_argument("--rust", type=Path, metavar="FILE.rs", default=None,
                        help="write the tables as Rust statics (pub static CONTROLLER: oism_core::embedded::Tables)")
    parser.add_argument("--c", type=Path, metavar="DIR", default=None, dest="c_dir",
                        help="write oism_controller.h/.c (for the oism-ffi C ABI) and oism_plant.c into DIR")
    parser.add_argument("--f32", action="store_true", help="single-precision tables (default double)")
    parser.add_argument("--max-bytes", type=_positive_int, default=None, metavar="N",
                        help="flash budget for the tables: coarsen the time tables (schedule, d, gain "
                        "profiles) to fit, and print what that costs on the design's x(0)")


def run(args: argparse.Namespace) -> int:
    """Runs ``oism export`` (see the module documentation).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.

    Returns
    -------
    int
        The exit code.
    """
    from ._oism import Controller

    if args.rust is None and args.c_dir is None:
        print("oism export: error: give --rust FILE.rs and/or --c DIR", file=sys.stderr)
        return 2
    try:
        ctrl = Controller.load(args.controller)
        with warnings.catch_warnings():
            # Printed below as one line each, not through the warnings machinery.
            warnings.simplefilter("ignore", OismWarning)
            rep = ctrl.export(rust=args.rust, c=args.c_dir, f32=args.f32, max_bytes=args.max_bytes)
    except OismError as e:
        msg = " ".join(str(e).split())
        print(f"oism export: {type(e).__name__}: {msg}", file=sys.stderr)
        return 2
    sys.stdout.write(rep["report"])
    for f in rep["files"]:
        print(f"wrote {f}")
    for w in rep["warnings"]:
        print(f"oism export: warning: {w}", file=sys.stderr)
    # Written, but the f32 loop fails the design's promise: say so in the exit status.
    return 1 if rep["warnings"] else 0
