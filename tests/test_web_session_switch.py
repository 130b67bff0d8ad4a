"""Switching sessions on one server never leaks one session's frames, GT or runs into another (issue #19, bug 1).

Sessions of different lengths are opened in a random order (seeded, so a failure replays) on one
:class:`AppContext` wired as ``ctrack serve`` wires it (``app.tuning.extension.on_server``); after each
switch the tuning state's GT, start box, run boxes and a tracker run must all be the open session's.
Freshly created sessions all stand at the same store revision, which is what made a GT list cached
by revision alone pass for another session's.
"""

from __future__ import annotations

import random
import time
from types import SimpleNamespace

import pytest

from app.tuning import extension
from app.tuning.state import TuningState
from app.tuning.tune_panel import RunLayer
from app.web.context import AppContext, ClientView, ServeConfig
from sessions.store import RunStatus, Store
from sessions.store.types import gt_of
from sessions.synthetic import write_scenario

pytestmark = pytest.mark.slow  # left out of the quick loop (CONTRIBUTING: Running)

LENGTHS = {"short": (30, "note", 1), "mid": (36, "book", 2), "long": (42, "glove1", 3)}


class _NoServer:
    """What ``access.install`` asks of a viser server when there is no token: no policy."""


@pytest.fixture(scope="module")
def seq_dirs(tmp_path_factory):
    base = tmp_path_factory.mktemp("switch")
    out = {}
    for name, (n, scenario, seed) in LENGTHS.items():
        out[name] = base / name
        write_scenario(scenario, out[name], seed=seed, frames=n)
    return out


@pytest.fixture
def ctx(tmp_path, seq_dirs, monkeypatch):
    from app import auth

    monkeypatch.setattr(auth, "policy_of", lambda _server: None)
    monkeypatch.setattr(auth, "role_of_client", lambda _server, _client: auth.Role.EDITOR)
    store = Store(tmp_path / "home")
    for name, path in seq_dirs.items():
        store.create_session(name, path, import_gt=True)
    c = AppContext(ServeConfig(home=tmp_path / "home"), store)
    c.open_session("short")
    extension.on_server(c, _NoServer())
    c.tuning.debounce_s = 0.0
    yield c
    c.close()
    store.close()


