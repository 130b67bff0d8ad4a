"""Measured reliability of the session store: SIGKILL during writes, and concurrent processes + threads.

Run with ``-s`` to see the counts (kills, acknowledged edits, edits found); ``CTRACK_STORE_KILLS=200``
runs the SIGKILL test with more kills than the default 25::

    CTRACK_STORE_KILLS=200 pytest tests/test_store_reliability.py -s -k sigkill_never
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sessions.store import EditKind, Store
from tests.conftest import REPO
from tests.fixtures_readers import otb_copy

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

N_FRAMES = 20

# Prints "<edit id> <frame> <x>" for a single-frame edit and "<edit id> B <first frame> <x>" for a
# 5-frame batch, each line only after the call returned (= after COMMIT).
WRITER = r"""
import sys
from sessions.store import Label, Store
from tracker.types import BoxXYWH
home, name, tag = sys.argv[1], sys.argv[2], int(sys.argv[3])
out = sys.stdout
with Store(home) as s:
    k = 0
    while True:
        x = tag * 1_000_000 + k
        if k % 10 == 9:
            lo = k % 15
            e = s.apply_batch(name, {f: Label(BoxXYWH(x, f, 10, 10)) for f in range(lo, lo + 5)}, author=str(tag))
            out.write(f"{e.id} B {lo} {x}\n")
        else:
            f = k % 20
            e = s.set_box(name, f, (x, 0, 10, 10), author=str(tag))
            out.write(f"{e.id} {f} {x}\n")
        out.flush()
        k += 1
"""

# Threads of one process editing their own frames (and a shared batch range); prints every edit id.
CONCURRENT = r"""
import sys, threading
from sessions.store import Label, Store
from tracker.types import BoxXYWH
home, name, proc, n_threads, n_edits = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
lock = threading.Lock()
acked = []
errors = []
with Store(home) as s:
    def work(t):
        try:
            for k in range(n_edits):
                x = proc * 1_000_000 + t * 1_000 + k
                if k % 5 == 4:
                    e = s.apply_batch(name, {f: Label(BoxXYWH(x, f, 3, 3)) for f in range(12, 20)})
                else:
                    e = s.set_box(name, proc * 6 + t, (x, 0, 4, 4))
                with lock:
                    acked.append(e.id)
        except BaseException as err:
            errors.append(repr(err))
    threads = [threading.Thread(target=work, args=(t,)) for t in range(n_threads)]
    [t.start() for t in threads]
    [t.join() for t in threads]
print(" ".join(map(str, acked)))
print("ERRORS", errors, file=sys.stderr) if errors else None
sys.exit(1 if errors else 0)
"""


# Creates the database, migrates it and creates a session, announcing "ready" once imports are done
# (so the parent's kill lands in the store's own start-up) and "created" after create_session returned.
CREATOR = r"""
import sys
from sessions.store import Store
print("ready", flush=True)
with Store(sys.argv[1]) as s:
    s.create_session("fresh", sys.argv[2], import_gt=True)
    print("created", flush=True)
    for k in range(10_000):
        s.set_box("fresh", k % 10, (k, 0, 5, 5))
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture()
def home(tmp_path: Path) -> Path:
    seq = otb_copy(tmp_path / "data", "Couple", n_images=N_FRAMES)
    h = tmp_path / "home"
    with Store(h) as s:
        s.create_session("k", seq)
    return h


def _parse_acks(text: str) -> list[tuple[int, list[int], int]]:
    """(edit id, frames, x) per complete line; a line cut by the kill (no newline) was never acknowledged."""
    out = []
    lines = text.split("\n")
    for line in lines[:-1]:  # the last element is "" or a partial line
        parts = line.split()
        if parts[1] == "B":
            lo = int(parts[2])
            out.append((int(parts[0]), list(range(lo, lo + 5)), int(parts[3])))
        else:
            out.append((int(parts[0]), [int(parts[1])], int(parts[2])))
    return out


