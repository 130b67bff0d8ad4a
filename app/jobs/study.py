"""What ``sweep`` and ``tune`` share: the jobs of one parameter point, a study's definition and name,
storing each record the moment it arrives, and the per-point summary (SR/AUC/fps per sequence and mean).
"""

from __future__ import annotations

import hashlib
import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from app.jobs.work import Job, SequenceRef
from sessions.evaluate import SeedSummary
from sessions.records import RunRecord
from tracker import registry

OBJECTIVES = ("sr", "auc")


def seeds_for(tracker: str, seeds: Sequence[int]) -> list[int]:
    """All seeds for a randomised tracker; the first only for a deterministic one (the rest repeat it)."""
    return list(seeds) if registry.get(tracker).randomised else list(seeds[:1])


def point_jobs(refs: Iterable[SequenceRef], tracker: str, params: Mapping[str, Any], point: Mapping[str, Any],
               seeds: Sequence[int], *, keep_frames: bool) -> list[Job]:
    return [Job(ref, tracker, dict(params), seed, dict(point), keep_frames)
            for ref in refs for seed in seeds_for(tracker, seeds)]


def sequences_definition(refs: Sequence[SequenceRef]) -> list[dict[str, Any]]:
    """What identifies the inputs of a study: a session's GT revision is part of it (new labels, new study)."""
    return [{"source": r.source, "path": r.path, "frames": r.frames, "gt_revision": r.gt_revision} for r in refs]


def default_name(kind: str, definition: Mapping[str, Any]) -> str:
    """``sweep-<hash>``: the same command (same definition) finds the same study, and resumes it."""
    digest = hashlib.sha1(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:10]
    return f"{kind}-{digest}"


@dataclass(frozen=True)
class SequenceResult:
    sequence: str
    source: str
    sr: SeedSummary
    auc: SeedSummary
    fps_median: float

    def as_json(self) -> dict[str, Any]:
        def stats(s: SeedSummary) -> dict[str, Any]:
            return {"mean": _finite(s.mean), "sd": _finite(s.sd), "n": s.n}

        return {"sequence": self.sequence, "source": self.source, "sr": stats(self.sr), "auc": stats(self.auc),
                "fps_median": _finite(self.fps_median)}


@dataclass(frozen=True)
class PointSummary:
    """A point's runs per sequence (mean ± sd over seeds) and over sequences (mean of the per-sequence means)."""

    sequences: tuple[SequenceResult, ...]
    n_runs: int

    @classmethod
    def of(cls, records: Iterable[RunRecord], refs: Sequence[SequenceRef]) -> PointSummary:
        by_source: dict[str, list[RunRecord]] = {}
        n = 0
        for r in records:
            by_source.setdefault(r.source, []).append(r)
            n += 1
        out = []
        for ref in refs:
            runs = by_source.get(ref.source, [])
            if runs:
                out.append(SequenceResult(
                    ref.name, ref.source, SeedSummary.of([_metric(r, "sr") for r in runs]),
                    SeedSummary.of([_metric(r, "auc") for r in runs]),
                    statistics.median(r.fps for r in runs)))
        return cls(tuple(out), n)

    def mean(self, metric: str) -> float:
        values = [getattr(s, metric).mean for s in self.sequences if not math.isnan(getattr(s, metric).mean)]
        return statistics.fmean(values) if values else math.nan

    @property
    def fps_median(self) -> float:
        return statistics.median(s.fps_median for s in self.sequences) if self.sequences else math.nan

    def of_sequences(self, sources: Iterable[str]) -> PointSummary:
        wanted = set(sources)
        return PointSummary(tuple(s for s in self.sequences if s.source in wanted), self.n_runs)

    def as_json(self) -> dict[str, Any]:
        return {"mean": {"sr": _finite(self.mean("sr")), "auc": _finite(self.mean("auc")),
                         "fps_median": _finite(self.fps_median)},
                "sequences": [s.as_json() for s in self.sequences], "runs": self.n_runs}


def _metric(r: RunRecord, name: str) -> float:
    v = r.metrics.get(name)
    return math.nan if v is None else float(v)


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def format_rows(header: list[str], rows: list[list[str]], *, markdown: bool) -> str:
    """A plain aligned table (first column left, others right) or a Markdown one."""
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def fmt(r: list[str]) -> str:
        return "  ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, w) in enumerate(zip(r, widths)))

    return "\n".join([fmt(header), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows])


def add_arguments(p: Any, *, default_seeds: int) -> None:
    """The options ``sweep`` and ``tune`` share (inputs, tracker and base set, seeds, study, output)."""
    from pathlib import Path

    p.add_argument("sequences", nargs="*", metavar="SESSION|SEQ",
                   help="store sessions (their annotations are the GT), dataset folders and/or synth:NAME[:SEED]")
    p.add_argument("--tracker", required=True, help="tracker name: " + ", ".join(registry.names()))
    p.add_argument("--preset", default="default",
                   help="base parameter preset the points are laid over (or a set saved by `ctrack tune --save`)")
    p.add_argument("--base", type=Path, default=None, metavar="PARAMS.json",
                   help="base parameter file overriding the preset field by field")
    p.add_argument("--seeds", type=int, default=default_seeds, help="seeds per point of a randomised tracker")
    p.add_argument("--seed-base", type=int, default=0, help="first seed; seeds are base..base+K-1")
    p.add_argument("--study", default=None, metavar="NAME",
                   help="study name in the store (default: derived from the command, so rerunning it resumes)")
    p.add_argument("--json", action="store_true", help="print one JSON object (its runs under 'records')")


def base_params(args: Any) -> dict[str, Any]:
    from app.running import load_params
    from tracker.params import to_dict

    return to_dict(load_params(args.tracker, args.base, args.preset))


def seed_list(args: Any) -> list[int]:
    if args.seeds < 1:
        raise ValueError(f"--seeds: expected >= 1, got {args.seeds}")
    return list(range(args.seed_base, args.seed_base + args.seeds))
