"""Procedural, seeded gray textures with real corners (bricks, windows, slabs, markings, posters...).

Every texture is a float32 image in [0, 1] that tiles seamlessly (the noise is periodic, so ``repeat``
wrapping shows no seams), built from multi-octave value noise plus sharp structured patterns whose
corners FAST + Lucas-Kanade can track. ``to_image`` turns one into the RGB PIL image trimesh and
pyrender take. Sizes are chosen so that one texel is about the size of a pixel at the distances the
scene is seen from (about 1.2 cm on a facade seen from 10 m at fx = 718 px); pyrender mip-maps the
textures, and every texture gets a light 0.6-texel blur so magnified edges do not shimmer.

Each builder takes a ``numpy.random.Generator`` and returns ``(image, metres_per_tile)`` so the world
builder can map UVs in metres.
"""

from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------------------------------
# Building blocks


def _periodic_interp_matrix(n_out: int, n_cells: int):
    """Sparse (n_out, n_cells) Catmull-Rom weights sampling a periodic grid of ``n_cells`` values."""
    from scipy.sparse import csr_matrix

    x = (np.arange(n_out) + 0.5) / n_out * n_cells - 0.5
    i0 = np.floor(x).astype(int)
    f = x - i0
    w = np.stack(
        [
            -0.5 * f**3 + f**2 - 0.5 * f,
            1.5 * f**3 - 2.5 * f**2 + 1.0,
            -1.5 * f**3 + 2.0 * f**2 + 0.5 * f,
            0.5 * f**3 - 0.5 * f**2,
        ],
        axis=1,
    )
    cols = (i0[:, None] - 1 + np.arange(4)[None, :]) % n_cells
    rows = np.repeat(np.arange(n_out), 4)
    # duplicate (row, col) pairs (tiny lattices) are summed by the constructor
    return csr_matrix((w.ravel().astype(np.float32), (rows, cols.ravel())), shape=(n_out, n_cells))


def periodic_noise(rng: np.random.Generator, h: int, w: int, cells_y: int, cells_x: int) -> np.ndarray:
    """Smooth value noise in about [-1, 1] on a periodic ``cells_y`` x ``cells_x`` lattice."""
    cells_y, cells_x = max(1, int(cells_y)), max(1, int(cells_x))
    grid = rng.uniform(-1.0, 1.0, size=(cells_y, cells_x)).astype(np.float32)
    cols = np.ascontiguousarray((_periodic_interp_matrix(w, cells_x) @ grid.T).T)  # (cells_y, w)
    return np.asarray(_periodic_interp_matrix(h, cells_y) @ cols, dtype=np.float32)


