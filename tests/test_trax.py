"""ctrack trax: the TraX loop against a real TraX client over pipes; trackers.ini; absent replies."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import pytest
from trax import FileImage, Rectangle
from trax.client import Client

from app.cli import main
from app.commands.trax import ABSENT_CONFIDENCE, Replier, write_config
from app.running import track
from sessions.readers import open_sequence
from tests.conftest import REPO
from tests.vot_clip import write_vot_clip
from tracker.types import BoxXYWH, StepResult

TRAX_PX_TOLERANCE = 5e-4  # TraX carries regions as float32


def _images(clip, i):
    name = f"{i + 1:08d}.png"
    return {"color": FileImage.create(str(clip / "color" / name)), "depth": FileImage.create(str(clip / "depth" / name))}


def _trax_session(clip, tracker: str, seed: int, inits: dict[int, BoxXYWH], n: int, *extra: str):
    """Run ``ctrack trax`` as the toolkit does (a child process, TraX on its stdin/stdout) and return
    per frame the reply's box and properties; ``inits[i]`` re-initialises at frame i with that box."""
    env = {**os.environ, "TRAX": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "trax", "--tracker", tracker, "--seed", str(seed), *extra],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=REPO, env=env,
                            bufsize=0)
    try:
        log: list[str] = []  # the server's non-TraX output; vot-trax's client needs a log callback
        client = Client(stream=(proc.stdin.fileno(), proc.stdout.fileno()), timeout=240, log=log.append)
        assert client.channels == ["color", "depth"]
        out = []
        for i in range(n):
            if i in inits:
                objects, _ = client.initialize(_images(clip, i), [(Rectangle.create(*inits[i]), {})], {})
            else:
                objects, _ = client.frame(_images(clip, i), {}, [])  # no new objects, as the toolkit sends
            region, props = objects[0]
            out.append((region.bounds(), props))
        client.quit()
        assert proc.wait(timeout=60) == 0
        return out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_trax_boxes_equal_ctrack_track(tmp_path):
    clip = write_vot_clip(tmp_path / "clip", n_frames=10)
    seq = open_sequence(clip)
    results, trace = tmp_path / "r.txt", tmp_path / "t.jsonl"
    assert main(["track", str(clip), "--tracker", "rgbd", "--seed", "3", "--out", str(results), "--trace", str(trace)]) == 0
    frames = [json.loads(line) for line in trace.read_text().splitlines()]  # full precision (results: 3 decimals)
    cli_boxes, scores = [BoxXYWH(*f["box"]) for f in frames], [f["score"] for f in frames]
    # A second initialisation at frame 6 (as a multistart experiment does) restarts the tracker: it
    # must then equal a ctrack run started there.
    restart = track(seq, "rgbd", seed=3, start=6, init_box=seq.ground_truth[6].box_xywh)
    expected = cli_boxes[:6] + restart.boxes[6:]
    expected_scores = scores[:6] + [r.score for r in restart.records]
    replies = _trax_session(clip, "rgbd", 3, {0: seq.ground_truth[0].box_xywh, 6: seq.ground_truth[6].box_xywh}, 10)
    for i, ((bounds, props), box, score) in enumerate(zip(replies, expected, expected_scores)):
        assert box is not None, f"frame {i}: the synthetic clip keeps the target in view"
        assert max(abs(a - b) for a, b in zip(bounds, box)) <= TRAX_PX_TOLERANCE, (i, bounds, box)
        if score is None:  # the initialisation frames
            assert "confidence" not in props, i
        else:
            assert float(props["confidence"]) == score, i


def test_absent_replies_empty_or_last_box_with_a_very_low_confidence():
    seen = StepResult(BoxXYWH(1, 2, 3, 4), 0.7)
    gone = StepResult(None, 0.1)
    empty, last = Replier("empty"), Replier("lastbox")
    assert empty.reply(seen) == last.reply(seen) == ((1.0, 2.0, 3.0, 4.0), {"confidence": "0.7"})
    assert empty.reply(gone) == ((0.0, 0.0, 0.0, 0.0), {})
    box, props = last.reply(gone)
    assert box == (1.0, 2.0, 3.0, 4.0) and float(props["confidence"]) == ABSENT_CONFIDENCE
    assert Replier("lastbox").reply(gone) == ((0.0, 0.0, 0.0, 0.0), {})  # nothing seen yet: nothing to repeat


def _config_args(**kw):
    base = {"tracker": "rgbd", "seed": 0, "absent": "empty", "params": None, "preset": "default", "name": None,
            "write_config": None}
    return argparse.Namespace(**{**base, **kw})


def test_write_config_adds_and_replaces_its_section_only(tmp_path, capsys):
    ini = tmp_path / "trackers.ini"
    ini.write_text("[other]\nprotocol = trax\ncommand = other-tracker\n\n[ctrack_rgbd]\ncommand = stale\n")
    assert main(["trax", "--tracker", "rgbd", "--seed", "2", "--absent", "lastbox", "--write-config", str(tmp_path)]) == 0
    assert "wrote [ctrack_rgbd]" in capsys.readouterr().err
    text = ini.read_text()
    assert text.startswith("[other]\nprotocol = trax\ncommand = other-tracker\n\n[ctrack_rgbd]\n")
    assert "stale" not in text and text.count("[ctrack_rgbd]") == 1
    section = dict(line.split(" = ", 1) for line in text.split("[ctrack_rgbd]\n")[1].splitlines())
    assert section["protocol"] == "trax" and section["label"] == "ctrack rgbd"
    assert section["command"].endswith("trax --tracker rgbd --seed 2 --absent lastbox")
    assert section["env_NUMBA_CACHE_DIR"] == str((tmp_path / ".ctrack-numba-cache").resolve())
    write_config(_config_args(write_config=tmp_path, tracker="ct", name="mine"))
    assert "[mine]" in ini.read_text() and "[ctrack_rgbd]" in ini.read_text()
    with pytest.raises(ValueError, match="--name"):
        write_config(_config_args(write_config=tmp_path, name="bad name"))
