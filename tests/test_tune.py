"""ctrack tune and sweep: ranges from the param() metadata only, folds and the cross-validated score, a
killed tune resumed from its stored trials, the saved set used by table/track, the study store."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main
from app.commands.tune import RGBD_DEFAULT_PARAMS, TrialScore, cross_validated, make_folds
from app.jobs import space
from sessions.errors import StoreError
from sessions.store import Store
from sessions.store.studies import StudyKind, TrialState
from tests.jobs_helpers import group_alive, moving_target_sequence
from tracker import registry
from tracker.params import describe, to_dict

ROOT = Path(__file__).resolve().parents[1]


# ---- ranges come from the declarations ---------------------------------------------------------------


def test_search_space_is_the_declared_ranges():
    dims = space.search_space("rgbd", RGBD_DEFAULT_PARAMS)
    for dim in dims:
        owner: object = registry.get("rgbd").params_type
        *heads, leaf = dim.path.split(".")
        for h in heads:
            owner = next(i.type for i in describe(owner) if i.name == h)
        declared = next(i for i in describe(owner) if i.name == leaf)
        dist = dim.distribution()
        assert (dist.low, dist.high) == (declared.lo, declared.hi), dim.path
    assert [d.path for d in dims] == list(RGBD_DEFAULT_PARAMS)
    # A suffix resolves; a wrong name is refused with the close matches.
    assert space.resolve_path("rgbd", "ct.search_radius_px")[0] == "ct_kalman.ct.search_radius_px"
    with pytest.raises(ValueError, match="did you mean .*search_radius_px"):
        space.resolve_path("rgbd", "ct.radius_px")


_RANGE_CALLS = {"suggest_float", "suggest_int", "suggest_uniform", "suggest_loguniform", "FloatDistribution",
                "IntDistribution"}


def _numeric_ranges(path: Path) -> list[str]:
    """Calls that build a search range from a number written in the source (a re-declared range)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
            args = list(node.args) + [k.value for k in node.keywords if k.arg in ("low", "high")]
            if name in _RANGE_CALLS and any(isinstance(a, ast.Constant) and isinstance(a.value, (int, float))
                                            and not isinstance(a.value, bool) for a in args):
                found.append(f"{path.name}:{node.lineno}")
    return found


@pytest.mark.slow
def test_no_search_range_is_redeclared_outside_the_params():
    sources = sorted((ROOT / "app").rglob("*.py")) + sorted((ROOT / "sessions").rglob("*.py"))
    assert ROOT / "app" / "commands" / "tune.py" in sources
    assert [hit for p in sources for hit in _numeric_ranges(p)] == []


