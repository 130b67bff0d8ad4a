"""Browser-side helpers of the end-to-end tests: a tab on the tool and the gestures the tests use."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

FRAME_W, FRAME_H = 640, 480  # the bundled demo (synthetic Kinect scenario)


def wait_for(pred: Callable[[], object], what: str, timeout_s: float = 30.0) -> object:
    t_end = time.monotonic() + timeout_s
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def close_notifications(page) -> None:
    """Close the page's toasts: they sit over the canvas's top-left corner (a drag that starts on one is not a
    drag) and over the panel's buttons."""
    for close in page.locator(".mantine-Notification-closeButton").all():
        try:
            close.click(timeout=1000)
        except Exception:  # noqa: BLE001 - a toast may close itself meanwhile
            pass


class Tab:
    """One browser tab on the tool, with the few gestures the tests need."""

    def __init__(self, browser, url: str) -> None:
        self.page = browser.new_page(viewport={"width": 1400, "height": 800})
        self.page.goto(url)
        self.page.get_by_text("Connected").first.wait_for(timeout=30000)
        self.status().wait_for(timeout=30000)
        self.canvas = self.page.locator('canvas[data-engine^="three.js"]')
        self.canvas.wait_for(timeout=30000)
        time.sleep(0.5)  # the docked panel settles; the second camera message re-letterboxes
        self.close_notifications()

    def close_notifications(self) -> None:
        close_notifications(self.page)

    def status(self):
        return self.page.locator("p", has_text=re.compile(r"— frame \d+ / \d+")).first

    def status_text(self) -> str:
        return self.status().inner_text()

    def frame(self) -> int:
        return int(re.search(r"frame (\d+) /", self.status_text()).group(1))

    def wait_frame(self, index: int) -> None:
        wait_for(lambda: self.frame() == index, f"frame {index} (showing {self.frame()})")

    def blur(self) -> None:
        # viser ignores hotkeys while an input has focus.
        self.page.evaluate("document.activeElement && document.activeElement.blur()")

    def press(self, key: str) -> None:
        self.blur()
        self.page.keyboard.press(key)

    def goto_frame(self, index: int) -> None:
        self.fill_number("Frame", index)
        self.wait_frame(index)

    def number_box(self, label: str):
        """The number input in the row of the GUI element labelled ``label`` (a slider's number box too)."""
        return self.page.locator(
            f"xpath=//label[normalize-space(.)='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
            "//input[contains(@class,'mantine-NumberInput-input')]"
        ).first

    def field(self, label: str):
        """The (first visible) input in the row of the GUI element labelled ``label``."""
        return self.page.locator(
            f"xpath=//label[normalize-space(.)='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
        ).locator("visible=true").first

    def fill_number(self, label: str, value: float) -> None:
        box = self.number_box(label)
        box.fill(str(value))
        box.press("Enter")
        self.blur()

    frame_w, frame_h = FRAME_W, FRAME_H  # the open session's frame size

    def frame_to_css(self, x: float, y: float) -> tuple[float, float]:
        """Frame pixel on the colour half -> page coordinates, derived independently of the app's code:
        the 1280×480 side-by-side composite is fitted (letterboxed, centred) into the canvas."""
        bb = self.canvas.bounding_box()
        s = min(bb["width"] / (2 * self.frame_w), bb["height"] / self.frame_h)
        ox = (bb["width"] - 2 * self.frame_w * s) / 2
        oy = (bb["height"] - self.frame_h * s) / 2
        return bb["x"] + ox + x * s, bb["y"] + oy + y * s

    def drag_box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        # A toast that came up after the tab opened (viser's "Software WebGL rendering detected" shows
        # whenever the GL context is up, seconds later on a loaded machine; errors stay until closed)
        # covers the canvas's top-left corner, and a drag that starts on one draws nothing.
        self.close_notifications()
        a, b = self.frame_to_css(x0, y0), self.frame_to_css(x1, y1)
        self.page.mouse.move(*a)
        self.page.mouse.down()
        self.page.mouse.move(*b, steps=10)
        self.page.mouse.up()

    def settle(self, locator, what: str) -> None:
        """Wait until ``locator`` stops moving (a folder's open/close animation has finished)."""
        last: list[object] = [None]

        def still() -> bool:
            box = locator.bounding_box()
            same = box is not None and box == last[0]
            last[0] = box
            return same

        wait_for(still, what)

    def click_button(self, name: str) -> None:
        self.page.get_by_role("button", name=name, exact=True).first.click()

    def shot(self, artifacts: Path, name: str) -> None:
        self.page.screenshot(path=str(artifacts / f"e2e-{name}.png"))

    def close(self) -> None:
        self.page.close()


