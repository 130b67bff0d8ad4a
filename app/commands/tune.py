"""``ctrack tune SESSIONS|SEQS... --tracker rgbd --params feedback.lambda0_px,... --trials 200 --folds 5``:
search the declared ranges of the chosen parameters with optuna's TPE, trials evaluated as Dask jobs.

* The ranges are the ``param()`` declarations (:mod:`app.jobs.space`; none is re-declared here).
  Both bounds positive and ≥ 2 decades apart: searched on a log scale. The first trial is the base set.
* Each trial runs every training sequence × seed; its objective (``--objective sr|auc``) is the mean over
  sequences, and its spread the standard deviation of the per-fold means of ``--folds`` folds over the
  sequences. Several trials are in flight at once (ask/tell), enough to keep every worker busy.
* Cross-validated score of the result: for each fold, the trial that is best on the other folds is
  scored on that fold; the mean over folds estimates how the search generalises to sequences it did not
  score on. ``--test`` sequences are never seen by the search: the best set and the base set are scored
  on them at the end, and the generalisation gap (CV − test) is stated in one line.
* ``--min-fps F``: trials whose median tracker fps is below F are infeasible (optuna's constraint).
* The study lives in the session store; each run is stored as it finishes, and every trial as it
  completes, so killing a tune and running the same command again continues it (``--trials`` is the
  total to reach, so a larger number extends a finished study).
* ``--save NAME``: the best set becomes a tuned parameter set (``--preset NAME`` in track/table/bench/
  sweep) and a parameter set NAME of every store session given (the web tool's Tune tab lists it).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
from dataclasses import dataclass, field
from typing import Any

from app.jobs import engine, inputs, space, study
from app.jobs.work import Job, SequenceRef
from sessions.records import RunRecord
from sessions.store import Store, default_home
from sessions.store.studies import StudyKind, TrialInfo, TrialState
from tracker import registry
from tracker.feedback import BAND_PARAMS

FORMAT = "ctrack.tune"
VERSION = 1
# The constants a user tunes by hand on rgbd (Table 1's band boundaries and γ0), when --params is not given.
RGBD_DEFAULT_PARAMS = (*(f"feedback.{b}" for b in BAND_PARAMS), "ct_kalman.ct.search_radius_px")
BASE_TRIAL = 0
# The optuna constraint of a trial (feasible when <= 0): --min-fps minus its fps, or 1 for an invalid point.
CONSTRAINT = "feasibility"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="optuna (TPE) over declared parameter ranges, k-fold CV over sequences, on Dask",
                       description=__doc__.split("\n\n")[0])
    study.add_arguments(p, default_seeds=2)
    p.add_argument("--params", default=None, metavar="PATH,PATH,...",
                   help="parameters to search (dotted paths or unique suffixes); rgbd default: "
                   + ",".join(RGBD_DEFAULT_PARAMS))
    p.add_argument("--trials", type=int, default=100, help="complete trials to reach (default 100)")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds over the sequences (default 5)")
    p.add_argument("--test", nargs="+", default=[], metavar="SEQ",
                   help="held-out sequences/sessions, scored only with the result and the base set")
    p.add_argument("--objective", choices=study.OBJECTIVES, default="sr", help="what is maximised (default sr)")
    p.add_argument("--min-fps", type=float, default=None, metavar="F", help="infeasible below F fps (median)")
    p.add_argument("--save", default=None, metavar="NAME", help="save the best set as parameter set NAME")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler and the fold split")
    p.add_argument("--in-flight", type=int, default=None, metavar="K",
                   help="trials evaluated at once (default: enough to keep every worker busy)")
    p.add_argument("--list-params", action="store_true", help="print the searchable parameters of --tracker")
    inputs.add_arguments(p)
    engine.add_arguments(p)
    p.set_defaults(run=run)


# ---- folds and scores -------------------------------------------------------------------------------


def make_folds(sources: list[str], k: int, seed: int) -> list[list[str]]:
    """``k`` folds of the sequences: shuffled with ``seed``, then dealt round-robin (sizes differ by ≤ 1)."""
    if k < 1:
        raise ValueError(f"--folds: expected >= 1, got {k}")
    if k > len(sources):
        raise ValueError(f"--folds {k}: only {len(sources)} training sequences (each fold needs one)")
    order = sorted(sources)
    random.Random(seed).shuffle(order)
    return [sorted(order[i::k]) for i in range(k)]


@dataclass(frozen=True)
class TrialScore:
    """A trial's objective over the training sequences: per sequence, per fold, mean and spread."""

    per_sequence: dict[str, float]
    fold_means: list[float]
    fps_median: float

    @property
    def mean(self) -> float:
        return statistics.fmean(self.per_sequence.values())

    @property
    def spread(self) -> float:
        return statistics.stdev(self.fold_means) if len(self.fold_means) > 1 else 0.0

    def on(self, sources: list[str]) -> float:
        return statistics.fmean(self.per_sequence[s] for s in sources)

    def as_json(self) -> dict[str, Any]:
        return {"mean": self.mean, "sd_folds": self.spread, "folds": self.fold_means,
                "fps_median": self.fps_median, "per_sequence": self.per_sequence}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrialScore:
        return cls(dict(d["per_sequence"]), list(d["folds"]), float(d["fps_median"]))


