"""Built-in textures: procedural "dead leaves" images, so the synthetic scenes need no photographs.

A dead-leaves image (Matheron; Lee, Mumford & Huang 2001) is a stack of random opaque shapes whose sizes
follow a power law (density ∝ r⁻³, the scale-invariant choice), each hiding what lies under it. Like a
photograph it has occlusion edges at every scale, a roughly 1/f² power spectrum, flat regions and
textured ones. Here each shape is a disc, ellipse or rotated rectangle of one colour, with a shading
ramp or, on some, an oriented sinusoidal grating (stripes, fabric, bark); a smooth illumination field
and sensor-like noise go over the whole. CT's features are unnormalised rectangle sums of grey, so what
matters to it is this low-frequency structure and its contrast; the colour tracker needs hue variety.

Palettes are named families of distinct hues (foliage, wood, …): a layer can be told to avoid another layer's family,
as photo textures avoid the target's sequence, so an occluder does not look like the target.
Everything is drawn from a ``numpy`` generator seeded by the caller: same seed, identical pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class Palette:
    """Hue centre and spread (OpenCV hue, 0–180), saturation and value ranges (0–255)."""

    hue: float
    hue_sd: float
    sat: tuple[float, float]
    val: tuple[float, float]


PALETTES: dict[str, Palette] = {
    "foliage": Palette(50.0, 14.0, (60.0, 200.0), (30.0, 200.0)),
    "stone": Palette(105.0, 20.0, (5.0, 70.0), (40.0, 235.0)),
    "wood": Palette(14.0, 8.0, (70.0, 210.0), (40.0, 230.0)),  # brick, wood, skin: one family (similar hues)
    "fabric": Palette(140.0, 25.0, (50.0, 220.0), (40.0, 230.0)),
    "sea": Palette(95.0, 10.0, (80.0, 230.0), (40.0, 220.0)),
    "mixed": Palette(90.0, 200.0, (20.0, 230.0), (20.0, 240.0)),  # any hue (the sd wraps the circle)
}

# Shape radii (px of the generated image): below R_MIN detail comes from gratings and noise; the largest
# shapes reach R_MAX_FRAC of the image's larger side. Density ∝ r^-SIZE_EXPONENT: 3 is scale-invariant
# (confetti-like at this resolution); a little less leaves the large, smooth regions photographs have.
# COVERAGE: painted area / image area, so that few pixels still show the base layer.
R_MIN = 4.0
R_MAX_FRAC = 0.45
SIZE_EXPONENT = 2.6
COVERAGE = 1.6
NEUTRAL_P = 0.4  # share of shapes desaturated to a trace of the palette's hue
GRATING_P = 0.35  # share of shapes (radius > GRATING_MIN_R) carrying a grating
GRATING_MIN_R = 6.0
NOISE_SD = 4.0  # grey levels, per channel
BLUR_SIGMA = 0.7  # px: the optics' blur, so edges are not one-pixel steps
ILLUMINATION = (0.7, 1.25)  # range of the smooth multiplicative shading field


def _radii(rng: np.random.Generator, n: int, r_max: float) -> npt.NDArray[np.float64]:
    """``n`` radii with density ∝ r^-SIZE_EXPONENT on [R_MIN, r_max] (inverse-CDF sampling)."""
    u = rng.random(n)
    e = 1.0 - SIZE_EXPONENT
    a: float = R_MIN**e  # float ** float is typed Any (it may be complex); both bases are positive here
    b: float = r_max**e
    return (a + u * (b - a)) ** (1.0 / e)


def _colours(rng: np.random.Generator, pal: Palette, n: int) -> npt.NDArray[np.float32]:
    hue = np.mod(pal.hue + pal.hue_sd * rng.standard_normal(n), 180.0)
    sat = rng.uniform(*pal.sat, n)
    # Most surfaces in photographs are nearly grey (asphalt, walls, shadows): a share of each palette's
    # shapes keeps only a trace of its hue, so a crop's mean colour is as muted as a photo crop's.
    sat = np.where(rng.random(n) < NEUTRAL_P, sat * 0.2, sat)
    val = rng.uniform(*pal.val, n)
    hsv = np.stack([hue, sat, val], axis=1).astype(np.float32)[:, None, :]
    hsv[..., 0] *= 2.0  # float HSV in OpenCV: hue in degrees
    hsv[..., 1:] /= 255.0
    bgr = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), dtype=np.float32)  # OpenCV keeps the dtype
    return bgr[:, 0, :] * np.float32(255.0)


def _fill(rng: np.random.Generator, h: int, w: int, c1: npt.NDArray[np.float32], r: float,
          grating: bool) -> npt.NDArray[np.float64]:
    """An h×w patch for one shape: a grating between c1 and a lighter/darker c2, or c1 with a shading ramp."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    theta = rng.uniform(0.0, np.pi)
    proj: npt.NDArray[np.float64] = xx * np.cos(theta) + yy * np.sin(theta)  # float32 grid × float64 scalars
    if grating:
        period = rng.uniform(3.0, max(4.0, r))
        shift = rng.uniform(-110.0, 110.0)
        wave = 0.5 + 0.5 * np.sin(proj * (2.0 * np.pi / period) + rng.uniform(0.0, 2.0 * np.pi))
        return c1[None, None, :] + (shift * wave)[:, :, None]
    slope = rng.uniform(-1.0, 1.0) * 40.0 / max(r, 1.0)  # up to ±40 grey levels across the shape's radius
    centred: npt.NDArray[np.float64] = proj - proj.mean()
    return c1[None, None, :] + (slope * centred)[:, :, None]


