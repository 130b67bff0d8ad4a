"""Re-run latency of the tuning view: parameter change → complete result shown, on a real server.

    python -m app.tuning.latency --frames 600 --repeats 3 [--browser] [--drag 8]

Starts ``ctrack serve`` in-process on a synthetic 640×480 ``note`` sequence, runs ``rgbd`` once
(which also decodes the frames into the run cache), then moves λ0 back and forth ``--repeats``
times the way a slider release does (``TuningState.set_params``: debounced re-run from the start
frame) and waits for each complete result. With ``--browser`` a headless Chromium tab has the
Feedback tab open, so the measured time includes building and sending every tab's updates.
With ``--drag K`` each re-run is a drag: K intermediate values 40 ms apart, then the released
value; the latency is from the release (it waits out the debounce: the values were not resting).
Prints one line per re-run and the median; times are wall-clock on this machine (2 shared cores).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tracker", default="rgbd")
    ap.add_argument("--browser", action="store_true", help="keep a headless Chromium tab on the Feedback tab")
    ap.add_argument("--field", default="feedback.lambda0_px",
                    help="dotted parameter to move (a band threshold re-tracks incrementally; e.g. "
                    "ct_kalman.ct.learning_rate forces full re-runs)")
    ap.add_argument("--step", type=float, default=1.0, help="how far each re-run moves the field")
    ap.add_argument("--drag", type=int, default=0, metavar="K",
                    help="make each change a drag: K intermediate values 40 ms apart before the release")
    args = ap.parse_args(argv)

    from app.server import serve
    from app.web.context import ServeConfig
    from sessions.synthetic import write_scenario

    with tempfile.TemporaryDirectory() as tmp:
        seq_dir = Path(tmp) / f"note{args.frames}"
        write_scenario("note", seq_dir, seed=0, frames=args.frames)
        server = serve(ServeConfig(home=Path(tmp) / "home", port=0, sequence=seq_dir), None, block=False)
        pw = browser = None
        try:
            state = server.ctx.tuning
            if state.tracker != args.tracker:
                state.set_tracker(args.tracker)
            if args.browser:
                from playwright.sync_api import sync_playwright

                pw = sync_playwright().start()
                browser = pw.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                             args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page(viewport={"width": 1500, "height": 950})
                page.goto(server.url)
                page.get_by_role("tab", name="Feedback").click(timeout=90_000)
            t0 = time.perf_counter()
            state.run(debounce=False)
            _wait(state, 0, timeout_s=600)
            print(f"first run (decode {args.frames} frames + track): {time.perf_counter() - t0:.2f} s")
            base = state.params
            lat: list[float] = []
            from app.tuning.params_model import get_path
            from tracker.params import replace_path

            for k in range(args.repeats):
                sign = 1 if k % 2 == 0 else -1  # back and forth, as a user drags
                value = get_path(base, args.field) + sign * args.step * (k // 2 + 1)
                moved = replace_path(base, args.field, type(get_path(base, args.field))(value))
                n = len(state.latencies_s)
                prev = get_path(state.params, args.field)
                for j in range(1, args.drag + 1):  # the values a drag sends on its way to the release
                    mid = prev + (value - prev) * j / (args.drag + 1)
                    state.set_params(replace_path(base, args.field, type(prev)(mid)))
                    time.sleep(0.04)
                state.set_params(moved)  # = slider release: debounced re-run, replaces the shown run
                _wait(state, n, timeout_s=600)
                cur = state.current
                lat.append(state.latencies_s[-1])
                from_frame = cur.run.resumed_at if cur.run.resumed_at is not None else cur.run.request.start
                print(f"re-run {k + 1} ({args.field} = {value:g}): {lat[-1]:.2f} s request→shown (debounce "
                      f"{state.debounce_s:.2f} s, tracked frames {from_frame}..{len(cur.records) - 1}: "
                      f"{cur.run.stats.tracker_s:.2f} s at {cur.run.fps:.0f} fps)")
            print(f"median re-run latency over {len(lat)}: {statistics.median(lat):.2f} s"
                  f"{' (browser tab open)' if args.browser else ' (no browser)'}"
                  f"{f', drag of {args.drag} values' if args.drag else ', single change'}")
        finally:
            if browser is not None:
                browser.close()
            if pw is not None:
                pw.stop()
            server.stop()
    return 0


def _wait(state, n_latencies: int, timeout_s: float) -> None:
    """Until a run completes after the ``n_latencies`` already timed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if len(state.latencies_s) > n_latencies:
            return
        cur = state.current
        if cur is not None and cur.run.error:
            raise RuntimeError(cur.run.error)
        time.sleep(0.02)
    raise TimeoutError("run did not complete")


if __name__ == "__main__":
    raise SystemExit(main())