def _wait_run(st: TuningState, session: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        cur = st.current
        if cur is not None and cur.done:
            return
        assert cur is None or not cur.run.error, cur.run.error
        time.sleep(0.02)
    raise AssertionError(f"run on {session} did not finish")


def _check_is(ctx: AppContext, name: str) -> None:
    st = ctx.tuning
    n = LENGTHS[name][0]
    assert ctx.session_name == name and ctx.n_frames == n
    want = [gt_of(a) for a in (ctx.store.get_annotation(name, i) for i in range(n))]
    assert st.gt() == want, f"tuning GT is not {name}'s"
    assert len(st.gt_absent()) == n
    first = next(i for i, g in enumerate(want) if g.box_xywh is not None)
    assert st.start_frame == first
    assert st.start_box(first) == want[first].box_xywh
    cur = st.current
    for layer in ctx.overlays:
        if isinstance(layer, RunLayer) and not layer.pinned:
            for i in (0, n - 1):
                rec = next((r for r in cur.records if r.index == i), None) if cur is not None else None
                want_box = [] if rec is None or rec.box_xywh is None else [tuple(rec.box_xywh)]
                drawn = layer.boxes(SimpleNamespace(ctx=ctx), i)  # type: ignore[arg-type]
                assert [tuple(b.box) for b in drawn] == want_box
    cur = st.current
    assert cur is None or cur.run.n_frames <= n


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_session_switches_never_mix_sessions(ctx, seed):
    rng = random.Random(seed)
    names = list(LENGTHS)
    started: dict[str, set[tuple[float, ...]]] = {n: set() for n in names}
    for step in range(8):
        name = rng.choice([n for n in names if n != ctx.session_name])
        if rng.random() < 0.5:  # an edit moves this session's revision ahead of the others'
            cur = ctx.session_name
            frame = rng.randrange(ctx.tuning.start_frame + 1, ctx.n_frames)  # the start box stays
            ctx.gt.set_absent(frame, f"tab-{step}")
            ctx.annotations_written(None)
            assert ctx.tuning.gt()[frame].box_xywh is None, f"edit on {cur} not seen"
        if rng.random() < 0.4:  # a run left going (or done) on the session being left
            started[ctx.session_name].add(tuple(ctx.tuning.run().request.init_box))
        ctx.open_session(name)
        _check_is(ctx, name)
        if rng.random() < 0.5:
            st = ctx.tuning
            started[name].add(tuple(st.run().request.init_box))
            _wait_run(st, name)
            _check_is(ctx, name)
            assert len(st.current.records) == LENGTHS[name][0] - st.start_frame
            assert st.current.series.covered.shape == (LENGTHS[name][0],)
    ctx.tuning.manager.wait_idle(120.0)
    # Every finished run the store holds covers its own session's frames from its start, from the
    # box the tuning state gave it (checked against that session's GT when it was submitted).
    for name in names:
        for info in ctx.store.list_runs(name):
            if info.status is RunStatus.FINISHED:
                assert info.n_frames == LENGTHS[name][0] - info.start_frame, (name, info)
                assert tuple(info.init_box) in started[name], (name, info.init_box, started[name])


class _Scene:
    def __init__(self) -> None:
        self.images = 0

    def set_background_image(self, _image, **_kwargs) -> None:
        self.images += 1


class _Client:
    def __init__(self, client_id: int) -> None:
        self.client_id = client_id
        self.scene = _Scene()
        self.notes: list[tuple] = []

    def add_notification(self, *args, **_kwargs):
        self.notes.append(args)
        return SimpleNamespace(remove=lambda: None)


def test_each_tab_has_its_own_session_and_cursor(ctx):
    """Issue #19 bug 2: opening a session in tab A switched tab B too (and left B a stale "Saved" line)."""
    from app.web.panels import panel_events

    a, b = ClientView(ctx, _Client(1)), ClientView(ctx, _Client(2))  # type: ignore[arg-type]
    for v in (a, b):
        ctx.views[v.client.client_id] = v
        panel_events(v)
        v.set_canvas(800.0, 400.0)
    b.goto(17)
    assert a.ctx.session_name == b.ctx.session_name == "short"
    a.ctx.open_session("long")
    assert (a.ctx.session_name, a.ctx.n_frames, a.index) == ("long", 42, 0)
    assert (b.ctx.session_name, b.ctx.n_frames, b.index) == ("short", 30, 17)  # B did not move
    assert b.ctx.gt is ctx.sessions["short"].gt and a.ctx.gt is ctx.sessions["long"].gt
    assert a.ctx.tuning.target is not b.ctx.tuning.target  # each session its own runs
    # A's edit on its session redraws A, not B (B's frame shows another session's frame numbers).
    shown_b = b.client.scene.images
    a.ctx.gt.set_absent(5, a.author)
    a.ctx.annotations_written(a)
    assert b.client.scene.images == shown_b
    # A new tab opens the session opened last; a session no tab has open is closed.
    c = ClientView(ctx, _Client(3))  # type: ignore[arg-type]
    assert c.ctx.session_name == "long"
    b.ctx.open_session("mid")
    assert set(ctx.sessions) == {"long", "mid"}
    for v in (a, b, c):
        ctx.views.pop(v.client.client_id, None)
        v.close()


def test_run_numbers_go_on_when_a_session_is_opened_again(ctx):
    """Issue #19 bug 8: run numbers restarted at #1 when a session was reopened."""
    import re

    def one_run() -> int:
        st = ctx.tuning
        st.run()
        _wait_run(st, ctx.session_name)
        return int(re.search(r"#(\d+)", st.current.label).group(1))

    first = one_run()
    ctx.open_session("mid")  # no tab has "short" open: closed, its run manager with it
    ctx.open_session("short")
    again = one_run()
    assert again > first
    assert again == max(r.id for r in ctx.store.list_runs("short"))
