"""The web tool's Auto-tune job (app.tuning.autotune): a real ``ctrack tune`` child on a session store,
its progress read from the study, cancel keeps the finished trials, Start again continues the study."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.tuning.autotune import AutoTune, AutoTuneRequest, TuneStatus, annotated_sessions
from app.tuning.autotune_panel import default_selection, searchable
from sessions.store import Store
from tests.e2e.ui import wait_for

pytestmark = pytest.mark.slow


def annotated_store(root: Path, names: tuple[str, str]) -> Path:
    """A store under ``root/home`` with two annotated 30-frame sessions (synthetic note and book)."""
    from sessions.synthetic import write_scenario

    home = root / "home"
    with Store(home) as store:
        for name, scenario, seed in zip(names, ("note", "book"), (0, 1)):
            write_scenario(scenario, root / name, seed=seed, frames=30)
            store.create_session(name, root / name, import_gt=True)
    return home


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    from sessions.synthetic import write_scenario

    root = tmp_path_factory.mktemp("autotune")
    home = annotated_store(root, ("first", "second"))
    with Store(home) as store:
        write_scenario("note", root / "unlabelled", seed=2, frames=30)
        store.create_session("unlabelled", root / "unlabelled")
    return home


@pytest.fixture(scope="module")
def store(home):
    with Store(home) as s:
        yield s


def _request(trials: int, save_as: str = "best-ct") -> AutoTuneRequest:
    return AutoTuneRequest(("first", "second"), "ct", ("search_radius_px", "learning_rate"), trials=trials,
                           folds=2, seeds=1, save_as=save_as, workers=1)


def test_only_annotated_sessions_are_offered(home):
    with Store(home) as store:
        assert [(c.name, c.label) for c in annotated_sessions(store)] == [
            ("first", "first (30 labelled)"), ("second", "second (30 labelled)")]


def test_the_searchable_parameters_are_the_declared_ranges():
    dims = {d.path: d for d in searchable("rgbd")}
    assert "feedback.lambda1_px" in dims and "λ1" in dims["feedback.lambda1_px"].describe()
    assert default_selection("rgbd", list(dims.values())) == {
        "feedback.lambda0_px", "feedback.lambda1_px", "feedback.eps0_px", "feedback.delta0", "feedback.delta1",
        "ct_kalman.ct.search_radius_px"}


@pytest.mark.parametrize("change, message", [
    ({"sessions": ()}, "pick at least one annotated session"),
    ({"params": ()}, "pick at least one parameter"),
    ({"folds": 3}, "folds must be between 1 and the number of sessions (2)"),
    ({"save_as": " "}, "give the parameter set a name"),
])
def test_a_bad_request_is_refused_before_anything_starts(store, change, message):
    from dataclasses import replace

    tune = AutoTune(store)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tune.start(replace(_request(3), **change))
    assert tune.progress.status is TuneStatus.IDLE


@pytest.mark.timeout(900)
def test_a_tune_reports_progress_saves_its_best_and_resumes_after_cancel(store, home):
    tune = AutoTune(store)
    seen: list[int] = []
    tune.listen(lambda p: seen.append(p.done))
    tune.start(_request(40))
    with pytest.raises(ValueError, match="already running"):
        tune.start(_request(40))
    wait_for(lambda: tune.progress.done >= 2, "two complete trials", timeout_s=600)
    tune.cancel()
    assert tune.wait(120)
    p = tune.progress
    assert p.status is TuneStatus.CANCELLED and p.study and p.done >= 2, p
    assert "Start again continues the study" in p.message
    kept = {t.number: t.value for t in p.trials}
    assert seen == sorted(seen) and max(seen) >= 2  # progress only grows

    tune.start(_request(p.done + 1))  # the same study, one more trial
    assert tune.wait(600)
    done = tune.progress
    assert done.status is TuneStatus.FINISHED, done.message
    assert done.study == p.study and done.done == p.done + 1
    assert all(t.value == kept[t.number] for t in done.trials if t.number in kept)  # finished trials kept
    assert done.saved == "best-ct" and done.result["saved"]["sessions"] == ["first", "second"]
    assert done.best is not None and done.best.value == max(v.value for v in done.trials)
    assert done.best_so_far()[-1] == done.best.value
    with Store(home) as store:
        assert store.studies.get_params("best-ct").tracker == "ct"
        assert store.get_params("first", "best-ct").params == store.studies.get_params("best-ct").params


def test_a_failing_tune_says_why_in_one_line(store):
    tune = AutoTune(store)
    tune.start(AutoTuneRequest(("first",), "ct", ("no_such_param",), trials=2, folds=1, seeds=1, save_as="x",
                               workers=1))
    assert tune.wait(300)
    p = tune.progress
    assert p.status is TuneStatus.FAILED and "no parameter 'no_such_param'" in p.message, p.message
