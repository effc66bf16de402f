"""The ``oism`` command line.

Subcommands are registered in :data:`COMMANDS` as ``name -> (help, add_arguments, run)``, so a
new one is one entry and one module. Exit codes: 0 success, 1 an :class:`oism.OismError` (the
design or the loop failed; one line on stderr), 2 a usage error (argparse) or a bad
configuration (:class:`oism.ConfigError`, one line naming the key, also an output directory
that cannot be written, checked before any work), 3 a run that finished but
failed one of its checks against the design's promise (one WARNING line per check on stderr,
and at the top of report.md).
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Dict, List, Optional, Tuple

from . import demo, firmware
from ._errors import ConfigError, OismError

__all__ = ["COMMANDS", "build_parser", "main"]

AddArguments = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]

COMMANDS: Dict[str, Tuple[str, AddArguments, Run]] = {
    "demo": (
        "the paper's example end to end: design (lambda*, V*, certified gap), automatic gains, "
        "output-feedback and full-state runs, figures, summary.json and report.md",
        demo.add_arguments,
        demo.run,
    ),
    "run": (
        "run a TOML configuration (docs/config.md) end to end, with the same artefacts as the demo",
        demo.add_run_arguments,
        demo.run_config,
    ),
    "export": (
        "a saved controller as firmware source: Rust statics (--rust FILE.rs) or C for the oism-ffi "
        "C ABI (--c DIR), f32 or f64, with the design and the table sizes in bytes (docs/embedded.md)",
        firmware.add_arguments,
        firmware.run,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="oism",
        description="Min-max output integral sliding mode control (Bejarano, Poznyak & Fridman, ACC 2007).",
        epilog="exit status: 0 every check passed; 1 the design or the loop failed; 2 usage or "
        "configuration error; 3 a run finished but failed a check against the design's promise "
        "(estimate converged by t_c, sliding kept, cost within 2 % of V*, |gamma| <= q, "
        "|x_a(0)| <= mu, T within the design horizon): one WARNING line each on stderr.",
    )
    parser.add_argument("--version", action="version", version=f"oism {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, add_arguments, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text,
                           epilog="exit status: 0 ok; 1 design/loop error; 2 usage/config error; "
                           "3 a run failed a check against the design's promise (WARNING lines).")
        add_arguments(p)
        p.set_defaults(_run=run)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    run: Optional[Run] = getattr(args, "_run", None)
    if run is None:
        parser.print_help()
        return 2
    try:
        return run(args)
    except ConfigError as e:
        # A bad configuration is a usage error: one line, exit 2 (as argparse's own errors).
        print(f"oism {args.command}: config error: {e}", file=sys.stderr)
        return 2
    except OismError as e:
        print(f"oism {args.command}: {type(e).__name__}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
