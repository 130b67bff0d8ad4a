"""Textures of the synthetic scenes: the built-in procedural ones (the default) and photographs from any folder."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.cli import main
from sessions.errors import DatasetError
from sessions.synthetic import make_scenario
from sessions.synthetic.procedural import PALETTES, dead_leaves
from sessions.synthetic.textures import TEXTURES_ENV, BuiltinTextures, TextureSource, texture_source


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float64)


def test_dead_leaves_is_a_function_of_its_seed() -> None:
    a = dead_leaves(120, 160, "wood", np.random.default_rng(7))
    b = dead_leaves(120, 160, "wood", np.random.default_rng(7))
    c = dead_leaves(120, 160, "wood", np.random.default_rng(8))
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8
    assert a.tobytes() == b.tobytes()
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 10  # another seed, another image


@pytest.mark.parametrize("palette", list(PALETTES))
def test_dead_leaves_has_natural_image_statistics(palette: str) -> None:
    img = dead_leaves(240, 320, palette, np.random.default_rng(3))
    g = _grey(img)
    assert 25.0 < g.std() < 90.0  # contrast of a textured photograph, neither flat nor saturated
    # Edges: a fair share of pixels on a strong gradient, but most of the image smooth (regions, not noise).
    mag = np.hypot(cv2.Sobel(g, cv2.CV_64F, 1, 0), cv2.Sobel(g, cv2.CV_64F, 0, 1))
    strong = float((mag > 100).mean())
    assert 0.02 < strong < 0.4, strong
    # Power falls with spatial frequency roughly as a photograph's (~1/f^2): compare two octaves.
    spec = np.abs(np.fft.fftshift(np.fft.fft2(g - g.mean()))) ** 2
    yy, xx = np.indices(spec.shape)
    r = np.hypot(yy - spec.shape[0] / 2, xx - spec.shape[1] / 2)
    low, high = spec[(r >= 8) & (r < 16)].mean(), spec[(r >= 32) & (r < 64)].mean()
    slope = np.log(low / high) / np.log(4.0)
    assert 1.3 < slope < 3.5, slope
    # Colour varies: hue differs across the image in every palette, a lot in 'mixed'.
    assert img.reshape(-1, 3).std(axis=0).min() > 15.0


def test_builtin_crops_keep_the_crop_contract() -> None:
    src = BuiltinTextures()
    tex, family = src.crop(np.random.default_rng(0), 1.5, (0.3, 0.6), min_grey_sd=28.0)
    h, w = tex.levels[0].shape[:2]
    assert family in PALETTES and tex.source.startswith(f"builtin dead-leaves {family} seed ")
    assert w / h == pytest.approx(1.5, rel=0.05) and 0.3 * 288 - 1 <= h <= 0.6 * 288 + 1
    assert _grey(tex.levels[0]).std() >= 28.0
    assert [lv.shape[0] for lv in tex.levels] == sorted((lv.shape[0] for lv in tex.levels), reverse=True)
    # exclude: a layer avoids the families it is told to (as photo crops avoid the target's sequence).
    others = frozenset(PALETTES) - {"stone"}
    for k in range(5):
        assert src.crop(np.random.default_rng(k), 1.0, (0.1, 0.2), 8.0, exclude=others)[1] == "stone"


@pytest.mark.slow
def test_builtin_is_the_default_and_scenes_are_deterministic(monkeypatch) -> None:
    monkeypatch.delenv(TEXTURES_ENV, raising=False)
    assert isinstance(texture_source(), BuiltinTextures)
    a, b = make_scenario("glove1", seed=4, frames=30), make_scenario("glove1", seed=4, frames=30)
    assert a.source["textures"] == b.source["textures"]
    assert all(v.startswith("builtin dead-leaves ") for v in a.source["textures"].values())
    assert a.render(12).colour_bgr.tobytes() == b.render(12).colour_bgr.tobytes()
    c = make_scenario("glove1", seed=5, frames=30)
    assert c.source["textures"]["target"] != a.source["textures"]["target"]


def _photo_folder(root, rng: np.random.Generator):
    """Photographs in no dataset layout: nested folders, mixed extensions, a non-image file."""
    (root / "trip" / "day2").mkdir(parents=True)
    for i, rel in enumerate(("a.jpg", "trip/b.PNG", "trip/day2/c.jpeg")):
        img = dead_leaves(200, 260, list(PALETTES)[i], rng)
        cv2.imwrite(str(root / rel), img)
    (root / "trip" / "notes.txt").write_text("not an image")
    return root


@pytest.mark.slow
def test_photographs_from_any_folder(tmp_path) -> None:
    folder = _photo_folder(tmp_path / "photos", np.random.default_rng(1))
    src = TextureSource(folder)
    assert sorted(src.images) == ["a.jpg", "trip"]  # one group per top-level folder or loose image
    assert len(src.images["trip"]) == 2
    seq = make_scenario("book", seed=2, frames=30, texture_dir=folder)
    assert all(" crop " in v for v in seq.source["textures"].values())
    assert seq.render(3).colour_bgr.shape == (480, 640, 3)
    again = make_scenario("book", seed=2, frames=30, texture_dir=folder)
    assert again.render(3).colour_bgr.tobytes() == seq.render(3).colour_bgr.tobytes()


def test_ctrack_textures_env_selects_photographs(tmp_path, monkeypatch) -> None:
    folder = _photo_folder(tmp_path / "photos", np.random.default_rng(2))
    monkeypatch.setenv(TEXTURES_ENV, str(folder))
    assert isinstance(texture_source(), TextureSource)
    assert " crop " in make_scenario("note", seed=0, frames=30).source["textures"]["target"]
    monkeypatch.setenv(TEXTURES_ENV, str(tmp_path / "empty"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"empty: no \.jpg/\.jpeg/\.png images.*\(from \$CTRACK_TEXTURES\)"):
        make_scenario("note", seed=0, frames=30)


@pytest.mark.slow
def test_synth_textures_flag(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.delenv(TEXTURES_ENV, raising=False)
    folder = _photo_folder(tmp_path / "photos", np.random.default_rng(3))
    assert main(["synth", "book", "--out", str(tmp_path / "s"), "--frames", "30", "--textures", str(folder)]) == 0
    meta = (tmp_path / "s" / "sequence.json").read_text()
    assert "crop" in meta and "builtin" not in meta
    capsys.readouterr()
    (tmp_path / "none").mkdir()
    (tmp_path / "none" / "readme.txt").write_text("x")
    assert main(["synth", "book", "--out", str(tmp_path / "t"), "--frames", "30", "--textures",
                 str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none: no .jpg/.jpeg/.png images" in err[0], err
    assert not (tmp_path / "t").exists()
    assert main(["synth", "book", "--out", str(tmp_path / "u"), "--frames", "30", "--textures",
                 str(tmp_path / "missing")]) == 2
    assert "missing: texture folder does not exist" in capsys.readouterr().err
