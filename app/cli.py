"""ctrack: RGB-D compressive tracking from the command line (track, eval, table, synth, bench, session, serve).

Each subcommand lives in ``app/commands/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``. Errors that a user can fix (bad dataset, bad parameters, unknown tracker)
exit non-zero with a one-line message on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys

from app import numba_cache
from sessions.errors import DatasetError, StoreError

# Subcommand modules, in help order; each adds its own line.
COMMANDS = (
    "track",
    "eval",
    "table",
    "synth",
    "session",
    "bench",
    "serve",
    "export-rrd",
    "report",
    "trax",
    "record",
    "live",
    "floor",
    "robot-sim",
    "robot-demo",
    "sweep",
    "tune",
)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of ``only`` alone: a command's module imports what that command
    needs (the web tool, Dask, ...), and ``ctrack track`` should not wait for the others' imports."""
    parser = argparse.ArgumentParser(prog="ctrack", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in (only,) if only in COMMANDS else COMMANDS:
        module = importlib.import_module(f"app.commands.{name.replace('-', '_')}")
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # Before the commands import the tracker (and numba): a user who cannot write the install tree runs too.
    notice = numba_cache.configure()
    if notice:
        print(notice, file=sys.stderr)
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(only=argv[0] if argv else None)
    args = parser.parse_args(argv)
    # What made a run, as a user would retype it: run records and reports carry it.
    args.command_line = "ctrack " + shlex.join(argv)
    try:
        return int(args.run(args) or 0)
    except (DatasetError, StoreError, ValueError, FileNotFoundError) as err:
        print(f"ctrack {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        # The readers name their files themselves; this is the backstop for what the OS refuses elsewhere
        # (an output folder this user cannot write, a full disk): one line naming the file, not a traceback.
        where = f"{err.filename}: " if err.filename else ""
        print(f"ctrack {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ctrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