def test_the_range_check_sees_a_redeclared_range(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(trial):\n    return trial.suggest_float('feedback.lambda0_px', 0.0, 500.0)\n")
    assert _numeric_ranges(bad) == ["bad.py:2"]


def test_grid_values_outside_the_declared_range_are_refused():
    with pytest.raises(ValueError, match=r"feedback.lambda1_px: 5000 px is outside its declared range \[0, 1000\]"):
        space.parse_grid("rgbd", ["feedback.lambda1_px=20,5000"])
    axes = space.parse_grid("rgbd", ["lambda1_px=15,20", "ct.search_radius_px=25,50"])
    assert space.grid_points(axes) == [
        {"feedback.lambda1_px": a, "ct_kalman.ct.search_radius_px": b} for a in (15.0, 20.0) for b in (25.0, 50.0)]
    with pytest.raises(ValueError, match="λ0 < λ1"):
        space.apply_point("rgbd", to_dict(registry.get("rgbd").default_params()), {"feedback.lambda1_px": 5.0})


# ---- folds and the cross-validated score ------------------------------------------------------------


def test_folds_partition_the_sequences_evenly_and_reproducibly():
    sources = [f"s{i}" for i in range(11)]
    folds = make_folds(sources, 5, seed=3)
    assert sorted(s for f in folds for s in f) == sorted(sources)
    assert sorted(len(f) for f in folds) == [2, 2, 2, 2, 3]
    assert make_folds(sources, 5, seed=3) == folds and make_folds(sources, 5, seed=4) != folds
    with pytest.raises(ValueError, match="only 3 training sequences"):
        make_folds(sources[:3], 5, seed=0)


def test_cross_validated_score_picks_on_the_other_folds():
    folds = [["a"], ["b"]]
    # Trial 1 is best in-sample only thanks to 'a'; picked on 'b' alone, trial 2 wins, and scores 50 on 'a'.
    t1 = TrialScore({"a": 100.0, "b": 10.0}, [100.0, 10.0], 30.0)
    t2 = TrialScore({"a": 50.0, "b": 40.0}, [50.0, 40.0], 30.0)
    assert t1.mean > t2.mean
    # fold a held out: pick on b → t2, scores 50 on a; fold b held out: pick on a → t1, scores 10 on b.
    assert cross_validated([(1, t1), (2, t2)], folds) == pytest.approx((50.0 + 10.0) / 2)
    assert t1.spread == pytest.approx(63.6396, abs=1e-3)


# ---- a tune killed and run again continues ----------------------------------------------------------


@pytest.fixture(scope="module")
def train_test(tmp_path_factory):
    root = tmp_path_factory.mktemp("tune")
    train = [moving_target_sequence(root, f"t{i}", 24, seed=10 + i) for i in range(3)]
    test = [moving_target_sequence(root, "held", 24, seed=20)]
    return train, test


def _tune_argv(train, test, home, trials, *extra):
    return ["tune", *map(str, train), "--test", *map(str, test), "--tracker", "ct",
            "--params", "search_radius_px,learning_rate", "--trials", str(trials), "--folds", "3", "--seeds", "1",
            "--home", str(home), *extra]


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_a_killed_tune_resumes_from_its_stored_trials(train_test, tmp_path, capsys):
    train, test = train_test
    home = tmp_path / "home"
    argv = [str(Path(sys.executable).parent / "ctrack"), *_tune_argv(train, test, home, 6, "--workers", "2",
                                                                      "--in-flight", "1")]
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 400
        before = []
        while time.monotonic() < deadline and p.poll() is None:
            time.sleep(1)
            if (home / "ctrack.db").exists():
                with Store(home, check=False) as store:
                    studies = store.studies.list()
                    if studies:
                        before = [t for t in store.studies.trials(studies[0].name) if t.state is TrialState.COMPLETE]
            if len(before) >= 2:
                break
        assert p.poll() is None, p.stderr.read().decode()[-3000:]
        assert len(before) >= 2, "the tune did not complete two trials in time"
        os.killpg(p.pid, signal.SIGKILL)  # no chance to clean up: the store must already hold them
        p.wait(timeout=60)
    finally:
        if group_alive(p.pid):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=60)
    with Store(home, check=False) as store:
        name = store.studies.list()[0].name
        done_before = {t.number: t for t in store.studies.trials(name) if t.state is TrialState.COMPLETE}
        runs_before = {r.key: r.job_s for _, r in store.studies.runs(name)}
    assert len(done_before) >= 2

    assert main(_tune_argv(train, test, home, 6, "--workers", "1", "--json")) == 0
    captured = capsys.readouterr()
    assert f"{len(done_before)} of 6 trials already complete" in captured.err
    result = json.loads(captured.out)
    with Store(home, check=False) as store:
        after = {t.number: t for t in store.studies.trials(name)}
        runs_after = {r.key: r.job_s for _, r in store.studies.runs(name)}
    for number, t in done_before.items():  # finished trials are kept exactly, not recomputed
        assert (after[number].point, after[number].value, after[number].state) == (t.point, t.value, t.state)
    assert all(runs_after[k] == v for k, v in runs_before.items())
    assert sum(t.state is TrialState.COMPLETE for t in after.values()) == 6
    assert result["study"] == name and result["best"]["test"] is not None
    assert 0 in after and after[0].point == {"search_radius_px": 25.0, "learning_rate": 0.85}  # the base set first


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_saved_set_is_a_preset_for_table_and_a_param_set_of_the_sessions(train_test, tmp_path, capsys):
    train, test = train_test
    home = tmp_path / "home"
    with Store(home) as store:
        store.create_session("annotated", train[0], import_gt=True)
    args = _tune_argv(["session:annotated", *train[1:]], test, home, 3, "--workers", "2", "--save", "mine")
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "generalisation gap:" in out and "saved as parameter set 'mine'" in out
    # The same command again resumes the finished study (no new trials) and saves a second version; --json says so.
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["saved"] == {"name": "mine", "version": 2, "sessions": ["annotated"]}
    with Store(home) as store:
        saved = store.studies.get_params("mine")
        assert saved.version == 2 and store.get_params("annotated", "mine").params == saved.params
    os.environ["CTRACK_HOME"] = str(home)
    try:
        assert main(["table", "--trackers", "ct", str(test[0]), "--preset", "ct=mine", "--json", "--workers", "1"]) == 0
    finally:
        del os.environ["CTRACK_HOME"]
    row = json.loads(capsys.readouterr().out.splitlines()[0])
    assert row["records"][0]["params"] == saved.params
    assert set(row) >= {"sequence", "tracker", "seeds", "frames_scored", "sr", "cle", "auc", "p20", "fps_median"}


# ---- the study store --------------------------------------------------------------------------------


def test_a_study_is_refused_under_another_definition_and_keeps_the_first_record(tmp_path):
    from sessions.records import RunRecord

    with Store(tmp_path) as store:
        st = store.studies.open("s", StudyKind.SWEEP, {"tracker": "ct", "seeds": [0]})
        assert store.studies.open("s", StudyKind.SWEEP, {"tracker": "ct", "seeds": [0]}).id == st.id
        with pytest.raises(StoreError, match="different seeds"):
            store.studies.open("s", StudyKind.SWEEP, {"tracker": "ct", "seeds": [0, 1]})
        with pytest.raises(StoreError, match="is a sweep, not a tune"):
            store.studies.open("s", StudyKind.TUNE, {"tracker": "ct", "seeds": [0]})
        store.studies.start_trial("s", 0, {"x": 1})
        rec = RunRecord("a", "a", "ct", 0, {}, 0, 3, {m: 1 for m in ("sr", "cle", "auc", "p20", "n_scored",
                                                                       "n_absent_gt", "n_lost")},
                        10.0, 0.3, 0.4, "h:1", "v")
        assert store.studies.add_run("s", 0, rec) is True
        assert store.studies.add_run("s", 0, rec.__class__(**{**rec.__dict__, "job_s": 9.0})) is False
        assert [r.job_s for _, r in store.studies.runs("s")] == [0.4]
        store.studies.finish_trial("s", 0, TrialState.COMPLETE, 1.0, {"k": 2})
        assert store.studies.trials("s")[0].summary == {"k": 2}
        with pytest.raises(StoreError, match="another point"):
            store.studies.start_trial("s", 0, {"x": 2})