def _shape_mask(kind: int, cx: float, cy: float, r: float, aspect: float,
                angle: float, x0: int, y0: int, h: int, w: int) -> npt.NDArray[np.uint8]:
    mask = np.zeros((h, w), np.uint8)
    centre = (cx - x0, cy - y0)
    if kind == 0:
        cv2.ellipse(mask, (centre, (2.0 * r, 2.0 * r * aspect), angle), 255, -1, cv2.LINE_AA)
    else:
        pts = cv2.boxPoints((centre, (2.0 * r, 2.0 * r * aspect), angle))
        cv2.fillConvexPoly(mask, np.round(pts * 16).astype(np.int32), 255, cv2.LINE_AA, 4)
    return mask


def dead_leaves(height: int, width: int, palette: str, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    """A height×width BGR uint8 dead-leaves image in the named palette, every pixel drawn from ``rng``."""
    pal = PALETTES[palette]
    r_max = max(R_MAX_FRAC * max(height, width), 2.0 * R_MIN)
    # Draw sizes until the shapes' total area reaches COVERAGE × the image (aspect 0.35–1, mean ~0.68).
    radii = _radii(rng, 64, r_max)
    while (np.pi * 0.68 * radii**2).sum() < COVERAGE * height * width:
        radii = np.concatenate([radii, _radii(rng, radii.size, r_max)])
    n = int(np.searchsorted(np.cumsum(np.pi * 0.68 * radii**2), COVERAGE * height * width)) + 1
    radii = radii[:n]
    cx = rng.uniform(-0.1 * width, 1.1 * width, n)
    cy = rng.uniform(-0.1 * height, 1.1 * height, n)
    aspect = rng.uniform(0.35, 1.0, n)
    angle = rng.uniform(0.0, 180.0, n)
    kind = rng.integers(0, 2, n)
    colours = _colours(rng, pal, n + 1)
    has_grating = (rng.random(n) < GRATING_P) & (radii > GRATING_MIN_R)

    img = _fill(rng, height, width, colours[n], float(max(height, width)), grating=False)
    for i in range(n):
        r = float(radii[i])
        ext = r + 2.0
        x0, x1 = max(int(cx[i] - ext), 0), min(int(cx[i] + ext) + 1, width)
        y0, y1 = max(int(cy[i] - ext), 0), min(int(cy[i] + ext) + 1, height)
        if x1 <= x0 or y1 <= y0:
            continue
        mask = _shape_mask(int(kind[i]), float(cx[i]), float(cy[i]), r, float(aspect[i]), float(angle[i]),
                           x0, y0, y1 - y0, x1 - x0)
        alpha = (mask.astype(np.float32) / 255.0)[:, :, None]
        if not alpha.any():
            continue
        region = img[y0:y1, x0:x1]
        if has_grating[i] or r > 12.0:
            fill = _fill(rng, y1 - y0, x1 - x0, colours[i], r, grating=bool(has_grating[i]))
        else:
            fill = colours[i][None, None, :]
        region *= 1.0 - alpha
        region += alpha * fill

    # Smooth illumination: a few random low-frequency cosines, mapped into the ILLUMINATION range.
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    field = np.zeros((height, width), np.float32)
    for _ in range(3):
        k = rng.uniform(0.3, 1.5) * 2.0 * np.pi / max(height, width)
        th = rng.uniform(0.0, np.pi)
        field += np.cos(k * (xx * np.cos(th) + yy * np.sin(th)) + rng.uniform(0.0, 2.0 * np.pi))
    lo, hi = ILLUMINATION
    img *= (lo + (hi - lo) * (field / 6.0 + 0.5))[:, :, None]
    img = np.asarray(cv2.GaussianBlur(img, (0, 0), BLUR_SIGMA), dtype=np.float64)  # OpenCV keeps the dtype
    img += rng.normal(0.0, NOISE_SD, img.shape).astype(np.float32)
    return np.clip(img + 0.5, 0.0, 255.0).astype(np.uint8)
