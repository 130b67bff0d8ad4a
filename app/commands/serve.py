"""``ctrack serve``: the browser tool (viser) for stepping through and annotating RGB-D sequences.

With no arguments it opens the bundled demo session (a synthetic Kinect scenario, written into the
data directory on first start) on 127.0.0.1 and prints one line with the URL once it accepts
connections, so scripts can wait for it. ``--rerun`` also serves rerun's bundled web viewer, which
receives every completed tracker run (:mod:`app.rerun_live`); its URL comes on a second line,
``ctrack serve: rerun viewer at http://…``, after the first.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

# The shared real data beside the clone (the same place tests/conftest.py looks), if present.
_SHARED_DATA = Path(os.environ.get("CTRACK_SHARED", Path(__file__).resolve().parents[2].parent / "shared")) / "data"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="the web tool: step through and annotate sequences in the browser")
    p.add_argument("--session", default=None, metavar="NAME", help="session to open (default: the demo)")
    p.add_argument("--sequence", type=Path, default=None, metavar="DIR",
                   help="open (creating if needed) a session on this dataset folder")
    p.add_argument("--port", type=int, default=8080, help="port (0 = any free port; default 8080)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    p.add_argument("--home", type=Path, default=None, help="data directory (default: $CTRACK_HOME, else ./ctrack-data)")
    p.add_argument("--data-root", type=Path, action="append", default=None, metavar="DIR",
                   help="folder whose dataset folders the browser may open (repeatable; default: the shared "
                   "data folder if present, and the data directory)")
    from app.web.zipimport import DEFAULT_MAX_UPLOAD_MB

    p.add_argument("--max-upload-mb", type=float, default=DEFAULT_MAX_UPLOAD_MB, metavar="MB",
                   help=f"largest archive the browser may upload (default {DEFAULT_MAX_UPLOAD_MB:g} MiB)")
    p.add_argument("--rerun", action="store_true",
                   help="also serve rerun's web viewer; every completed tracker run streams to it")
    p.add_argument("--rerun-port", type=int, default=None, metavar="P",
                   help="port of rerun's web viewer (default 9090; 0 = any free port)")
    p.add_argument("--rerun-grpc-port", type=int, default=None, metavar="P",
                   help="port of rerun's gRPC proxy, which the viewer page also connects to (default 9876; 0 = any)")
    p.add_argument("--rerun-host", default=None, metavar="H",
                   help="interface for rerun (default: --host). rerun has no access control: it must be loopback, "
                   "so with a non-loopback --host pass --rerun-host 127.0.0.1 and use an SSH tunnel")
    from app.commands.record import SOURCE_HELP

    p.add_argument("--live", default=None, metavar="SOURCE",
                   help="add a Live tab streaming SOURCE through a tracker (draw a box to start it; record new "
                   "sessions): " + SOURCE_HELP)
    p.add_argument("--live-tracker", default=None, metavar="NAME", help="tracker of the Live tab (default rgbd)")
    p.add_argument("--live-preset", default=None, metavar="P", help="its parameter preset (default: default)")
    p.add_argument("--live-guide", action="append", default=None, metavar="URL",
                   help="stream each tracked frame's target to udp://HOST:PORT or ws://HOST:PORT, as ctrack live "
                   "--guide does (repeatable)")
    p.add_argument("--live-floor", type=Path, default=None, metavar="FLOOR.json",
                   help="floor calibration (ctrack floor) for the guide messages' floor_m")
    from app.server import add_extension_arguments

    add_extension_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.server import serve
    from app.web.context import ServeConfig
    from app.web.zipimport import UploadLimits
    from sessions.store import default_home

    if not args.rerun:
        given = [flag for flag, v in (("--rerun-port", args.rerun_port), ("--rerun-grpc-port", args.rerun_grpc_port),
                                      ("--rerun-host", args.rerun_host)) if v is not None]
        if given:
            raise ValueError(f"{', '.join(given)} without --rerun: add --rerun to serve rerun's viewer")
    if args.live is None:
        given = [flag for flag, v in (("--live-tracker", args.live_tracker), ("--live-preset", args.live_preset),
                                      ("--live-guide", args.live_guide), ("--live-floor", args.live_floor))
                 if v is not None]
        if given:
            raise ValueError(f"{', '.join(given)} without --live: add --live SOURCE")
    else:
        from sessions.sources import SCHEMES

        scheme = args.live.partition(":")[0]
        if ":" not in args.live or scheme not in SCHEMES:  # anything else (no device ...) the Live tab says
            raise ValueError(f"--live {args.live!r}: expected one of " + ", ".join(f"{s}:" for s in SCHEMES)
                             + " (e.g. realsense:, openni:, freenect:0, replay:DIR@30)")
    if args.sequence is not None and not args.sequence.is_dir():
        raise FileNotFoundError(f"--sequence {args.sequence}: not a folder")
    home = (args.home or default_home()).resolve()
    if home.exists() and not home.is_dir():
        raise ValueError(f"{home}: the data directory is a file, not a folder (--home DIR or $CTRACK_HOME)")
    home.mkdir(parents=True, exist_ok=True)  # first start on a clean machine: nothing there yet
    roots = args.data_root if args.data_root else [r for r in (_SHARED_DATA, home) if r.is_dir()]
    for r in roots:
        if not Path(r).is_dir():
            raise FileNotFoundError(f"--data-root {r}: not a folder")
    config = ServeConfig(
        home=home,
        host=args.host,
        port=args.port,
        data_roots=tuple(Path(r).resolve() for r in roots),
        session=args.session,
        sequence=args.sequence,
        max_upload_mb=UploadLimits(args.max_upload_mb).max_upload_mb,  # range-checked
    )
    serve(config, args)
    return 0
