"""What ``table``, ``sweep`` and ``tune`` run on: sequence arguments resolved to :class:`SequenceRef`.

An argument is ``synth:NAME[:SEED]``, a dataset folder, or a session of the store (``session:NAME``,
or a bare NAME that is not a folder); a session's ground truth is the store's annotations, read here
and shipped with each job (workers never open the store).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from collections.abc import Callable
from pathlib import Path

from app.jobs.work import SESSION_PREFIX, SequenceRef
from app.running import SYNTH_PREFIX, open_sequence_arg
from sessions.frames import GTState, Sequence
from sessions.errors import StoreError
from sessions.store import DB_NAME, Store, default_home, gt_of
from tracker.registry import TrackerSpec


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--home", type=Path, default=None,
                   help="session store for SESSION arguments and studies (default: $CTRACK_HOME, else ./ctrack-data)")
    p.add_argument("--frames", type=int, default=None, help="frame count for synth: scenarios")


_SEED_SPAN = re.compile(r"^(\d+)(?:-(\d+))?$")


def scenario_specs(text: str) -> list[str]:
    """``--scenarios`` as ``synth:`` arguments: a comma list of fixed scenarios (``all``: the five), and scene
    families with seeds — ``random:7``, ``random:1000-1049`` (inclusive), ``random:train``, ``random:test``
    (the fixed split, :mod:`sessions.synthetic.random_scene`)."""
    from sessions.synthetic import FAMILIES, SCENARIOS
    from sessions.synthetic.random_scene import NAME, TEST_SEEDS, TRAIN_SEEDS

    out: list[str] = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        if item == "all":
            out += [f"{SYNTH_PREFIX}{n}" for n in SCENARIOS]
            continue
        name, sep, seeds = item.partition(":")
        if name not in SCENARIOS and name not in FAMILIES:
            raise ValueError(f"--scenarios: unknown scenario {name!r} in {item!r}; known: "
                             f"{', '.join([*SCENARIOS, *FAMILIES])}")
        if not sep:
            out.append(f"{SYNTH_PREFIX}{name}")
            continue
        split = {"train": TRAIN_SEEDS, "test": TEST_SEEDS}.get(seeds) if name == NAME else None
        m = _SEED_SPAN.match(seeds)
        if split is None and m is None:
            raise ValueError(f"--scenarios: bad seeds in {item!r}: expected SEED, FIRST-LAST"
                             + (" or train/test" if name == NAME else ""))
        span = split if split is not None else range(int(m[1]), int(m[2] or m[1]) + 1)  # type: ignore[index]
        if len(span) == 0:
            raise ValueError(f"--scenarios: empty seed range in {item!r}")
        out += [f"{SYNTH_PREFIX}{name}:{seed}" for seed in span]
    return out


def resolve(specs: list[str], *, home: Path | None, frames: int | None = None,
            store: Store | None = None, on_open: Callable[[SequenceRef, Sequence], None] | None = None
            ) -> list[SequenceRef]:
    """Each argument as a reference a worker can open; errors name the argument. Opens each sequence
    once here (cheap: no image is decoded) so a bad one fails before any job starts; ``on_open`` sees each
    folder or synthetic sequence so opened (e.g. to read a random scene's factors)."""
    refs: list[SequenceRef] = []
    own_store = None
    try:
        for spec in specs:
            if spec.startswith(SYNTH_PREFIX) or (not spec.startswith(SESSION_PREFIX) and Path(spec).is_dir()):
                seq = open_sequence_arg(spec, frames=frames)
                seq.first_box()  # a sequence without any GT box cannot be scored
                refs.append(SequenceRef(seq.name, spec, frames=frames if spec.startswith(SYNTH_PREFIX) else None,
                                        length=len(seq)))
                if on_open is not None:
                    on_open(refs[-1], seq)
                continue
            name = spec.removeprefix(SESSION_PREFIX)
            if store is None:
                own_store = store = Store(home if home is not None else default_home(), check=False)
            refs.append(session_ref(store, name))
    finally:
        if own_store is not None:
            own_store.close()
    names = [r.source for r in refs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"sequence given twice: {', '.join(repeated)}")
    return refs


def session_ref(store: Store, name: str) -> SequenceRef:
    """A store session with its current annotations (the store's error names known sessions)."""
    info = store.get_session(name)
    store.open_sequence(name)  # refuses a folder that is gone or no longer matches the session
    revision, annotations = store.snapshot(name)
    by_frame = {a.frame: a for a in annotations}
    gt = [gt_of(by_frame.get(i)) for i in range(info.frame_count)]
    if not any(g.state is GTState.BOX for g in gt):
        raise ValueError(f"session {name!r} has no annotated box ({len(annotations)} labelled frames): "
                         "nothing to start a tracker from or score it on")
    return SequenceRef(name, info.sequence_path, format=info.sequence_format, session=name, gt=tuple(gt),
                       gt_revision=revision, length=info.frame_count)


def with_tuned_preset(spec: TrackerSpec, name: str) -> TrackerSpec:
    """``spec`` with the parameter set ``ctrack tune --save NAME`` stored (default store) as preset ``name``.

    Errors name the presets and tuned sets there are. The store is only read, never created."""
    home = default_home()
    known = f"presets of {spec.name}: {', '.join(sorted({'default', *spec.presets}))}"
    if not (home / DB_NAME).is_file():
        raise ValueError(f"{spec.name} has no preset {name!r} ({known}; no session store at {home} for tuned sets, "
                         "set CTRACK_HOME)")
    with Store(home, check=False) as store:
        try:
            saved = store.studies.get_params(name)
        except StoreError:
            tuned = [p.name for p in store.studies.list_params() if p.tracker == spec.name]
            raise ValueError(f"{spec.name} has no preset or tuned parameter set {name!r} ({known}; tuned sets in "
                             f"{home}: {', '.join(tuned) or 'none'})") from None
    if saved.tracker != spec.name:
        raise ValueError(f"tuned parameter set {name!r} is for {saved.tracker}, not {spec.name}")
    return dataclasses.replace(spec, presets={**spec.presets, name: spec.params_from_dict(saved.params)})
