"""``ctrack session new|list|show|runs|edit|undo|redo|import-gt|export-gt``: labeling sessions in the session store.

``edit``, ``undo`` and ``redo`` are the web tool's annotation edits (:class:`sessions.annotator.Annotator`:
a drawn box is a keyframe, the frames between keyframes are interpolated in the same undo step).

The data directory is ``--home DIR``, else ``$CTRACK_HOME``, else ``./ctrack-data``; it is printed to
stderr at start-up so stdout stays scriptable.
"""

from __future__ import annotations

import argparse
import os
import sys
from datetime import UTC, datetime
from pathlib import Path

from app.running import parse_box
from sessions import gtio
from sessions.errors import StoreError
from sessions.store import RunStatus, SequenceStatus, Store, default_home, owner_is_gone

GT_FORMATS = gtio.FORMATS
_HOME_HELP = "data directory (default: $CTRACK_HOME, else ./ctrack-data)"
_STATUS_LEGEND = ("unchecked = the folder is there, its frames not compared (list is quick; 'session show NAME' "
                  "checks them); ok = checked, unchanged; changed / missing / unreadable = the sequence differs from "
                  "when the session was made, is gone, or cannot be read")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("session", help="create, list and inspect labeling sessions; import/export ground truth",
                       description="Labeling sessions in the session store (the data directory): create one on a "
                       "dataset folder or archive, list and inspect them, and move ground truth in and out in the "
                       "datasets' own formats.")
    home = argparse.ArgumentParser(add_help=False)
    # Accepted before or after the subcommand; a separate dest, because a subparser's default would
    # overwrite a value given before it.
    home.add_argument("--home", dest="sub_home", type=Path, default=None, metavar="DIR", help=_HOME_HELP)
    p.add_argument("--home", type=Path, default=None, metavar="DIR", help=_HOME_HELP)
    ss = p.add_subparsers(dest="session_command", required=True, metavar="SUBCOMMAND")

    new = ss.add_parser("new", parents=[home], help="a new session on a dataset folder read in place",
                        description="A new session on a dataset folder, read in place (or copied with --copy), or on "
                        "a .zip/.tar archive of one, unpacked into the data directory.")
    new.add_argument("name", metavar="NAME")
    new.add_argument("--sequence", required=True, type=Path, metavar="DIR",
                     help="dataset folder (read in place), or a .zip/.tar archive of one (copied into the store)")
    new.add_argument("--copy", action="store_true", help="keep a copy of the folder in the store instead of reading it in place")
    new.add_argument("--format", default=None, help="dataset format (default: detected)")
    new.add_argument("--with-gt", action="store_true", help="start from the dataset's own ground truth")
    new.add_argument("--author", default="", help="who creates it (recorded with the GT import)")

    ss.add_parser("list", parents=[home], help="all sessions with the state of their sequence folder",
                  description="All sessions, one line each. status: " + _STATUS_LEGEND)

    show = ss.add_parser("show", parents=[home],
                         help="one session: sequence check, labels, history, runs (exit 1 if the sequence changed)",
                         description="One session: its sequence checked against the fingerprint taken when it was "
                         "made (decodes a few frames), its labels, undo/redo, parameter sets and runs. Exit code 1 "
                         "if the sequence changed or cannot be read.")
    show.add_argument("name", metavar="NAME")

    runs = ss.add_parser("runs", parents=[home], help="the tracker runs of a session with their metrics",
                         description="The tracker runs of a session (from the web tool's Tune tab) with their metrics.")
    runs.add_argument("name", metavar="NAME")

    edit = ss.add_parser("edit", parents=[home], help="one annotation edit, as the web tool makes it (one undo step)",
                         description="One annotation edit on one frame, as the web tool makes it: one undo step.")
    edit.add_argument("name", metavar="NAME")
    edit.add_argument("frame", type=int, metavar="FRAME")
    what = edit.add_mutually_exclusive_group(required=True)
    what.add_argument("--box", metavar="X,Y,W,H",
                      help="draw a box (a keyframe; frames between keyframes are interpolated)")
    what.add_argument("--absent", action="store_true", help="the target is not visible")
    what.add_argument("--out-of-view", action="store_true", help="the target left the picture")
    what.add_argument("--occluded", action="store_true", help="flag the frame's box occluded")
    what.add_argument("--not-occluded", action="store_true", help="clear the occluded flag")
    what.add_argument("--keyframe", action="store_true",
                      help="keep the frame's label (an interpolated box) as a keyframe")
    what.add_argument("--delete", action="store_true", help="remove the frame's label")
    edit.add_argument("--author", default="", help="who edits (shown with the undo step)")
    for verb in ("undo", "redo"):
        last = "edit" if verb == "undo" else "undone edit"
        step = ss.add_parser(verb, parents=[home], help=f"{verb} the session's last {last}",
                             description=f"{verb.capitalize()} the session's last {last} (an import is one step), "
                             "as the web tool's " + verb.capitalize() + " does.")
        step.add_argument("name", metavar="NAME")
        step.add_argument("--author", default="", help=f"who {verb}s")

    imp = ss.add_parser("import-gt", parents=[home], help="import a GT file as one undoable edit",
                        description="Import a ground-truth file (otb, ptb, vot or ctrack json) into a session as one "
                        "edit, which 'ctrack session undo NAME' (or the web tool's Undo) takes back in one step. A "
                        "file with a bad line changes nothing.")
    imp.add_argument("name", metavar="NAME")
    imp.add_argument("file", type=Path, metavar="FILE")
    imp.add_argument("--format", choices=GT_FORMATS, default=None, help="GT format (default: from the file name)")
    imp.add_argument("--replace", action="store_true", help="also clear frames the file does not label")
    imp.add_argument("--author", default="", help="who imports it")

    exp = ss.add_parser("export-gt", parents=[home], help="write the session's GT in a dataset format",
                        description="Write a session's current ground truth in a dataset's format; what the format "
                        "cannot hold (e.g. OTB has no 'absent', PTB no occlusion flags) is said on stderr.")
    exp.add_argument("name", metavar="NAME")
    exp.add_argument("--format", choices=GT_FORMATS, required=True,
                     help="otb: groundtruth_rect.txt, 1-based boxes only; ptb: x,y,w,h,k with NaN = absent; vot: "
                     "groundtruth.txt plus occlusion.tag and out-of-frame.tag beside it; json: every field (lossless)")
    exp.add_argument("--out", required=True, metavar="PATH",
                     help="the GT file to write; for vot also a folder (an existing one, one ending in '/', or a "
                     "name without a suffix), which gets groundtruth.txt and the tag files")

    p.set_defaults(run=run)