@pytest.mark.slow
def test_sigkill_never_loses_an_acknowledged_edit(home: Path) -> None:
    rng = random.Random(20261213)
    kills = int(os.environ.get("CTRACK_STORE_KILLS", "25"))
    acked: list[tuple[int, list[int], int]] = []
    during_startup = 0
    for round_ in range(kills):
        p = subprocess.Popen([sys.executable, "-c", WRITER, str(home), "k", str(round_ + 1)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
        assert p.stdout is not None
        if round_ % 5 == 0:
            # Some kills land anywhere from interpreter start-up through opening the store.
            time.sleep(rng.uniform(0.0, 0.5))
        else:
            first = p.stdout.readline()
            assert first.endswith(b"\n"), p.stderr.read().decode() if p.stderr else ""
            time.sleep(rng.uniform(0.0, 0.25))
            acked.extend(_parse_acks(first.decode()))
        os.kill(p.pid, signal.SIGKILL)
        rest, err = p.communicate(timeout=30)
        assert p.returncode == -signal.SIGKILL, err.decode()
        got = _parse_acks(rest.decode())
        if round_ % 5 == 0 and not got:
            during_startup += 1
        acked.extend(got)

    with Store(home) as s:
        assert s.integrity_check() == ["ok"]
        history = {e.id: e for e in s.history("k", limit=None)}
        missing = [a for a in acked if a[0] not in history]
        assert missing == []
        for edit_id, frames, x in acked:
            e = history[edit_id]
            assert e.kind is EditKind.EDIT and list(e.frames) == frames
            assert all(c.after is not None and c.after.box.x == x for c in e.changes)
        # Batches are all-or-nothing: every stored edit has all its frames.
        assert all(len(e.changes) == e.n_frames for e in history.values())
        assert s.revision("k") == len(history)
        current = {a.frame: a for a in s.annotations("k")}
        latest: dict[int, int] = {}
        for e in sorted(history.values(), key=lambda e: e.revision):
            for c in e.changes:
                latest[c.frame] = c.after.box.x
        assert {f: a.box.x for f, a in current.items()} == latest
    n_batches = sum(len(f) == 5 for _, f, _ in acked)
    print(f"\nSIGKILL test: {kills} kills ({during_startup} before the first commit), {len(acked)} acknowledged "
          f"edits ({n_batches} batches of 5 frames), {len(history)} edits stored "
          f"({len(history) - len(acked)} committed but not yet acknowledged when killed), 0 lost, integrity ok")


@pytest.mark.slow
def test_two_processes_and_threads_lose_nothing(home: Path) -> None:
    n_threads, n_edits = 4, 30
    procs = [subprocess.Popen([sys.executable, "-c", CONCURRENT, str(home), "k", str(i), str(n_threads), str(n_edits)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env()) for i in range(2)]
    acked: list[int] = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
        assert b"locked" not in err and b"busy" not in err
        acked += [int(v) for v in out.split()]
    assert len(acked) == 2 * n_threads * n_edits
    with Store(home) as s:
        history = s.history("k", limit=None, with_changes=False)
        ids = {e.id for e in history}
        assert set(acked) <= ids
        # Own frames were never skipped as "unchanged" (unique x each time), so all edits are there.
        assert len(ids) == len(acked) and s.revision("k") == len(acked)
        for proc in range(2):
            for t in range(n_threads):
                a = s.get_annotation("k", proc * 6 + t)
                assert a is not None and a.box.x == proc * 1_000_000 + t * 1_000 + (n_edits - 2)
        assert s.integrity_check() == ["ok"]


@pytest.mark.slow
def test_sigkill_while_creating_the_database(tmp_path: Path) -> None:
    """Killed while creating/migrating the file or the session: the store opens afterwards, and the
    session is either fully there (with its imported GT) or not there at all."""
    seq = otb_copy(tmp_path / "data", "Couple", n_images=10)
    rng = random.Random(5)
    outcomes = {"no session": 0, "session": 0}
    for round_ in range(8):
        home = tmp_path / f"h{round_}"
        p = subprocess.Popen([sys.executable, "-c", CREATOR, str(home), str(seq)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, env=_env())
        assert p.stdout is not None and p.stdout.readline() == b"ready\n"
        # "ready" to "created" takes ~0.2 s here (open, migrate, fingerprint 3 frames, import GT).
        time.sleep(rng.uniform(0.0, 0.35))
        os.kill(p.pid, signal.SIGKILL)
        out, _ = p.communicate(timeout=30)
        with Store(home) as s:
            assert s.integrity_check() == ["ok"]
            names = [x.name for x in s.list_sessions()]
            if b"created" in out:
                assert names == ["fresh"]
            if names:
                # The GT import (the oldest entry) is whole: all 10 frames or none.
                assert s.history("fresh", limit=None)[-1].n_frames == 10
                assert len(s.annotations("fresh")) == 10
                outcomes["session"] += 1
            else:
                outcomes["no session"] += 1
    print(f"\nstart-up kills: {outcomes}")


RACER = r"""
import sys
from sessions.store import Store
with Store(sys.argv[1]) as s:
    s.create_session("race" + sys.argv[3], sys.argv[2])
    for k in range(20):
        s.set_box("race" + sys.argv[3], k % 5, (k, 0, 5, 5))
"""


@pytest.mark.slow
def test_processes_creating_one_fresh_store_at_once(tmp_path: Path) -> None:
    """Three processes create (and migrate) the same new database file at the same moment."""
    seq = otb_copy(tmp_path / "data", "Couple", n_images=5)
    home = tmp_path / "fresh"
    procs = [subprocess.Popen([sys.executable, "-c", RACER, str(home), str(seq), str(i)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, env=_env()) for i in range(3)]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()
    with Store(home) as s:
        assert sorted(x.name for x in s.list_sessions()) == ["race0", "race1", "race2"]
        assert all(s.revision(f"race{i}") == 20 for i in range(3))


def test_a_second_store_in_the_process_keeps_the_first_ones_locks(tmp_path):
    """Opening (and closing) another Store on the same file in this process must not drop the locks the
    first one holds: fcntl locks are per process, so a plain open()/close() of the database file (the
    header check) released them, and another process's last close then deleted the WAL and its index
    under the first Store's connections ("disk I/O error" on the next connection; seen in the web tool
    after an auto-tune, whose progress poll opened a second Store)."""
    import threading

    home = tmp_path / "home"
    child = [sys.executable, "-c", f"from sessions.store import Store\nwith Store({str(home)!r}) as s: s.list_sessions()"]
    first = Store(home)
    first.list_sessions()
    for _ in range(2):
        with Store(home, check=False) as second:
            second.list_sessions()
        subprocess.run(child, check=True, cwd=REPO, timeout=120)
    assert (home / "ctrack.db-wal").exists() and (home / "ctrack.db-shm").exists()  # ours are still open
    seen: list[object] = []
    thread = threading.Thread(target=lambda: seen.append(len(first.list_sessions())))  # a new connection
    thread.start()
    thread.join(60)
    assert seen == [0]
    first.close()
