"""Speed harness: a pytest-benchmark of CT's step (disabled by default: it only checks it runs) and ``ctrack bench``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from app.commands.bench import SWEEP_FEATURES, SWEEP_RADII, SpeedProbe
from sessions.evaluate import iou
from tracker import registry
from tracker.types import StepResult


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ct", "ct-kalman"])
def test_benchmark_ct_step_on_the_speed_probe(benchmark, name):
    probe = SpeedProbe(frames=4)
    frames = [probe.load_colour(i) for i in range(4)]
    tracker = registry.create(name, seed=0)
    tracker.init(frames[0], None, probe.ground_truth[0].box_xywh)
    i = iter(range(1, 10**9))
    steps: list[tuple[int, StepResult]] = []  # (frame, result) of every call the benchmark makes

    def step() -> StepResult:
        k = next(i) % 3 + 1
        steps.append((k, tracker.step(frames[k], None)))
        return steps[-1][1]

    benchmark(step)
    # What is timed is a step that tracks: the first one (2 frames after init, the target 4 px on) is on it.
    k, first = steps[0]
    assert first.box_xywh is not None and iou(first.box_xywh, probe.ground_truth[k].box_xywh) > 0.5


def test_speed_probe_is_the_speed_target_setting():
    probe = SpeedProbe(frames=400)
    assert probe.image_size == (640, 480)
    boxes = [g.box_xywh for g in probe.ground_truth]
    assert all(b.w == b.h == 80 and 0 <= b.x <= 560 and 0 <= b.y <= 400 for b in boxes)
    f = probe.load_colour(7)
    b = boxes[7]
    patch = f[int(b.y) : int(b.y + 80), int(b.x) : int(b.x + 80)]
    assert set(np.unique(patch)) <= {0, 255}  # the block texture sits exactly at the GT box


@pytest.mark.slow
def test_bench_json_reports_ratios_to_mil_and_sweeps(capsys, monkeypatch):
    import app.commands.bench as bench_cmd

    measured = []  # what the progress bar is handed: one item per measurement

    def recording_progress(iterable, **kwargs):
        items = list(iterable)
        measured.append((kwargs["desc"], len(items)))
        return items

    monkeypatch.setattr(bench_cmd, "_progress", recording_progress)
    code = main(["bench", "--trackers", "ct,mil", "--runs", "1", "--frames", "4", "--sweep", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert measured == [("bench rounds", 1)]  # progress moves between rounds, never inside a timed run
    assert out["image_wh"] == [640, 480] and out["frames"] == 4 and out["cv2_threads"] == 1
    rows = {(r["tracker"], r["setting"]): r for r in out["rows"]}
    mil = rows[("mil", "")]
    assert mil["ratio_to_mil"] == pytest.approx(1.0)
    ct = rows[("ct", "")]
    assert ct["ratio_to_mil"] == pytest.approx(ct["fps_excl"] / mil["fps_excl"])
    assert ct["fps_incl"] > 0 and ct["fps_incl_serial"] > 0 and ct["cpu_fps_excl"] > 0 and len(ct["runs_fps_excl"]) == 1
    assert ct["ratio_to_baseline"] is None and len(out["load_avg_before"]) == 3
    # The speed probe renders in memory: one decoder thread, so no separate one-thread figure.
    assert out["decode_workers"] == 1 and ct["fps_incl_one_decoder"] is None
    assert ct["fps_incl_no_cache"] is None  # nor a figure without the disk cache of decoded images
    settings = {s for (t, s) in rows if t == "ct" and s}
    assert settings == {f"search_radius_px={r:g}" for r in SWEEP_RADII} | {f"n_features={m}" for m in SWEEP_FEATURES}


def test_bench_rejects_bad_arguments(capsys):
    assert main(["bench", "--trackers", "nope"]) == 2
    assert "unknown tracker" in capsys.readouterr().err
    assert main(["bench", "--runs", "0"]) == 2
    assert "--runs" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_runs_trackers_with_a_params_file_over_their_preset(tmp_path, capsys):
    params = tmp_path / "narrow.json"
    params.write_text(json.dumps({"search_radius_px": 10.0}))
    code = main(["bench", "--trackers", "ct", "--preset", "ct=paper", "--params", f"ct={params}",
                 "--runs", "1", "--frames", "3", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    ran = out["params"]["ct"]
    assert ran["search_radius_px"] == 10.0  # the file's field
    assert ran["grey"] == "rgb2gray-on-bgr"  # the paper preset under it
    assert out["params_files"] == {"ct": str(params)} and out["presets"] == {"ct": "paper"}
    main(["bench", "--trackers", "ct", "--params", f"ct={params}", "--runs", "1", "--frames", "3"])
    assert "(default + narrow.json)" in capsys.readouterr().out


def test_bench_names_a_bad_params_file_or_a_tracker_it_does_not_run(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"search_radius_px": -5}')
    assert main(["bench", "--trackers", "ct", "--params", f"ct={bad}", "--runs", "1", "--frames", "3"]) == 2
    assert "search_radius_px" in capsys.readouterr().err
    assert main(["bench", "--trackers", "ct", "--params", f"mil={bad}", "--runs", "1", "--frames", "3"]) == 2
    assert "'mil' is not in --trackers" in capsys.readouterr().err


FAKE_BASELINE = """
import json, sys
paths = open(sys.argv[1]).read().split()
box = [int(v) for v in sys.argv[2:6]]
import cv2
assert all(cv2.imread(p) is not None for p in paths) and len(box) == 4
print("some log line")
print(json.dumps({"frames": len(paths), "fps": 100.0 * len(paths), "cpu_seconds": 0.5, "box": box}))
"""


@pytest.mark.slow
def test_bench_times_an_external_baseline_on_its_own_frames_in_the_same_rounds(tmp_path, capsys):
    fake = tmp_path / "fake_ct.py"
    fake.write_text(FAKE_BASELINE)
    import sys

    code = main(["bench", "--trackers", "ct", "--runs", "2", "--frames", "3", "--json",
                 "--baseline-cmd", f"{sys.executable} {fake} {{list}} {{box}}", "--baseline-name", "fake"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    base, ct = out["rows"]
    assert base["tracker"] == "fake" and base["fps_excl"] == 300.0 and base["cpu_fps_excl"] == 6.0
    assert len(base["runs_fps_excl"]) == 2 and base["ratio_to_baseline"] == pytest.approx(1.0)
    assert ct["ratio_to_baseline"] == pytest.approx(ct["fps_excl"] / 300.0)
    main(["bench", "--trackers", "ct", "--runs", "1", "--frames", "3",
          "--baseline-cmd", f"{sys.executable} {fake} {{list}} {{box}}"])
    assert "ct-cpp" in capsys.readouterr().out


def test_bench_says_what_is_wrong_with_a_baseline_command(tmp_path, capsys):
    args = ["bench", "--trackers", "ct", "--runs", "1", "--frames", "3", "--baseline-cmd"]
    assert main([*args, "/no/such/ct {list}"]) == 2
    assert "program not found: /no/such/ct" in capsys.readouterr().err
    assert main([*args, "echo {list}"]) == 2
    assert "expected a JSON line with 'fps'" in capsys.readouterr().err


def test_bench_on_files_reports_two_decoder_threads_one_and_the_ratio(tmp_path, capsys, monkeypatch):
    from sessions.synthetic.sequence import write_scenario

    monkeypatch.setenv("CTRACK_DECODE_CACHE", str(tmp_path / "decoded"))
    write_scenario("note", tmp_path / "note", seed=0, frames=30)
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1})  # as on two cores, whatever runs the test
    assert main(["bench", str(tmp_path / "note"), "--trackers", "ct", "--runs", "1", "--frames", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (ct,) = out["rows"]
    assert out["decode_workers"] == 2 and ct["fps_incl_one_decoder"] > 0 and ct["fps_incl"] > 0
    assert ct["fps_incl_no_cache"] > 0 and out["decode_cache"] == str(tmp_path / "decoded")
    assert main(["bench", str(tmp_path / "note"), "--trackers", "ct", "--runs", "1", "--frames", "4"]) == 0
    header, row = capsys.readouterr().out.splitlines()[1:3]
    assert "1 dec." in header and "no cache" in header and "dec/no" in header
    name, setting, excl, incl, one, serial, no_cache, ratio = row.split()[:8]
    assert (name, setting) == ("ct", "(default)") and float(one) > 0 and float(serial) > 0 and float(no_cache) > 0
    assert float(ratio) == pytest.approx(float(incl) / float(excl), abs=0.006)  # decoding included / excluded