def _gt_out(raw: str, fmt: str) -> Path:
    """The GT file ``--out`` names. VOT's output is a folder's worth (groundtruth.txt and its tags, written
    beside it), so for vot a folder-like ``--out`` means ``<folder>/groundtruth.txt``; ``--out newdir/``
    had written a file ``newdir`` with the tags in the current folder."""
    out = Path(raw)
    folder_like = raw.endswith(("/", os.sep)) or out.is_dir()
    if fmt == "vot" and (folder_like or not out.suffix):
        return out / "groundtruth.txt"
    if folder_like:
        raise StoreError(f"{raw}: is a folder; give the GT file's name (e.g. {out / 'groundtruth.txt'})")
    return out


def _when(t: float | None) -> str:
    if t is None:
        return "-"
    return datetime.fromtimestamp(t, tz=UTC).strftime("%Y-%m-%d %H:%M:%SZ")


def _f(v: object, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def run(args: argparse.Namespace) -> int:
    home = args.sub_home or args.home or default_home()
    print(f"ctrack: data directory {home.resolve()}", file=sys.stderr)
    try:
        with Store(home) as store:
            return _COMMANDS[args.session_command](store, args)
    except OSError as err:
        # The store and gtio name their files themselves; this is the backstop for anything else the
        # OS refuses, so a script still gets one line on stderr and a non-zero exit, never a traceback.
        raise StoreError(f"{err.filename or home}: {err.strerror or err}") from None


def _new(store: Store, args: argparse.Namespace) -> int:
    if args.copy or args.sequence.is_file():
        info = store.import_sequence(args.name, args.sequence, args.format, import_gt=args.with_gt, author=args.author)
    else:
        info = store.create_session(args.name, args.sequence, args.format, import_gt=args.with_gt, author=args.author)
    fp = info.fingerprint
    n = len(store.annotations(info.name))
    print(f"created session {info.name}: {info.sequence_path} [{info.sequence_kind.value}] ({info.sequence_format}, {fp.frame_count} frames, "
          f"{fp.width}x{fp.height}{', depth' if fp.has_depth else ''}), {n} labelled frame(s)")
    return 0


def _list(store: Store, args: argparse.Namespace) -> int:
    rows = store.list_sessions()
    if not rows:
        print("no sessions")
        return 0
    print(f"{'name':24} {'status':10} {'frames':>6} {'labelled':>8} {'runs':>4}  sequence")
    for s in rows:
        frames = str(s.info.frame_count) if s.info else "?"
        where = s.info.sequence_path if s.info else s.problem
        print(f"{s.name:24} {s.status.value:10} {frames:>6} {s.n_labelled:>8} {s.n_runs:>4}  {where}")
    if any(s.status is SequenceStatus.UNCHECKED for s in rows):
        print(f"status: {_STATUS_LEGEND}", file=sys.stderr)  # stderr: stdout stays one row per session
    return 0


def _show(store: Store, args: argparse.Namespace) -> int:
    info = store.get_session(args.name)
    fp = info.fingerprint
    report = store.verify_sequence(args.name)
    anns = store.annotations(args.name)
    boxes = sum(a.box is not None for a in anns)
    undo = store.undo_state(args.name)
    params = store.list_params(args.name, latest_only=True)
    runs = store.list_runs(args.name)
    print(f"session     {info.name} (created {_when(info.created_at)})")
    print(f"sequence    {info.sequence_path} [{info.sequence_kind.value}, {info.sequence_format}]")
    print(f"            {fp.frame_count} frames, {fp.width}x{fp.height}{', depth' if fp.has_depth else ''}; "
          f"check: {report.status.value}")
    for problem in report.problems:
        print(f"            ! {problem}")
    print(f"labels      {len(anns)} of {fp.frame_count} frames: {boxes} box, {len(anns) - boxes} absent, "
          f"{sum(a.occluded for a in anns)} occluded, {sum(a.out_of_view for a in anns)} out of view, "
          f"{sum(a.keyframe for a in anns)} keyframes")
    print(f"revision    {info.revision}; undo: {undo.undo.description if undo.undo else '-'}; "
          f"redo: {undo.redo.description if undo.redo else '-'}")
    print(f"params      {', '.join(f'{p.name} v{p.version} ({p.tracker})' for p in params) or '-'}")
    print(f"runs        {len(runs)}" + (f" (last: #{runs[-1].id} {runs[-1].tracker} {runs[-1].status.value})" if runs else ""))
    return 0 if report.status in (SequenceStatus.OK,) else 1


def _runs(store: Store, args: argparse.Namespace) -> int:
    runs = store.list_runs(args.name)
    if not runs:
        print(f"session {args.name}: no runs")
        return 0
    print(f"{'id':>4} {'tracker':12} {'status':9} {'seed':>6} {'start':>5} {'frames':>6} {'SR%':>6} {'AUC':>6} "
          f"{'P@20%':>6} {'CLE':>7} {'gt rev':>6}  started")
    for r in runs:
        m = r.metrics or {}
        # A run whose process died stays RUNNING in the store until the web tool (or
        # Store.fail_orphaned_runs) closes it; say so instead of pretending it still runs.
        status = "orphaned" if r.status is RunStatus.RUNNING and owner_is_gone(r.owner) else r.status.value
        print(f"{r.id:>4} {r.tracker:12} {status:9} {_f(r.seed, 'd'):>6} {r.start_frame:>5} {r.n_frames:>6} "
              f"{_f(m.get('sr'), '.1f'):>6} {_f(m.get('auc'), '.3f'):>6} {_f(m.get('p20'), '.1f'):>6} "
              f"{_f(m.get('cle'), '.1f'):>7} {_f(r.gt_revision, 'd'):>6}  {_when(r.started_at)}")
    return 0


def _edit(store: Store, args: argparse.Namespace) -> int:
    ann = store.annotator(args.name)
    frame, author = args.frame, args.author
    if args.box is not None:
        rev = ann.set_box(frame, parse_box(args.box, "--box"), author)
    elif args.absent or args.out_of_view:
        rev = ann.set_absent(frame, author, out_of_view=args.out_of_view)
    elif args.occluded or args.not_occluded:
        rev = ann.set_occluded(frame, args.occluded, author)
    elif args.keyframe:
        rev = ann.make_keyframe(frame, author)
    else:
        rev = ann.delete(frame, author)
    print(_edit_line(args.name, store, rev))
    return 0


def _undo_redo(store: Store, args: argparse.Namespace) -> int:
    ann = store.annotator(args.name)
    step = ann.undo if args.session_command == "undo" else ann.redo
    if not step(args.author):
        print(f"session {args.name}: nothing to {args.session_command}")
        return 0
    print(_edit_line(args.name, store, ann.revision))
    return 0


def _edit_line(name: str, store: Store, revision: int) -> str:
    (last,) = store.history(name, limit=1, with_changes=False)
    mine = f"{last.description}, {last.n_frames} frame(s)" if last.revision == revision else "no change"
    return f"session {name}: {mine} (revision {revision}, {len(store.annotations(name))} labelled frame(s))"


def _import_gt(store: Store, args: argparse.Namespace) -> int:
    edit = gtio.import_gt(store, args.name, args.file, args.format, author=args.author, replace=args.replace)
    if edit is None:
        print(f"session {args.name}: {args.file} matches the stored GT; nothing changed")
    else:
        print(f"session {args.name}: imported {args.file} — {edit.n_frames} frame(s) changed (revision {edit.revision}; "
              f"one step: 'ctrack session undo {args.name}' or Undo in the web tool takes it back)")
    return 0


def _export_gt(store: Store, args: argparse.Namespace) -> int:
    report = gtio.export_gt(store, args.name, _gt_out(args.out, args.format), args.format)
    where = ", ".join(str(f) for f in report.files)
    print(f"session {args.name}: wrote {report.summary()} ({args.format}) to {where}")
    for note in report.notes:
        print(f"note: {note}", file=sys.stderr)
    return 0


_COMMANDS = {
    "new": _new,
    "list": _list,
    "show": _show,
    "runs": _runs,
    "edit": _edit,
    "undo": _undo_redo,
    "redo": _undo_redo,
    "import-gt": _import_gt,
    "export-gt": _export_gt,
}