def _blur_wrap(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur with periodic borders (so tiles stay seamless)."""
    import cv2

    pad = int(math.ceil(4.0 * sigma_px)) + 1
    padded = np.pad(img.astype(np.float32), pad, mode="wrap")
    out = cv2.GaussianBlur(padded, (0, 0), sigmaX=sigma_px, sigmaY=sigma_px, borderType=cv2.BORDER_REFLECT)
    return out[pad:-pad, pad:-pad]


def fractal_noise(
    rng: np.random.Generator,
    h: int,
    w: int,
    base_cells: int,
    octaves: int,
    persistence: float = 0.5,
    aspect: float = 1.0,
) -> np.ndarray:
    """Multi-octave periodic value noise, normalised to about [-1, 1]. ``aspect`` stretches the
    lattice (cells along x per cell along y), e.g. for wood grain."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    cells = float(base_cells)
    for _ in range(octaves):
        cy = min(int(round(cells)), h // 2)
        cx = min(int(round(cells * aspect * w / h)), w // 2)
        out += amp * periodic_noise(rng, h, w, cy, max(cx, 1))
        total += amp
        amp *= persistence
        cells *= 2.0
    return out / total


def speckle(rng: np.random.Generator, h: int, w: int, density: float, sigma_px: float) -> np.ndarray:
    """Random bright and dark blobs (signed, about [-1, 1]) of size ``sigma_px``, periodic."""
    pts = np.zeros((h, w), np.float32)
    n = int(density * h * w)
    ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
    pts[ys, xs] = rng.choice([-1.0, 1.0], n) * rng.uniform(0.5, 1.0, n)
    blob = _blur_wrap(pts, sigma_px)
    peak = 1.0 / (2.0 * np.pi * sigma_px**2)
    return np.clip(blob / peak, -1.0, 1.0)


def _rect(img: np.ndarray, y0: float, x0: float, y1: float, x1: float, value, *, alpha: float = 1.0):
    """Fill a rectangle (pixel coordinates, clipped) with ``value`` (scalar or array broadcastable)."""
    h, w = img.shape
    a, b = int(max(0, round(y0))), int(min(h, round(y1)))
    c, d = int(max(0, round(x0))), int(min(w, round(x1)))
    if a < b and c < d:
        region = img[a:b, c:d]
        v = value if np.isscalar(value) else value[: b - a, : d - c]
        img[a:b, c:d] = (1.0 - alpha) * region + alpha * v


def _frame(img: np.ndarray, y0, x0, y1, x1, width_px: float, value: float) -> None:
    _rect(img, y0, x0, y0 + width_px, x1, value)
    _rect(img, y1 - width_px, x0, y1, x1, value)
    _rect(img, y0, x0, y1, x0 + width_px, value)
    _rect(img, y0, x1 - width_px, y1, x1, value)


def finish(img: np.ndarray, contrast: float = 1.0, blur_px: float = 0.6) -> np.ndarray:
    """Scale contrast about the mean, blur lightly (periodic), clip to [0, 1], float32."""
    if contrast != 1.0:
        m = float(img.mean())
        img = m + contrast * (img - m)
    if blur_px > 0:
        img = _blur_wrap(img, blur_px)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def to_image(img: np.ndarray):
    """RGB ``PIL.Image`` (gray replicated) of a float [0, 1] texture; image row 0 is the top (v = 1)."""
    from PIL import Image

    u8 = np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)
    return Image.fromarray(np.repeat(u8[:, :, None], 3, axis=2), mode="RGB")


def _grime(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Multiplicative weathering: large blotches and vertical rain streaks."""
    blotch = fractal_noise(rng, h, w, 3, 5)
    streak = periodic_noise(rng, h, w, 3, max(8, w // 12))
    return 1.0 + 0.10 * blotch + 0.05 * streak


# --------------------------------------------------------------------------------------------------
# Urban


def facade(
    rng: np.random.Generator, style: str, contrast: float = 1.0
) -> tuple[np.ndarray, tuple[float, float]]:
    """A facade tile 24 m wide x 12 m tall (4 floors of 3 m, 8 window bays of 3 m), 2048 x 1024 px.

    ``style`` "brick": running-bond bricks, framed windows with mullions, sills, floor cornices.
    ``style`` "panel": concrete panels with joints, wide windows with blinds, some blank bays.
    ``style`` "stucco": plaster with grooves, tall windows with surrounds, slatted shutters (some
    closed) and railings.
    """
    h, w = 1024, 2048
    ppm = h / 12.0
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    if style == "brick":
        row_h, brick_l = 8.0, w / 85.0
        row = np.floor(yy / row_h)
        xo = xx + (row % 2) * brick_l * 0.5
        col = np.floor(xo / brick_l) % 85
        shade = rng.uniform(-0.12, 0.12, size=(int(h / row_h) + 1, 86)).astype(np.float32)
        clinker = rng.uniform(size=shade.shape) < 0.06  # odd dark bricks make each patch unique
        shade[clinker] -= 0.2
        img = 0.52 + shade[row.astype(int), col.astype(int)]
        mortar = ((yy % row_h) < 1.3) | ((xo % brick_l) < 1.3)
        img = np.where(mortar, 0.64, img).astype(np.float32)
        img += 0.05 * fractal_noise(rng, h, w, 16, 4)
    elif style == "panel":
        panel = h / 8.0
        pr, pc = np.floor(yy / panel).astype(int), np.floor(xx / panel).astype(int)
        shade = rng.uniform(-0.05, 0.05, size=(int(h / panel) + 1, int(w / panel) + 1)).astype(np.float32)
        img = 0.62 + shade[pr, pc] + 0.04 * fractal_noise(rng, h, w, 12, 5)
        joint = ((yy % panel) < 2.0) | ((xx % panel) < 2.0)
        img = np.where(joint, 0.38, img).astype(np.float32)
    elif style == "stucco":
        img = 0.7 + 0.05 * fractal_noise(rng, h, w, 6, 6, 0.6) + 0.03 * speckle(rng, h, w, 0.03, 1.0)
        for y in range(0, h, int(h / 4)):  # rusticated base courses: horizontal grooves
            for k in range(1, 4):
                _rect(img, y + h / 4 - k * 0.3 * ppm, 0, y + h / 4 - k * 0.3 * ppm + 2, w, 0.45)
    else:
        raise ValueError(f"unknown facade style {style!r}")
    img *= _grime(rng, h, w)
    bay = w / 8.0
    floor_h = h / 4.0
    for f in range(4):
        top_of_floor = h - (f + 1) * floor_h  # image rows grow downward; floor 0 at the bottom
        cornice = {"brick": 0.78, "panel": 0.45, "stucco": 0.88}[style]
        _rect(img, top_of_floor, 0, top_of_floor + 0.22 * ppm, w, cornice)
        for c in range(8):
            if style == "panel" and rng.uniform() < 0.15:
                continue  # a blank bay breaks the regular grid
            ww = {"brick": 1.2, "panel": 2.0, "stucco": 1.0}[style] * ppm * rng.uniform(0.95, 1.05)
            wh = {"brick": 1.5, "panel": 1.6, "stucco": 1.8}[style] * ppm
            x0 = c * bay + 0.5 * (bay - ww)
            y1 = h - f * floor_h - 0.9 * ppm
            y0 = y1 - wh
            glass = rng.uniform(0.08, 0.32)
            grad = np.linspace(glass + 0.12, glass, int(wh) + 2, dtype=np.float32)[:, None]
            _rect(img, y0, x0, y1, x0 + ww, np.broadcast_to(grad, (int(wh) + 2, int(ww) + 2)))
            if rng.uniform() < 0.35:  # blinds pulled part way down
                depth = rng.uniform(0.2, 0.9) * wh
                slats = 0.62 + 0.12 * (((yy[:, :1] // 5) % 2)[: int(depth) + 2])
                _rect(img, y0, x0, y0 + depth, x0 + ww, np.broadcast_to(slats, (int(depth) + 2, int(ww) + 2)))
            if rng.uniform() < 0.12:  # a lit room
                _rect(img, y0, x0, y1, x0 + ww, rng.uniform(0.75, 0.9))
            fw = 0.07 * ppm
            frame_v = {"brick": 0.88, "panel": 0.25, "stucco": 0.92}[style]
            if style == "stucco":
                _frame(img, y0 - 0.12 * ppm, x0 - 0.12 * ppm, y1, x0 + ww + 0.12 * ppm, 0.1 * ppm, 0.86)
                sw = 0.5 * ww
                closed = rng.uniform() < 0.25
                shade = rng.choice([0.22, 0.35, 0.8])
                rows = int(wh) + 2
                slats = shade + 0.1 * (((yy[:rows, :1] // 6) % 2) - 0.5)
                for xs in (
                    (x0 - sw - 0.14 * ppm, x0 - 0.14 * ppm),
                    (x0 + ww + 0.14 * ppm, x0 + ww + sw + 0.14 * ppm),
                ):
                    if closed:
                        break
                    _rect(img, y0, xs[0], y1, xs[1], np.broadcast_to(slats, (rows, int(sw) + 2)))
                    _frame(img, y0, xs[0], y1, xs[1], 3, shade * 0.6)
                if closed:  # shutters closed over the window
                    _rect(img, y0, x0, y1, x0 + ww, np.broadcast_to(slats, (rows, int(ww) + 2)))
                    _rect(img, y0, x0 + 0.5 * ww - 1.5, y1, x0 + 0.5 * ww + 1.5, shade * 0.5)
                if rng.uniform() < 0.3:  # a railing across the lower part
                    ry0 = y1 - 0.45 * ppm
                    _rect(img, ry0, x0 - 0.1 * ppm, ry0 + 5, x0 + ww + 0.1 * ppm, 0.12)
                    for xb in np.arange(x0, x0 + ww, 0.11 * ppm):
                        _rect(img, ry0, xb, y1, xb + 3, 0.12)
                if closed:
                    continue
            _frame(img, y0, x0, y1, x0 + ww, fw, frame_v)
            _rect(img, y0, x0 + 0.5 * ww - fw / 2, y1, x0 + 0.5 * ww + fw / 2, frame_v)
            _rect(img, y0 + 0.3 * wh, x0, y0 + 0.3 * wh + fw, x0 + ww, frame_v)
            _rect(img, y1, x0 - 0.08 * ppm, y1 + 0.09 * ppm, x0 + ww + 0.08 * ppm, 0.85)  # sill
            _rect(img, y1 + 0.09 * ppm, x0 - 0.06 * ppm, y1 + 0.13 * ppm, x0 + ww + 0.06 * ppm, 0.3)
    return finish(img, contrast), (24.0, 12.0)


def road(rng: np.random.Generator, road_width_m: float, contrast: float = 1.0):
    """Asphalt across the whole road (v) and 27 m along it (u): speckle, patches, cracks, a dashed
    centre line, parking-strip lines with bay separators and solid edge lines. 2304 x 768 px."""
    h, w = 768, 2304
    ppm_u = w / 27.0
    img = 0.38 + 0.06 * fractal_noise(rng, h, w, 3, 6) + 0.12 * speckle(rng, h, w, 0.03, 1.0)
    img -= 0.22 * np.clip(speckle(rng, h, w, 0.0004, 5.0), 0, 1)  # oil stains, 5-10 cm
    img += 0.15 * np.clip(speckle(rng, h, w, 0.002, 1.8), 0, 1)  # light grit and chips, 2-3 cm
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(2):  # manhole covers with a ring and a grid
        cy, cx = rng.uniform(0.15, 0.85) * h, rng.uniform(0.05, 0.95) * w
        r = np.hypot(yy - cy, xx - cx)
        lid = r < 0.3 * ppm_u
        img[lid] = np.where(((yy[lid] // 7 + xx[lid] // 7) % 2) == 0, 0.22, 0.4)
        img[(r >= 0.3 * ppm_u) & (r < 0.36 * ppm_u)] = 0.55
    for _ in range(7):  # repaired patches with crisp edges
        ph, pw = rng.uniform(0.05, 0.3) * h, rng.uniform(0.5, 3.5) * ppm_u
        y0, x0 = rng.uniform(0, h - ph), rng.uniform(0, w - pw)
        _rect(
            img,
            y0,
            x0,
            y0 + ph,
            x0 + pw,
            rng.uniform(0.2, 0.28) + 0.03 * fractal_noise(rng, int(ph) + 2, int(pw) + 2, 2, 3),
        )
    for _ in range(10):  # cracks: dark random walks
        y, x = rng.uniform(0, h), rng.uniform(0, w)
        ang = rng.uniform(0, 2 * np.pi)
        for _ in range(int(rng.uniform(40, 160))):
            ang += rng.normal(0, 0.35)
            y, x = (y + 2 * np.sin(ang)) % h, (x + 2 * np.cos(ang)) % w
            img[int(y), int(x)] = 0.15
    wear = 1.0 - 0.25 * np.clip(fractal_noise(rng, h, w, 8, 4), 0, 1)
    paint = np.zeros((h, w), np.float32)
    ppm_v = h / road_width_m

    def line_at(q_m: float, width_m: float, x0: float, x1: float) -> None:
        yc = (0.5 * road_width_m - q_m) * ppm_v  # q: metres left of the road centre; row 0 = left edge
        _rect(paint, yc - 0.5 * width_m * ppm_v, x0, yc + 0.5 * width_m * ppm_v, x1, 1.0)

    for k in range(3):  # dashed centre line: 3 m dash, 6 m gap
        line_at(0.0, 0.12, k * 9 * ppm_u, (k * 9 + 3) * ppm_u)
    strip = min(2.2, 0.3 * road_width_m)
    for side in (-1, 1):
        q_strip = side * (0.5 * road_width_m - strip)
        line_at(q_strip, 0.12, 0, w)
        line_at(side * (0.5 * road_width_m - 0.25), 0.15, 0, w)
        for k in range(5):  # parking bay separators, every 5.4 m
            x = k * 5.4 * ppm_u
            lo, hi = sorted((q_strip, side * (0.5 * road_width_m - 0.25)))
            yc0, yc1 = (0.5 * road_width_m - hi) * ppm_v, (0.5 * road_width_m - lo) * ppm_v
            _rect(paint, yc0, x, yc1, x + 0.12 * ppm_u, 1.0)
    img = np.where(paint > 0, 0.82 * wear + 0.05 * speckle(rng, h, w, 0.02, 0.8), img)
    return finish(img, contrast), (27.0, road_width_m)


def sidewalk(rng: np.random.Generator, contrast: float = 1.0):
    """Paving slabs of 0.5 m with dark joints, per-slab shade, stains. 6 m tile, 1024 px."""
    n = 1024
    slab = n / 12.0
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    r, c = (yy // slab).astype(int), (xx // slab).astype(int)
    shade = rng.uniform(-0.07, 0.07, size=(13, 13)).astype(np.float32)
    img = 0.56 + shade[r, c] + 0.04 * fractal_noise(rng, n, n, 6, 5) + 0.06 * speckle(rng, n, n, 0.02, 1.2)
    img = np.where(((yy % slab) < 2.0) | ((xx % slab) < 2.0), 0.3, img)
    img -= 0.15 * np.clip(speckle(rng, n, n, 0.0004, 10.0), 0, 1)  # stains
    return finish(img, contrast), (6.0, 6.0)


def ground(rng: np.random.Generator, contrast: float = 1.0):
    """Rough grass and dirt with stones, 16 m tile, 1024 px."""
    n = 1024
    img = 0.38 + 0.14 * fractal_noise(rng, n, n, 4, 7, 0.6) + 0.15 * speckle(rng, n, n, 0.004, 1.6)
    dirt = fractal_noise(rng, n, n, 10, 3) > 0.15  # bare patches of 0.5-2 m with soft-edged borders
    img = np.where(dirt, img + 0.12, img) + 0.2 * np.clip(speckle(rng, n, n, 0.0008, 2.5), 0, 1)  # stones
    return finish(img, contrast, blur_px=1.0), (16.0, 16.0)


CAR_VARIANTS = 4


def car_atlas(rng: np.random.Generator, contrast: float = 1.0) -> np.ndarray:
    """Car boxes: ``CAR_VARIANTS`` horizontal bands (paint shades); in each band the side view
    (u 0..0.5: windows, pillars, door seams, wheels), the front/back (0.5..0.75: windscreen, lights,
    plate) and the roof (0.75..1). 1024 x 1024 px; UVs map each face onto its region."""
    n = 1024
    band = n // CAR_VARIANTS
    img = np.zeros((n, n), np.float32)
    for k in range(CAR_VARIANTS):
        paint = [0.18, 0.45, 0.7, 0.88][k] + rng.uniform(-0.04, 0.04)
        y0 = k * band
        sub = paint + 0.02 * fractal_noise(rng, band, n, 4, 3)
        img[y0 : y0 + band] = sub
        # side 512 px x 256 px = 4.4 m x 1.5 m (image rows: top of the car first)
        _rect(img, y0 + 8, 40, y0 + 0.42 * band, 470, 0.12)  # window band
        for xp in (40, 190, 330, 462):
            _rect(img, y0 + 8, xp, y0 + 0.42 * band, xp + 10, paint * 0.8)  # pillars
        for xp in (180, 320):
            _rect(img, y0 + 0.42 * band, xp, y0 + 0.85 * band, xp + 3, paint * 0.55)  # door seams
            _rect(img, y0 + 0.5 * band, xp + 20, y0 + 0.5 * band + 8, xp + 50, 0.9 * (1 - paint) + 0.1)
        _rect(img, y0 + 0.6 * band, 0, y0 + 0.64 * band, 512, paint * 0.7)  # trim line
        yy, xx = np.mgrid[0:band, 0:512].astype(np.float32)
        for xc in (95, 417):  # wheels with light hubs
            d = np.hypot(yy - band * 0.86, xx - xc)
            side = img[y0 : y0 + band, 0:512]
            side[d < 36] = 0.08
            side[d < 15] = 0.6
        # front/back 256 px = 1.8 m
        e0 = 512
        _rect(img, y0 + 10, e0 + 25, y0 + 0.42 * band, e0 + 231, 0.1)
        for xl in (e0 + 12, e0 + 200):
            _rect(img, y0 + 0.5 * band, xl, y0 + 0.62 * band, xl + 44, 0.95)
        _rect(img, y0 + 0.68 * band, e0 + 90, y0 + 0.78 * band, e0 + 166, 0.92)  # plate
        _rect(img, y0 + 0.7 * band, e0 + 96, y0 + 0.76 * band, e0 + 160, 0.9 - 0.6 * (rng.uniform() > 0.5))
        _rect(img, y0 + 0.86 * band, e0, y0 + band, e0 + 256, 0.15)  # bumper shadow
    img += 0.03 * speckle(rng, n, n, 0.01, 1.0)
    return finish(img, contrast)


def props_atlas(rng: np.random.Generator, contrast: float = 1.0) -> np.ndarray:
    """Poles (u 0..0.25: painted metal with bands), signs (0.25..0.5: bordered boards with
    symbols), roofs (0.5..0.75: gravel) and tree crowns (0.75..1: leaf clumps).
    1024 x 512 px (rows x columns: 512 x 1024)."""
    h, w = 512, 1024
    img = np.zeros((h, w), np.float32)
    img[:, :256] = 0.5 + 0.04 * fractal_noise(rng, h, 256, 4, 4)
    for y in range(0, h, 64):
        _rect(img, y, 0, y + 10, 256, 0.2)
    for _ in range(6):  # stickers
        y, x = rng.uniform(0, h - 30), rng.uniform(0, 220)
        _rect(img, y, x, y + rng.uniform(12, 30), x + rng.uniform(10, 36), rng.uniform(0.75, 0.95))
    sign = 0.88 + 0.03 * fractal_noise(rng, h, 256, 4, 3)
    _frame(sign, 8, 8, h - 8, 248, 22, 0.12)
    yy, xx = np.mgrid[0:h, 0:256].astype(np.float32)
    sign[np.hypot(yy - h / 2, xx - 128) < 70] = 0.15
    sign[(np.abs(yy - h / 2) < 14) & (np.abs(xx - 128) < 50)] = 0.9
    img[:, 256:512] = sign
    img[:, 512:768] = 0.45 + 0.1 * fractal_noise(rng, h, 256, 8, 5) + 0.1 * speckle(rng, h, 256, 0.05, 1.0)
    leaves = 0.32 + 0.12 * fractal_noise(rng, h, 256, 6, 4) + 0.22 * speckle(rng, h, 256, 0.02, 2.5)
    img[:, 768:] = leaves
    return finish(img, contrast)


# --------------------------------------------------------------------------------------------------
# Indoor


def room_walls(
    rng: np.random.Generator, perimeter_m: float, height_m: float, n_posters: int, contrast: float = 1.0
):
    """One texture around the whole room (u along the perimeter, v up): plaster, wainscot panels,
    skirting, a door, posters with text, pictures and charts. About 5 mm texels, at most 8192 px."""
    ppm = min(200.0, 8192.0 / perimeter_m)
    w, h = int(round(perimeter_m * ppm)), int(round(height_m * ppm))
    img = 0.74 + 0.03 * fractal_noise(rng, h, w, 4, 6) + 0.015 * speckle(rng, h, w, 0.02, 1.0)
    row = lambda z_m: h - z_m * ppm  # noqa: E731 - image row of a height above the floor
    _rect(img, row(0.95), 0, row(0.0), w, 0.52 + 0.03 * fractal_noise(rng, int(0.95 * ppm) + 2, w, 3, 4))
    _rect(img, row(0.95), 0, row(0.92), w, 0.85)  # dado rail
    x = 0.0
    while x < w:  # wainscot panels
        pw = rng.uniform(0.8, 1.3) * ppm
        _frame(img, row(0.82), x + 0.1 * ppm, row(0.15), x + pw - 0.05 * ppm, 0.03 * ppm, 0.4)
        x += pw
    _rect(img, row(0.1), 0, h, w, 0.25)  # skirting
    door_x = rng.uniform(0.1, 0.9) * w
    _rect(
        img,
        row(2.1),
        door_x,
        row(0.0),
        door_x + 0.9 * ppm,
        0.45 + 0.04 * fractal_noise(rng, int(2.1 * ppm) + 2, int(0.9 * ppm) + 2, 3, 4, aspect=0.2),
    )
    _frame(img, row(2.15), door_x - 0.05 * ppm, row(0.0), door_x + 0.95 * ppm, 0.06 * ppm, 0.9)
    _rect(img, row(1.05), door_x + 0.75 * ppm, row(0.98), door_x + 0.85 * ppm, 0.1)
    taken = [(door_x - 0.15 * ppm, door_x + 1.05 * ppm)]

    def free_span(width_px: float) -> float | None:
        """A random free stretch of wall (nothing overlaps: posters stay apart by 10 cm)."""
        for _ in range(60):
            x0 = rng.uniform(0, w - width_px)
            if all(x0 + width_px + 0.1 * ppm < a or x0 > b + 0.1 * ppm for a, b in taken):
                taken.append((x0, x0 + width_px))
                return x0
        return None

    if n_posters >= 6:  # a busy room: a whiteboard and a notice board too
        bw, bh = rng.uniform(1.5, 2.2) * ppm, 1.1 * ppm
        x0 = free_span(bw)
        if x0 is not None:
            y0 = row(2.05)
            _rect(img, y0, x0, y0 + bh, x0 + bw, 0.95)
            for _ in range(int(rng.integers(5, 12))):  # marker strokes
                y, x, ang = rng.uniform(0.1, 0.9) * bh, rng.uniform(0.05, 0.8) * bw, rng.uniform(-0.3, 0.3)
                for _ in range(int(rng.uniform(60, 240))):
                    ang += rng.normal(0, 0.5)
                    y, x = (
                        np.clip(y + 1.5 * np.sin(ang), 4, bh - 6),
                        np.clip(x + 1.5 * abs(np.cos(ang)), 4, bw - 6),
                    )
                    _rect(img, y0 + y, x0 + x, y0 + y + 2.5, x0 + x + 2.5, 0.2)
            _frame(img, y0, x0, y0 + bh, x0 + bw, 0.025 * ppm, 0.6)
        nw, nh = rng.uniform(0.9, 1.4) * ppm, 0.9 * ppm
        x0 = free_span(nw)
        if x0 is not None:
            y0 = row(2.0)
            cork = 0.5 + 0.06 * fractal_noise(rng, int(nh) + 2, int(nw) + 2, 4, 4)
            cork += 0.08 * speckle(rng, int(nh) + 2, int(nw) + 2, 0.05, 0.8)
            _rect(img, y0, x0, y0 + nh, x0 + nw, cork)
            for _ in range(int(rng.integers(8, 16))):
                sw, sh = rng.uniform(0.1, 0.22) * ppm, rng.uniform(0.1, 0.25) * ppm
                sx, sy = x0 + rng.uniform(0, nw - sw), y0 + rng.uniform(0, nh - sh)
                _rect(img, sy, sx, sy + sh, sx + sw, rng.uniform(0.8, 0.98))
                for k in range(2, int(sh // 8)):
                    _rect(img, sy + 6 * k, sx + 4, sy + 6 * k + 2, sx + rng.uniform(0.4, 0.9) * sw, 0.2)
                _rect(img, sy + 2, sx + sw / 2 - 3, sy + 8, sx + sw / 2 + 3, 0.1)  # pin
            _frame(img, y0, x0, y0 + nh, x0 + nw, 0.03 * ppm, 0.3)
    for _ in range(n_posters):
        pw, ph = rng.uniform(0.35, 1.1) * ppm, rng.uniform(0.4, 0.9) * ppm
        x0 = free_span(pw)
        if x0 is None:
            continue
        y0 = max(row(rng.uniform(1.15, min(height_m - 0.2, 2.3)) + ph / ppm), 2.0)
        _poster(rng, img, y0, x0, y0 + ph, x0 + pw)
    x = rng.uniform(0.5, 2.5) * ppm
    while x < w - 0.2 * ppm:  # wall sockets just above the skirting
        if all(x + 0.1 * ppm < a or x > b for a, b in taken[:1]):
            _rect(img, row(0.38), x, row(0.3), x + 0.08 * ppm, 0.92)
            for dx in (0.025, 0.05):
                _rect(img, row(0.35), x + dx * ppm - 2, row(0.34), x + dx * ppm + 2, 0.1)
        x += rng.uniform(2.0, 4.0) * ppm
    return finish(img, contrast), (perimeter_m, height_m)


def _poster(rng: np.random.Generator, img: np.ndarray, y0: float, x0: float, y1: float, x1: float) -> None:
    ph, pw = int(y1 - y0), int(x1 - x0)
    kind = rng.integers(0, 4)
    if kind == 0:  # text page
        sub = np.full((ph, pw), 0.93, np.float32)
        y = 0.08 * ph
        while y < 0.92 * ph:
            xw = rng.uniform(0.3, 0.85) * pw
            _rect(sub, y, 0.08 * pw, y + max(2.0, 0.018 * ph), 0.08 * pw + xw, 0.15)
            y += rng.uniform(0.035, 0.07) * ph
    elif kind == 1:  # a picture: high-contrast noise landscape
        sub = 0.5 + 0.45 * fractal_noise(rng, ph, pw, 2, 5, 0.55)
        sub = np.where(np.arange(ph)[:, None] < rng.uniform(0.3, 0.6) * ph, 0.85 - 0.2 * sub, sub)
    elif kind == 2:  # a geometric print: checkers and discs
        yy, xx = np.mgrid[0:ph, 0:pw].astype(np.float32)
        cell = rng.uniform(0.08, 0.2) * min(ph, pw)
        sub = np.where(((yy // cell + xx // cell) % 2) == 0, 0.85, 0.25).astype(np.float32)
        for _ in range(int(rng.integers(2, 5))):
            cy, cx, rad = rng.uniform(0, ph), rng.uniform(0, pw), rng.uniform(0.08, 0.25) * min(ph, pw)
            sub[np.hypot(yy - cy, xx - cx) < rad] = rng.uniform(0.05, 0.95)
    else:  # a chart: bars on a grid
        sub = np.full((ph, pw), 0.9, np.float32)
        sub[:: max(4, ph // 10), :] = 0.6
        nb = int(rng.integers(4, 9))
        for b in range(nb):
            bh = rng.uniform(0.1, 0.8) * ph
            bx = (0.1 + 0.8 * b / nb) * pw
            _rect(sub, ph * 0.92 - bh, bx, ph * 0.92, bx + 0.6 * 0.8 * pw / nb, rng.uniform(0.05, 0.5))
    _rect(img, y0, x0, y0 + ph, x0 + pw, np.clip(sub, 0, 1))
    _frame(img, y0, x0, y0 + ph, x0 + pw, max(2.0, 0.02 * min(ph, pw)), 0.08)


def wood_floor(rng: np.random.Generator, contrast: float = 1.0):
    """Planks 0.2 m wide and 1-2 m long, staggered, with grain and dark joints. 4 m tile, 1024 px."""
    n = 1024
    ppm = n / 4.0
    img = np.zeros((n, n), np.float32)
    grain = fractal_noise(rng, n, n, 24, 4, aspect=0.08)
    plank_w = int(0.2 * ppm)
    for y in range(0, n, plank_w):
        x = -rng.uniform(0, 2.0) * ppm
        while x < n:
            L = rng.uniform(1.0, 2.0) * ppm
            a, b = max(0, int(x)), min(n, int(x + L))
            img[y : y + plank_w, a:b] = rng.uniform(0.4, 0.62)
            img[y : y + plank_w, a : min(n, a + 2)] = 0.18
            x += L
        img[y : y + 2, :] = 0.18
    return finish(img + 0.07 * grain, contrast), (4.0, 4.0)


def ceiling(rng: np.random.Generator, contrast: float = 1.0):
    """Suspended ceiling: 0.6 m tiles on a bright T-bar grid, some light panels. 4.8 m, 1024 px."""
    n = 1024
    tile = n / 8.0
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    img = 0.72 + 0.05 * speckle(rng, n, n, 0.05, 0.8) + 0.02 * fractal_noise(rng, n, n, 8, 3)
    for r in range(8):
        for c in range(8):
            if rng.uniform() < 0.12:
                _rect(img, r * tile, c * tile, (r + 1) * tile, (c + 1) * tile, 0.97)
                _rect(img, r * tile + tile / 2 - 2, c * tile, r * tile + tile / 2 + 2, (c + 1) * tile, 0.8)
    img = np.where(((yy % tile) < 5) | ((xx % tile) < 5), 0.9, img)
    img = np.where(((yy % tile) < 1.5) | ((xx % tile) < 1.5), 0.35, img)
    return finish(img, contrast), (4.8, 4.8)


def furniture_wood(rng: np.random.Generator, contrast: float = 1.0):
    """Veneer with grain, knots and laminated strips with edges. 2 m tile, 1024 px."""
    n = 1024
    img = 0.5 + 0.12 * fractal_noise(rng, n, n, 20, 5, aspect=0.06)
    for y in range(0, n, 128):
        img[y : y + 128] += rng.uniform(-0.1, 0.1)
        img[y : y + 3] = 0.2
    img -= 0.3 * np.clip(speckle(rng, n, n, 0.00005, 8.0), 0, 1)
    return finish(img, contrast), (2.0, 2.0)


def cardboard(rng: np.random.Generator, contrast: float = 1.0):
    """Cardboard with fibre noise, a tape strip and labels with bar codes. 1.2 m tile, 1024 px."""
    n = 1024
    img = 0.56 + 0.05 * fractal_noise(rng, n, n, 8, 5) + 0.04 * speckle(rng, n, n, 0.03, 0.8)
    yt = rng.uniform(0.3, 0.6) * n
    _rect(img, yt, 0, yt + 0.06 * n, n, 0.78)
    for _ in range(3):
        y, x = rng.uniform(0, 0.8 * n), rng.uniform(0, 0.8 * n)
        lh, lw = rng.uniform(0.08, 0.16) * n, rng.uniform(0.12, 0.2) * n
        _rect(img, y, x, y + lh, x + lw, 0.95)
        xb = x + 0.1 * lw
        while xb < x + 0.9 * lw:
            bw = rng.uniform(1.5, 5.0)
            _rect(img, y + 0.45 * lh, xb, y + 0.9 * lh, xb + bw, 0.05)
            xb += bw + rng.uniform(1.5, 5.0)
        _rect(img, y + 0.12 * lh, x + 0.1 * lw, y + 0.25 * lh, x + 0.7 * lw, 0.2)
    return finish(img, contrast), (1.2, 1.2)
