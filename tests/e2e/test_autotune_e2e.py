"""Real-browser test of the Tune tab's Auto-tune (issue #17): pick sessions and parameters, start, watch
progress and the best-so-far curve, apply the best set to the open session; a viewer sees it read-only.
Then the Tune tab's success/precision plots of that run (issue #20)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sessions.store import Store
from tests.e2e.conftest import start_server
from tests.e2e.ui import wait_for
from tests.test_autotune import annotated_store

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TOKEN = "autotune-editor-1234"
VIEWER = "autotune-viewer-5678"


@pytest.fixture(scope="module")
def two_sessions(tmp_path_factory) -> Path:
    return annotated_store(tmp_path_factory.mktemp("autotune-e2e"), ("alpha", "beta"))


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": 1500, "height": 1000})
    page.goto(url)
    page.get_by_role("tab", name="Tune").wait_for(timeout=90_000)
    page.get_by_role("tab", name="Tune").click()
    page.get_by_text("Auto-tune", exact=True).first.click()
    page.get_by_role("button", name="Start auto-tune").wait_for(timeout=30_000)
    return page


def _input(page, label: str):
    """The input in the row of the GUI element labelled ``label`` (viser's labels are not <label for>)."""
    return page.locator(f"xpath=//label[normalize-space(.)='{label}']/ancestor::div[contains(@class,"
                        "'mantine-Flex-root')][1]//input").first


def _fill(page, label: str, value: object) -> None:
    box = _input(page, label)
    box.fill(str(value))
    box.press("Enter")


@pytest.mark.timeout(900)
def test_auto_tune_from_the_browser_saves_and_applies_the_best_set(browser, two_sessions):
    srv = start_server(two_sessions, "--session", "alpha", "--token", TOKEN, "--viewer-token", VIEWER)
    try:
        page = _open(browser, f"{srv.url.split('?')[0]}?token={TOKEN}")
        viewer = _open(browser, f"{srv.url.split('?')[0]}?token={VIEWER}")
        assert viewer.get_by_role("button", name="Start auto-tune").is_disabled()

        page.get_by_text("Sessions", exact=True).first.wait_for()
        page.get_by_label("beta (30 labelled)").check()
        assert page.get_by_label("alpha (30 labelled)").is_checked()  # the open session is picked already
        page.get_by_text("Parameters to search", exact=True).first.click()
        for label in page.get_by_role("checkbox", name=re.compile(r"^(feedback|ct_kalman|vrv)\.")).all():
            label.uncheck()
        page.get_by_label("feedback.lambda1_px").check()
        _fill(page, "Trials", 2)
        _fill(page, "Seeds", 1)
        _fill(page, "Workers", 1)
        _fill(page, "Save best as", "tuned-here")
        page.get_by_role("button", name="Start auto-tune").click()

        # Every tab sees the progress: the viewer's copy too.
        viewer.get_by_text(re.compile(r"running — \d of 2 trials complete")).first.wait_for(timeout=120_000)
        page.get_by_text(re.compile(r"finished — 2 of 2 trials complete")).first.wait_for(timeout=600_000)
        assert page.get_by_text("best so far", exact=True).first.is_visible()  # the curve's title
        assert "saved as parameter set 'tuned-here'" in page.get_by_text(re.compile("saved as parameter set")).first.inner_text()
        viewer.get_by_text(re.compile(r"finished — 2 of 2")).first.wait_for(timeout=30_000)
        assert viewer.get_by_role("button", name="Apply best and run").is_disabled()

        with Store(two_sessions, check=False) as store:
            tuned = store.studies.get_params("tuned-here")
            (study,) = [s for s in store.studies.list() if s.kind.value == "tune"]
            trials = store.studies.trials(study.name)
        assert tuned.tracker == "rgbd" and len([t for t in trials if t.state.value == "complete"]) == 2
        searched = {k for t in trials for k in t.point}
        assert searched == {"feedback.lambda1_px"}

        page.get_by_role("button", name="Apply best and run").click()
        try:
            page.get_by_text(re.compile(r"30/30 frames, done")).first.wait_for(timeout=300_000)
        except Exception:
            page.screenshot(path="/tmp/autotune-fail.png", full_page=True)
            print("\n".join(srv.errors[-40:]))
            print(page.get_by_text(re.compile(r"frames, ")).all_inner_texts())
            raise

        def stored() -> bool:
            with Store(two_sessions, check=False) as store:
                return any(p.name == "tuned-here" for p in store.list_params("alpha"))

        wait_for(stored, "the tuned set saved with the open session", timeout_s=30)

        # The run's success and precision curves, with the AUC and P@20 the store scored (issue #20).
        page.get_by_text("Success and precision", exact=True).first.click()
        legend = page.get_by_text(re.compile(r"B rgbd \(AUC")).first
        legend.wait_for(timeout=30_000)
        auc, p20 = map(float, re.search(r"AUC ([\d.]+), P@20 ([\d.]+) %", legend.inner_text()).groups())
        with Store(two_sessions, check=False) as store:
            metrics = store.list_runs("alpha")[-1].metrics
        assert auc == pytest.approx(metrics["auc"], abs=5e-4) and p20 == pytest.approx(metrics["p20"], abs=0.05)
        assert page.get_by_text("success plot", exact=True).first.is_visible()
        assert page.get_by_text("precision plot", exact=True).first.is_visible()
        page.close()
        viewer.close()
    finally:
        srv.stop()
