"""sessions.atomic: the one atomic text writer of results files, exported GT and reports."""

from __future__ import annotations

import os
import stat

import pytest

from sessions.atomic import write_text_atomic


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_the_file_gets_the_permissions_of_a_plain_open(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_text_atomic(tmp_path / "sub" / "out.txt", "1,2,3,4\n")
    finally:
        os.umask(old)
    path = tmp_path / "sub" / "out.txt"
    assert path.read_text() == "1,2,3,4\n" and stat.S_IMODE(path.stat().st_mode) == mode


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = tmp_path / "gt.txt"
    path.write_text("old\n")

    with pytest.raises(TypeError):
        write_text_atomic(path, 42)  # type: ignore[arg-type] - fails inside the write
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["gt.txt"]


def test_the_results_writer_and_gt_export_use_it(tmp_path):
    from sessions.results import write_results
    from tracker.types import BoxXYWH

    old = os.umask(0o022)
    try:
        write_results(tmp_path / "r.txt", [BoxXYWH(1, 2, 3, 4), None], origin=1)
    finally:
        os.umask(old)
    assert (tmp_path / "r.txt").read_text() == "2,3,3,4\nnan,nan,nan,nan\n"
    assert stat.S_IMODE((tmp_path / "r.txt").stat().st_mode) == 0o644