def score_trial(records: list[RunRecord], refs: list[SequenceRef], folds: list[list[str]], objective: str) -> TrialScore:
    summary = study.PointSummary.of(records, refs)
    per = {s.source: getattr(s, objective).mean for s in summary.sequences}
    per = {k: (0.0 if math.isnan(v) else v) for k, v in per.items()}
    return TrialScore(per, [statistics.fmean(per[s] for s in fold) for fold in folds], summary.fps_median)


def cross_validated(scored: list[tuple[int, TrialScore]], folds: list[list[str]]) -> float | None:
    """Mean over folds of the held-out fold's score of the trial that is best on the other folds."""
    if len(folds) < 2 or not scored:
        return None
    out = []
    for i, held in enumerate(folds):
        rest = [s for j, f in enumerate(folds) if j != i for s in f]
        _, pick = max(scored, key=lambda t: t[1].on(rest))
        out.append(pick.on(held))
    return statistics.fmean(out)


# ---- the search -------------------------------------------------------------------------------------


@dataclass
class _InFlight:
    number: int
    trial: Any  # optuna Trial
    point: dict[str, Any]
    expected: int
    records: dict[str, RunRecord] = field(default_factory=dict)
    failed: str | None = None


class Search:
    """One tune: the optuna study in memory, replayed from and written through to the store's study."""

    def __init__(self, args: argparse.Namespace, store: Store, refs: list[SequenceRef], dims: list[space.Dimension],
                 base: dict[str, Any], seeds: list[int], folds: list[list[str]], name: str) -> None:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.args, self.store, self.refs, self.dims = args, store, refs, dims
        self.base, self.seeds, self.folds, self.name = base, seeds, folds, name
        self.dists = {d.path: d.distribution() for d in dims}
        self.min_fps = args.min_fps
        sampler = optuna.samplers.TPESampler(
            seed=args.sampler_seed, multivariate=True, constant_liar=True,
            n_startup_trials=min(10, max(2, args.trials // 5)))
        self.optuna = optuna.create_study(direction="maximize", sampler=sampler)
        self.complete: list[tuple[int, TrialScore]] = []  # feasible complete trials
        self.evaluated = 0  # complete trials, feasible or under --min-fps (they count towards --trials)
        self.infeasible = 0  # of which under --min-fps
        self.invalid = 0  # sampled points the parameter checks refused (no job ran; not counted)
        self.failed: list[str] = []
        self.inflight: dict[int, _InFlight] = {}
        self.resume: list[tuple[int, dict[str, Any]]] = []
        self.next_number = BASE_TRIAL
        self.stored = {r.key: r for _, r in store.studies.runs(name)}
        self._replay(store.studies.trials(name))

    # A trial's point as optuna params: every searched path (the base value where a point omits one).
    def _params_of(self, point: dict[str, Any]) -> dict[str, Any]:
        return {d.path: point.get(d.path, _get(self.base, d.path)) for d in self.dims}

    def _replay(self, trials: list[TrialInfo]) -> None:
        import optuna

        for t in trials:
            self.next_number = max(self.next_number, t.number + 1)
            if t.state is TrialState.COMPLETE and t.summary is not None:
                score = TrialScore.from_json(t.summary["score"])
                constraint = self._constraint(score.fps_median)
                self.optuna.add_trial(optuna.trial.create_trial(
                    params=self._params_of(t.point), distributions=self.dists, value=score.mean,
                    user_attrs={"number": t.number}, constraints={CONSTRAINT: constraint}))
                self._count(t.number, score, constraint)
            elif t.state is TrialState.FAILED and t.summary is not None and t.summary.get("invalid"):
                self.optuna.add_trial(optuna.trial.create_trial(
                    params=self._params_of(t.point), distributions=self.dists, value=0.0,
                    user_attrs={"number": t.number}, constraints={CONSTRAINT: 1.0}))
                self.invalid += 1
            elif t.state is TrialState.RUNNING:
                self.resume.append((t.number, t.point))
        if not trials:
            self.resume.append((BASE_TRIAL, {d.path: _get(self.base, d.path) for d in self.dims}))
            self.next_number = BASE_TRIAL + 1
        for _, point in self.resume:
            self.optuna.enqueue_trial(self._params_of(point))

    def _constraint(self, fps: float) -> float:
        return 0.0 if self.min_fps is None else float(self.min_fps - fps)

    @property
    def goal(self) -> int:
        return self.args.trials

    def jobs_per_trial(self) -> int:
        return len(self.refs) * len(study.seeds_for(self.args.tracker, self.seeds))

    def ask(self) -> tuple[_InFlight, list[Job]] | None:
        """The next trial and its missing jobs, or None when it was settled without any (invalid point,
        or every run already stored)."""
        trial = self.optuna.ask(self.dists)
        if self.resume:
            number, _ = self.resume.pop(0)
        else:
            number, self.next_number = self.next_number, self.next_number + 1
        point = {d.path: trial.params[d.path] for d in self.dims}
        trial.set_user_attr("number", number)
        self.store.studies.start_trial(self.name, number, point)
        try:
            params = space.apply_point(self.args.tracker, self.base, point)
        except ValueError as err:
            # An invalid combination (e.g. λ0 ≥ λ1): the worst value, marked infeasible, so TPE learns the region.
            trial.set_constraint(CONSTRAINT, 1.0)
            self.optuna.tell(trial, 0.0)
            self.store.studies.finish_trial(self.name, number, TrialState.FAILED, None,
                                            {"invalid": str(err)})
            self.invalid += 1
            return None
        jobs = study.point_jobs(self.refs, self.args.tracker, params, point, self.seeds, keep_frames=False)
        flight = _InFlight(number, trial, point, len(jobs))
        for j in jobs:
            if j.key in self.stored:
                flight.records[j.key] = self.stored[j.key]
        missing = [j for j in jobs if j.key not in flight.records]
        self.inflight[number] = flight
        if not missing:
            self.settle(flight)
            return None
        return flight, missing

    def record(self, number: int, rec: RunRecord | None, failure: str | None) -> bool:
        """A job of trial ``number`` came back; True when that settled the trial."""
        flight = self.inflight.get(number)
        if rec is not None:
            self.store.studies.add_run(self.name, number, rec)
            self.stored[rec.key] = rec
        if flight is None:
            return False
        if rec is not None:
            flight.records[rec.key] = rec
        elif flight.failed is None:
            flight.failed = failure
        if flight.failed is not None or len(flight.records) == flight.expected:
            self.settle(flight)
            return True
        return False

    def settle(self, flight: _InFlight) -> None:
        import optuna

        del self.inflight[flight.number]
        if flight.failed is not None:
            self.optuna.tell(flight.trial, state=optuna.trial.TrialState.FAIL)
            self.store.studies.finish_trial(self.name, flight.number, TrialState.FAILED, None,
                                            {"failure": flight.failed})
            self.failed.append(f"trial {flight.number}: {flight.failed}")
            return
        score = score_trial(list(flight.records.values()), self.refs, self.folds, self.args.objective)
        constraint = self._constraint(score.fps_median)
        flight.trial.set_constraint(CONSTRAINT, constraint)
        self.optuna.tell(flight.trial, score.mean)
        self.store.studies.finish_trial(self.name, flight.number, TrialState.COMPLETE, score.mean,
                                        {"score": score.as_json(), "feasible": constraint <= 0})
        self._count(flight.number, score, constraint)

    def _count(self, number: int, score: TrialScore, constraint: float) -> None:
        self.evaluated += 1
        if constraint <= 0:
            self.complete.append((number, score))
        else:
            self.infeasible += 1

    def should_ask(self, n_workers: int) -> bool:
        """Whether to start another trial: fewer than --trials evaluated or under way, and room in flight."""
        limit = self.args.in_flight or max(2, math.ceil(2 * n_workers / max(1, self.jobs_per_trial())))
        if self.evaluated + len(self.inflight) >= self.goal or len(self.inflight) >= limit:
            return False
        if self.invalid > 10 * self.goal:
            raise ValueError(f"{self.invalid} sampled points were invalid parameter combinations; narrow the "
                             "search (--params)")
        if len(self.failed) > max(3, self.goal // 10):
            raise ValueError(f"{len(self.failed)} trials failed; first: {self.failed[0]}")
        return True

    def best(self) -> tuple[int, TrialScore] | None:
        return max(self.complete, key=lambda t: t[1].mean) if self.complete else None

    def run(self, eng: engine.Engine) -> None:
        def top_up() -> None:
            while self.should_ask(eng.n_workers):
                asked = self.ask()
                if asked is not None:
                    flight, jobs = asked
                    for j in jobs:
                        eng.submit(j, flight.number)

        top_up()
        for done in eng.stream(desc=f"tune {self.name}"):
            self.record(done.tag, done.record, None if done.failure is None else done.failure.reason)
            top_up()


def _get(d: dict[str, Any], path: str) -> Any:
    for part in path.split("."):
        d = d[part]
    return d


# ---- the command ------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    names = args.params.split(",") if args.params else (list(RGBD_DEFAULT_PARAMS) if args.tracker == "rgbd" else [])
    if args.list_params:
        for path, info in space.leaves(registry.get(args.tracker).params_type).items():
            if info.lo is not None and info.hi is not None or info.choices or info.type is bool:
                print(space.Dimension(path, info).describe())
        return 0
    if not names:
        raise ValueError("--params: name the parameters to search (see --list-params)")
    if not args.sequences:
        raise ValueError("give the training sessions or sequences to tune on")
    if args.trials < 1:
        raise ValueError(f"--trials: expected >= 1, got {args.trials}")
    dims = space.search_space(args.tracker, names)
    seeds = study.seed_list(args)
    base = study.base_params(args)
    with Store(args.home if args.home is not None else default_home(), check=False) as store:
        refs = inputs.resolve(args.sequences, home=args.home, frames=args.frames, store=store)
        test_refs = inputs.resolve(args.test, home=args.home, frames=args.frames, store=store) if args.test else []
        overlap = {r.source for r in refs} & {r.source for r in test_refs}
        if overlap:
            raise ValueError(f"--test repeats training sequences: {', '.join(sorted(overlap))}")
        folds = make_folds([r.source for r in refs], args.folds, args.sampler_seed)
        definition = {
            "tracker": args.tracker, "base": base, "space": [d.describe() for d in dims],
            "sequences": study.sequences_definition(refs), "test": study.sequences_definition(test_refs),
            "seeds": study.seeds_for(args.tracker, seeds), "folds": folds, "objective": args.objective,
            "min_fps": args.min_fps, "sampler_seed": args.sampler_seed,
        }
        name = args.study or study.default_name("tune", definition)
        info = store.studies.open(name, StudyKind.TUNE, definition)
        search = Search(args, store, refs, dims, base, seeds, folds, name)
        print(f"ctrack tune: study {info.name}: {search.evaluated} of {args.trials} trials already complete; "
              f"{_count(len(refs), 'sequence')} in {_count(len(folds), 'fold')} × "
              f"{_count(len(study.seeds_for(args.tracker, seeds)), 'seed')}; searching "
              + "; ".join(d.describe() for d in dims), file=sys.stderr)
        test_records: dict[str, list[RunRecord]] = {}
        with engine.Engine.from_args(args, label="ctrack tune") as eng:
            try:
                search.run(eng)
            except KeyboardInterrupt:
                print(f"ctrack tune: stopped; {len(search.complete)} complete trials are stored in study {name} — "
                      "run the same command to continue", file=sys.stderr)
                raise
            best = search.best()
            if best is None:
                raise ValueError(f"no feasible trial completed ({len(search.failed)} failed, {search.infeasible} "
                                 "under --min-fps)" + (f"; first failure: {search.failed[0]}" if search.failed else ""))
            best_point = _point_of(store, name, best[0])
            best_params = space.apply_point(args.tracker, base, best_point)
            if test_refs:
                test_records = evaluate_on_test(eng, store, name, test_refs, args.tracker, seeds,
                                                {"best": (best[0], best_point, best_params),
                                                 "base": (BASE_TRIAL, {}, base)})
        result = report(args, search, best, best_point, test_refs, test_records, name)
        if args.save:
            saved = store.studies.save_params(args.save, args.tracker, best_params, study=name,
                                              note=result["summary_line"])
            sessions = sorted({r.session for r in refs + test_refs if r.session})
            for s in sessions:
                store.save_params(s, args.save, args.tracker, best_params, note=result["summary_line"])
            result["json"]["saved"] = {"name": saved.name, "version": saved.version, "sessions": sessions}
            if not args.json:
                print(f"saved as parameter set {saved.name!r} (version {saved.version})"
                      + (f" and in sessions {', '.join(sessions)}" if sessions else "")
                      + f": --preset {saved.name} in track/table/bench/sweep")
    if args.json:
        print(json.dumps(result["json"], allow_nan=False))
    for line in search.failed:
        print(f"ctrack tune: failed: {line}", file=sys.stderr)
    return 0


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def _point_of(store: Store, name: str, number: int) -> dict[str, Any]:
    return next(t.point for t in store.studies.trials(name) if t.number == number)


def evaluate_on_test(eng: engine.Engine, store: Store, name: str, refs: list[SequenceRef], tracker: str,
                     seeds: list[int], sets: dict[str, tuple[int, dict[str, Any], dict[str, Any]]]
                     ) -> dict[str, list[RunRecord]]:
    """Run each named set on the test sequences (per-frame records kept), reusing stored runs."""
    stored = {r.key: r for _, r in store.studies.runs(name)}
    out: dict[str, list[RunRecord]] = {label: [] for label in sets}
    for label, (number, point, params) in sets.items():
        for j in study.point_jobs(refs, tracker, params, point, seeds, keep_frames=True):
            if j.key in stored:
                out[label].append(stored[j.key])
            else:
                eng.submit(j, (label, number))
    failures = []
    for done in eng.stream(desc="test"):
        label, number = done.tag
        if done.record is not None:
            store.studies.add_run(name, number, done.record)
            out[label].append(done.record)
        else:
            failures.append(done.failure.describe())
    if failures:
        raise ValueError(f"test runs failed: {failures[0]}" + (f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""))
    return out


def report(args: argparse.Namespace, search: Search, best: tuple[int, TrialScore], point: dict[str, Any],
           test_refs: list[SequenceRef], test_records: dict[str, list[RunRecord]], name: str) -> dict[str, Any]:
    number, score = best
    metric = "SR" if args.objective == "sr" else "AUC"
    fmt = (lambda v: f"{v:.1f}") if args.objective == "sr" else (lambda v: f"{v:.3f}")
    cv = cross_validated(search.complete, search.folds)
    base = next((s for n, s in search.complete if n == BASE_TRIAL), None)
    test = {label: study.PointSummary.of(recs, test_refs).mean(args.objective) for label, recs in test_records.items()}
    ordered = {d.path: point[d.path] for d in search.dims}
    lines = [f"best of {_count(len(search.complete), 'feasible trial')} (trial {number}): {space.format_point(ordered)}",
             f"  train, {_count(len(search.refs), 'sequence')}: {metric} {fmt(score.mean)} ± {fmt(score.spread)} over "
             f"{len(search.folds)} folds, {score.fps_median:.0f} fps"
             + (f"; base set {fmt(base.mean)}" if base is not None else "")]
    if cv is not None:
        lines.append(f"  cross-validated (picked on {len(search.folds) - 1} folds, scored on the held-out one): "
                     f"{metric} {fmt(cv)}")
    if test:
        lines.append(f"  test, {_count(len(test_refs), 'sequence')} never searched on: {metric} {fmt(test['best'])}; "
                     f"base set {fmt(test['base'])}")
        reference = cv if cv is not None else score.mean
        lines.append(f"generalisation gap: {'CV' if cv is not None else 'train'} {fmt(reference)} → test "
                     f"{fmt(test['best'])} = {fmt(reference - test['best'])} {metric} points; tuning changed test "
                     f"{metric} by {test['best'] - test['base']:+.{1 if args.objective == 'sr' else 3}f} over the base set")
    summary_line = (f"ctrack tune study {name}: train {metric} {fmt(score.mean)}"
                    + (f", CV {fmt(cv)}" if cv is not None else "")
                    + (f", test {fmt(test['best'])} (base {fmt(test['base'])})" if test else ""))
    if not args.json:
        print("\n".join(lines))
    trials = []
    for t in search.store.studies.trials(name):
        entry: dict[str, Any] = {"number": t.number, "point": t.point, "state": t.state.value, "value": t.value}
        if t.summary is not None:
            entry.update({k: v for k, v in t.summary.items() if k != "score"})
            if "score" in t.summary:
                entry["score"] = {k: v for k, v in t.summary["score"].items() if k != "per_sequence"}
        trials.append(entry)
    js = {
        "format": FORMAT, "version": VERSION, "study": name, "tracker": args.tracker, "objective": args.objective,
        "space": [d.describe() for d in search.dims], "folds": search.folds, "trials": trials,
        "best": {"trial": number, "point": point, "train": score.as_json(), "cv": cv,
                 "test": test.get("best"), "base_test": test.get("base"), "base_train": None if base is None else base.mean,
                 "gap": None if not test else (cv if cv is not None else score.mean) - test["best"]},
        "records": [r.to_json() for recs in test_records.values() for r in recs],
    }
    return {"json": js, "summary_line": summary_line}
