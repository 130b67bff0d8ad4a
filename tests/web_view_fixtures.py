"""The fixtures of the web tool's no-browser tab tests (test_web_view.py, test_web_pointer.py): a
:class:`ClientView` on a real session store with a stand-in client that keeps the images the tab hands to
viser, and the player and annotation panels on a real viser server's GUI."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from app.web.context import AppContext, ClientView, ServeConfig
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store


N, W, H = 10, 320, 240  # wide enough that the "unlabelled" banner stays on the colour half


OCCLUDED = (7, 8)  # frames where something at 0.3 m covers the top-left box region


def depth_image(i: int = 0) -> np.ndarray:
    # A left-to-right ramp over the Kinect range with a hole of no readings: both depth pictures
    # then differ from column to column, and the hole must stay black in both.
    d = np.tile(np.linspace(0.6, 4.0, W, dtype=np.float32), (H, 1))
    d[200:220, 100:140] = 0.0
    if i in OCCLUDED:
        d[5:35, 5:35] = 0.3
    return d


class LocalStorage:
    """The page's side of the tab's round trips (``ClientView.page_round_trip``): each answer comes
    ``answer_s`` after the ask, and by then the page has taken every image sent before it."""

    def __init__(self) -> None:
        self.answer_s = 0.0
        self.untaken = self.most_untaken = self.round_trips = 0

    def image_sent(self) -> None:
        self.untaken += 1
        self.most_untaken = max(self.most_untaken, self.untaken)

    def get_item(self, key: str, timeout: float | None = None) -> None:
        time.sleep(self.answer_s)
        self.untaken = 0
        self.round_trips += 1


class Scene:
    def __init__(self, on_image=lambda: None) -> None:
        self.images: list[np.ndarray] = []
        self._on_image = on_image

    def set_background_image(self, image: np.ndarray, **_kwargs) -> None:
        self.images.append(image.copy())
        self._on_image()


class Client:
    client_id = 7

    def __init__(self) -> None:
        self.local_storage = LocalStorage()
        self.scene = Scene(self.local_storage.image_sent)
        self.notes: list[tuple] = []

    def add_notification(self, *args, **kwargs):
        self.notes.append(args)
        return SimpleNamespace(remove=lambda: None)  # the handle a progress notification updates


@pytest.fixture()
def view(tmp_path):
    img = np.full((H, W, 3), 90, np.uint8)
    frames = (Frame(i, img, depth_image(i), i / 30.0, GroundTruth.box(10, 10, 20, 20)) for i in range(N))
    seq = write_sequence(tmp_path / "seq", "seq", 30.0, frames, colour_ext=".png")
    store = Store(tmp_path / "home")
    store.create_session("v", seq)  # unlabelled: the test draws its own keyframes
    ctx = AppContext(ServeConfig(home=tmp_path / "home"), store)
    ctx.open_session("v")
    v = ClientView(ctx, Client())  # type: ignore[arg-type]
    yield v
    ctx.close()
    store.close()


class SceneWithEvents:
    """A real viser scene for the panels' mouse bindings; the images still go to the stand-in."""

    def __init__(self, events, images: Scene) -> None:
        self._events, self.images = events, images.images
        self._keep = images

    def set_background_image(self, image, **kwargs) -> None:
        self._keep.set_background_image(image, **kwargs)

    def __getattr__(self, name):
        return getattr(self._events, name)


@pytest.fixture()
def panels(view: ClientView):
    """The player and annotation panels, built on a real viser server's broadcast GUI (no browser)."""
    import viser

    from app.web.panels import AnnotatePanel, PlayerPanel

    server = viser.ViserServer(port=0, verbose=False)
    client = view.client
    client.gui = server.gui
    client.scene = SceneWithEvents(server.scene, client.scene)
    player, annotate = PlayerPanel(view), AnnotatePanel(view)
    view.panels += [player, annotate]
    yield view, player, annotate
    for p in view.panels:
        p.close()
    server.stop()


def wait(pred, what: str, timeout_s: float = 10.0):
    import time

    end = time.monotonic() + timeout_s
    while not (value := pred()):
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)
    return value
