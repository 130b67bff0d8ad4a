"""The Dask engine with real components: a `dask scheduler` and two `dask worker` processes on loopback,
a LocalCluster, and one worker — the same sweep gives the same numbers on each; a worker killed under a
job gets that job retried (and reported after a second death); Ctrl+C and an unreachable scheduler."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli import main
from app.jobs.engine import Engine
from app.jobs.work import Job, SequenceRef
from tests.jobs_helpers import dask_cluster, group_alive, moving_target_sequence
from tracker import registry
from tracker.params import to_dict

# Several clusters start per test: generous limits, so they pass with both cores loaded by others.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def sequences(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("seqs")
    return [moving_target_sequence(root, f"s{i}", 30, seed=i) for i in range(2)]


@pytest.fixture(scope="module")
def long_sequence(tmp_path_factory) -> Path:
    """400 frames: a job on it runs long enough to be killed, or interrupted, while it runs."""
    return moving_target_sequence(tmp_path_factory.mktemp("long"), "long", 400, seed=7, size=(240, 320),
                                  colour_ext=".jpg")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[str]:
    """One real `dask scheduler` + 2 `dask worker`s for the module (slow to start on a loaded machine).
    allowed-failures 0: the scheduler hands a job lost with its worker back at once, so a retry is the
    engine's."""
    env = {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    with dask_cluster(tmp_path_factory.mktemp("cluster"), n_workers=2, env=env) as address:
        yield address


def _sweep(sequences: list[Path], home: Path, capsys, *where: str) -> dict:
    argv = ["sweep", *map(str, sequences), "--tracker", "ct", "--grid", "search_radius_px=8,16", "--seeds", "2",
            "--json", "--home", str(home), *where]
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def _numbers(result: dict) -> dict:
    """Every run's scores by its key (fps and timings differ from run to run; scores must not)."""
    return {json.dumps([r["source"], r["point"], r["seed"]]): (r["metrics"], r["frames"]["iou"])
            for r in result["records"]}


def test_sweep_on_a_real_cluster_matches_local_cluster_and_one_worker(sequences, cluster, tmp_path, capsys):
    on_cluster = _sweep(sequences, tmp_path / "h1", capsys, "--scheduler", cluster)
    local = _sweep(sequences, tmp_path / "h2", capsys, "--workers", "2")
    single = _sweep(sequences, tmp_path / "h3", capsys, "--workers", "1")
    assert len(on_cluster["records"]) == 2 * 2 * 2
    assert _numbers(on_cluster) == _numbers(local) == _numbers(single)
    means = [[(p["point"], p["mean"]["sr"], p["mean"]["auc"]) for p in r["points"]] for r in (on_cluster, local, single)]
    assert means[0] == means[1] == means[2]
    # Seeds matter for CT, so equal numbers are not an accident of a deterministic tracker.
    srs = {(r["point"]["search_radius_px"], r["source"]): [] for r in local["records"]}
    for r in local["records"]:
        srs[(r["point"]["search_radius_px"], r["source"])].append(json.dumps(r["frames"]["box"]))
    assert any(len(set(v)) > 1 for v in srs.values())


def _long_jobs(seq: Path, n_jobs: int) -> list[Job]:
    params = to_dict(registry.get("ct").default_params())
    return [Job(SequenceRef("long", str(seq)), "ct", params, seed) for seed in range(n_jobs)]


class _Killer(threading.Thread):
    """Kills (SIGKILL) the worker process running a job, ``times`` times: each time it waits for a job on a
    live worker, then for the scheduler to have seen that worker go. No fixed sleeps: on a loaded machine
    the scheduler may notice a death seconds later, and a dead worker must not be picked twice."""

    def __init__(self, eng: Engine, times: int) -> None:
        super().__init__(daemon=True)
        self.eng, self.times = eng, times
        self.killed: list[int] = []
        self.error: BaseException | None = None
        self.stopped = threading.Event()

    def run(self) -> None:
        try:
            deadline = time.monotonic() + 900
            while len(self.killed) < self.times and not self.stopped.is_set():
                assert time.monotonic() < deadline, f"no job to kill within 900 s (killed {self.killed})"
                alive = self._workers()
                busy = [addr for addr, keys in self.eng.client.processing().items() if keys and addr in alive]
                if not busy:
                    time.sleep(0.1)
                    continue
                try:
                    pid = self.eng.client.run(os.getpid, workers=busy[:1])[busy[0]]
                except Exception:  # noqa: BLE001 - it went between the two calls (its job finished?): look again
                    continue
                os.kill(pid, signal.SIGKILL)
                self.killed.append(pid)
                while busy[0] in self._workers():
                    assert time.monotonic() < deadline, f"the scheduler still lists {busy[0]}, killed 900 s ago"
                    time.sleep(0.1)
        except BaseException as err:  # noqa: BLE001 - re-raised by finish() on the test's thread
            self.error = err

    def _workers(self) -> set[str]:
        return set(self.eng.client.scheduler_info().get("workers", {}))

    def finish(self) -> list[int]:
        """Called once the jobs are done: stop looking, re-raise what went wrong; the pids killed."""
        self.stopped.set()
        self.join(60)
        if self.error is not None:
            raise self.error
        return self.killed


def test_a_job_whose_worker_dies_is_retried_once_and_reported_after_a_second_death(cluster, long_sequence, capsys):
    jobs = _long_jobs(long_sequence, 2)
    with Engine(scheduler=cluster, connect_timeout=60) as eng:
        eng.client.wait_for_workers(2, timeout=300)  # both, also after an earlier test's kills
        for j in jobs:
            eng.submit(j)
        killer = _Killer(eng, 1)
        killer.start()
        done = list(eng.stream())
        assert len(killer.finish()) == 1
    assert sorted(d.job.seed for d in done) == [0, 1]
    assert all(d.record is not None for d in done), [d.failure for d in done]
    assert "a worker died running ct on long seed" in capsys.readouterr().err

    with Engine(scheduler=cluster, connect_timeout=60) as eng:
        eng.submit(jobs[0])
        killer = _Killer(eng, 2)
        killer.start()
        done = list(eng.stream())
        assert len(killer.finish()) == 2
    assert len(done) == 1 and done[0].record is None
    assert "its worker died 2 times" in done[0].failure.reason


def test_local_workers_see_the_settings_of_their_run(monkeypatch):
    # Local workers are forked from a server started with the first cluster; each run's CTRACK_* still counts.
    def setting() -> str | None:
        return os.environ.get("CTRACK_FRAME_CACHE_MB")

    for value in ("64", "65"):
        monkeypatch.setenv("CTRACK_FRAME_CACHE_MB", value)
        with Engine(workers=1, verbose=False) as eng:
            assert list(eng.client.run(setting).values()) == [value]


def test_workers_undo_dasks_malloc_trim_setting(cluster):
    # `dask worker`'s nanny sets MALLOC_TRIM_THRESHOLD_=65536, which stops glibc raising its mmap threshold: each
    # 1 MiB array a tracker makes per frame became a fresh mmap, page-faulted in (trackers ran 2-3x slower in a
    # worker). A prepared worker reuses the freed memory instead: page faults, not time, are counted.
    def faults_of_1mib_arrays(prepare: bool) -> tuple[str | None, int]:
        import resource

        import numpy as np

        from app.jobs.work import prepare_worker

        if prepare:
            prepare_worker()
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(200):
            np.ones(1 << 17).sum()  # 1 MiB, touched
        return os.environ.get("MALLOC_TRIM_THRESHOLD_"), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    with Engine(scheduler=cluster, verbose=False) as eng:
        unprepared = list(eng.client.run(faults_of_1mib_arrays, False).values())
        prepared = list(eng.client.run(faults_of_1mib_arrays, True).values())
    assert len(prepared) == 2
    for (setting, faults_before), (_, faults_after) in zip(unprepared, prepared):
        assert setting == "65536" and faults_before > 200 * 200  # 256 pages per array, the setting's cost
        assert faults_after < 2000


@pytest.mark.timeout(600)  # a hung worker (cv2 thread pool across fork) must fail, not wait
def test_local_workers_start_with_the_trackers_kernels_compiled(sequences):
    # The fork server runs every built-in tracker once, so its forked workers don't each load CT's kernels (JIT:
    # numba's cache; or the ahead-of-time module) on their first job (a cv2 thread pool started there would have
    # hung them: the first job must finish).
    def kernels_not_ready() -> list[str]:
        import sys

        import tracker.ct

        if tracker.ct.KERNELS_AOT is not None:  # compiled ahead of time (scripts/build_kernels.py): loaded?
            return [] if tracker.ct.KERNELS_AOT.__name__ in sys.modules else [tracker.ct.KERNELS_AOT.__name__]
        from numba.core.registry import CPUDispatcher

        return [f"{name}.{attr}" for name, module in list(sys.modules.items()) if name.startswith("tracker.")
                for attr, value in vars(module).items() if isinstance(value, CPUDispatcher) and not value.signatures]

    with Engine(workers=1, verbose=False) as eng:
        kernels_before_any_job = list(eng.client.run(kernels_not_ready).values())
        params = to_dict(registry.get("rgbd").default_params())
        ref = SequenceRef(sequences[0].name, str(sequences[0]))
        done = list(eng.stream([Job(ref, "rgbd", params, 0, keep_frames=False)]))
    assert kernels_before_any_job == [[]]
    assert done[0].record is not None


def test_each_sequences_jobs_run_on_the_worker_that_decoded_it(sequences):
    """A table's seeds of one sequence run where that sequence was decoded, not on every worker (Dask alone
    hands each job to whichever worker is free). Work stealing is off here so that the placement is all
    that decides; with it on, an idle worker may still take a queued job."""
    import dask

    params = to_dict(registry.get("ct").default_params())
    refs = [SequenceRef(p.name, str(p)) for p in sequences]
    jobs = [Job(ref, "ct", params, seed, keep_frames=False) for ref in refs for seed in range(4)]
    with dask.config.set({"distributed.scheduler.work-stealing": False}), Engine(workers=2, verbose=False) as eng:
        records = [d.record for d in eng.stream(jobs)]
    workers_of: dict[str, set[str]] = {}
    for r in records:
        workers_of.setdefault(r.sequence, set()).add(r.worker)
    assert len(records) == len(jobs)
    assert all(len(w) == 1 for w in workers_of.values()), workers_of
    assert len(set.union(*workers_of.values())) == 2  # and both workers had a share


def test_an_unreachable_scheduler_is_one_line(sequences, capsys):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["table", "--trackers", "static", str(sequences[0]), "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--connect-timeout", "2"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_ctrl_c_cancels_cleanly(long_sequence, tmp_path):
    argv = [str(Path(sys.executable).parent / "ctrack"), "sweep", str(long_sequence), "--tracker", "ct", "--grid",
            "search_radius_px=8,12,16,20", "--seeds", "3", "--workers", "2", "--home", str(tmp_path / "home"),
            "--verbose"]  # its "running on a local cluster" line says the cluster is up
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                         start_new_session=True, text=True,
                         # The child's own SIGINT disposition, whatever the launching shell's (a terminal's Ctrl+C).
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.default_int_handler))
    try:
        deadline = time.monotonic() + 180
        err_lines = []
        while time.monotonic() < deadline:
            line = p.stderr.readline()
            err_lines.append(line)
            if "running on a local cluster" in line or not line:
                break
        assert any("running on a local cluster" in x for x in err_lines), "".join(err_lines)
        time.sleep(3)
        os.killpg(p.pid, signal.SIGINT)  # what Ctrl+C in a terminal does: the whole foreground group
        out, err = p.communicate(timeout=120)
        err = "".join(err_lines) + err
        assert p.returncode == 130, err
        assert "ctrack sweep: interrupted" in err
        assert "Traceback" not in err, err
        deadline = time.monotonic() + 60
        while group_alive(p.pid) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not group_alive(p.pid), "worker processes outlived ctrack"
    finally:
        if group_alive(p.pid):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)


def test_the_engine_benchmark_runs_as_the_readme_says(sequences):
    # scripts/bench_dask.py is how the README's overhead figure is measured: it must keep working with the engine.
    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_dask.py"
    out = subprocess.run([sys.executable, str(script), "--reps", "0", "--overhead-jobs", "3", str(sequences[0])],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "ms per job beyond the job's own time" in out.stdout
