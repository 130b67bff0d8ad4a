"""Helpers of the Dask job tests: small sequences on disk, and a real `dask scheduler` + `dask worker`s on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence

BIN = Path(sys.executable).parent


def moving_target_sequence(root: Path, name: str, n: int, seed: int, size: tuple[int, int] = (96, 128),
                           colour_ext: str = ".png") -> Path:
    """A textured 20×16 target drifting over a textured background, with exact GT (CT can track it, imperfectly).

    ``colour_ext=".jpg"`` where the exact pixels do not matter: PNG encoding of the random texture is most of
    the time it takes to write a long sequence."""
    rng = np.random.default_rng(seed)
    h, w = size
    background = rng.integers(40, 200, (h, w, 3), dtype=np.uint8)
    target = rng.integers(0, 255, (16, 20, 3), dtype=np.uint8)
    vx, vy = rng.uniform(-1.5, 1.5, 2)
    frames = []
    for i in range(n):
        x = int(round(np.clip(50 + vx * i + 6 * np.sin(i / 5), 2, w - 22)))
        y = int(round(np.clip(40 + vy * i + 4 * np.cos(i / 7), 2, h - 18)))
        colour = background.copy()
        colour[y:y + 16, x:x + 20] = target
        depth = np.full((h, w), 2.0, np.float32)
        depth[y:y + 16, x:x + 20] = 1.2
        frames.append(Frame(i, colour, depth, i / 30.0, GroundTruth.box(x, y, 20, 16)))
    return write_sequence(root / name, name, 30.0, frames, colour_ext=colour_ext)


@contextmanager
def dask_cluster(tmp: Path, n_workers: int = 2, env: dict[str, str] | None = None) -> Iterator[str]:
    """A real scheduler and ``n_workers`` worker processes on 127.0.0.1 (random ports); yields the address.

    Each runs in its own session so cleanup can end exactly these processes (and their children)."""
    env = {**os.environ, **(env or {})}
    tmp.mkdir(parents=True, exist_ok=True)
    sched_file = tmp / "scheduler.json"
    procs: list[subprocess.Popen] = []
    logs = []

    def start(argv: list[str], log: str) -> None:
        f = open(tmp / log, "wb")
        logs.append(f)
        procs.append(subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      env=env, cwd=tmp, start_new_session=True))

    try:
        start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
               str(sched_file), "--dashboard-address", "127.0.0.1:0"], "scheduler.log")
        address = None
        deadline = time.monotonic() + 120
        while address is None:
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError(f"dask scheduler did not start: {(tmp / 'scheduler.log').read_text()[-2000:]}")
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                time.sleep(0.2)
        for i in range(n_workers):
            start([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1", "--name", f"w{i}",
                   "--host", "127.0.0.1", "--no-dashboard"], f"worker{i}.log")
        from distributed import Client

        with Client(address, timeout=60, set_as_default=False) as client:
            client.wait_for_workers(n_workers, timeout=180)
        yield address
    finally:
        for p in reversed(procs):
            _end_group(p)
        for f in logs:
            f.close()


def _end_group(p: subprocess.Popen) -> None:
    try:
        os.killpg(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        p.wait(timeout=20)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(timeout=20)


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True
