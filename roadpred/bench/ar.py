"""The AR overlay of a bench run (like the paper's Fig. 1 / Fig. 7), drawn from a runner's overlay record.

The estimated ego-lane centre of the best camera method is drawn as a translucent band on the road
surface, projected with the true camera model from the ego-frame ground plane, with chevron arrows
pinned to the road near the car; every method's centre line is drawn on top in its own colour, and a
legend names them.

The band is the union of one quadrilateral per step of the course (between consecutive look-ahead
samples, ``band_half_width_m`` either side along the course's normal), rasterized into one mask and
blended once. A single polygon "left edge + reversed right edge" crosses itself wherever the course
kinks or the offset edge folds (radius below the half width, a jump between sources), and OpenCV's
even-odd filling then leaves holes and light patches in the band.
"""

from __future__ import annotations

import numpy as np

#: BGR colours of the methods (figures, overlays, sweep plots); the band's fill is none of them
COLOURS = {"no_optical_map": (50, 50, 230), "labels": (80, 200, 80), "lane_based": (230, 130, 30),
           "cnn": (0, 220, 255)}
#: BGR fill of the AR band (magenta: distinct from every method's line colour)
BAND_BGR = (200, 60, 200)
#: which method draws the AR band, first present wins
OVERLAY_PREFERENCE = ("cnn", "labels", "lane_based", "no_optical_map")
#: line colour of a method not in :data:`COLOURS`
OTHER_BGR = (160, 160, 160)


def colour_of(variant: str) -> tuple[int, int, int]:
    """BGR colour of a variant (``"cnn:models/x.pt"`` has the colour of ``"cnn"``)."""
    return COLOURS.get(variant, COLOURS.get(variant.split(":", 1)[0], OTHER_BGR))


def ground_px(camera, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) [px] of ego-frame ground points ``(x_m, y_m, 0)`` (N,) [m]; NaN behind the camera."""
    from roadpred.records.camera import ego_to_pixel

    pts = np.stack([x_m, y_m, np.zeros_like(x_m)], axis=1)
    return ego_to_pixel(camera, pts).pixels


def _normals(x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit left normals ``(nx, ny)`` (N,) of the course ``y(x)`` (N,) [m] (central differences)."""
    heading = np.arctan(np.gradient(y_m, x_m))
    return -np.sin(heading), np.cos(heading)


def band_mask(camera, x_m: np.ndarray, y_m: np.ndarray, half_width_m: float, shape: tuple[int, int]) -> np.ndarray:
    """The band (H, W) uint8 mask (255 inside) of the course ``y_m`` (N,) [m] at ``x_m`` (N,) [m].

    One filled quadrilateral per pair of consecutive finite samples (module docstring), so the band
    has no holes wherever the course bends; quadrilaterals with a point behind the camera are skipped.
    """
    import cv2

    mask = np.zeros(shape, np.uint8)
    ok = np.isfinite(y_m)
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return mask
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    for run in runs:
        if len(run) < 2:
            continue
        x, y = x_m[run], y_m[run]
        nx, ny = _normals(x, y)
        left = ground_px(camera, x + half_width_m * nx, y + half_width_m * ny)
        right = ground_px(camera, x - half_width_m * nx, y - half_width_m * ny)
        for i in range(len(run) - 1):
            quad = np.stack([left[i], left[i + 1], right[i + 1], right[i]])
            if np.isfinite(quad).all():
                cv2.fillPoly(mask, [np.round(quad).astype(np.int32)], 255, lineType=cv2.LINE_8)
    return mask


def _chevrons(layer: np.ndarray, camera, x: np.ndarray, y: np.ndarray) -> None:
    """White chevrons on the road surface at 6, 10, 14, 18 m, pointing along the course."""
    import cv2

    fill = np.where(np.isfinite(y), y, 0.0)
    nx, ny = _normals(x, fill)
    for x0 in (6.0, 10.0, 14.0, 18.0):
        i = int(np.argmin(np.abs(x - x0)))
        if not np.isfinite(y[i]):
            continue
        tip = (x[i] + 1.2 * ny[i], y[i] - 1.2 * nx[i])
        wing = [(x[i] + s * 0.7 * nx[i], y[i] + s * 0.7 * ny[i]) for s in (1.0, -1.0)]
        pts = ground_px(camera, np.array([wing[0][0], tip[0], wing[1][0]]), np.array([wing[0][1], tip[1], wing[1][1]]))
        if np.isfinite(pts).all():
            cv2.polylines(layer, [np.round(pts).astype(np.int32)], False, (255, 255, 255), 3, cv2.LINE_AA)


def _legend(canvas: np.ndarray, entries: list[tuple[str, tuple[int, int, int], bool]]) -> None:
    """A dark box, top left, with one swatch and name per method (``(name, bgr, is_band)``)."""
    import cv2

    if not entries:
        return
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.42
    width = max(cv2.getTextSize(n + (" (band)" if b else ""), font, scale, 1)[0][0] for n, _, b in entries)
    box_w, box_h = min(canvas.shape[1] - 4, width + 34), 8 + 16 * len(entries)
    sub = canvas[2:2 + box_h, 2:2 + box_w]
    sub[:] = (0.35 * sub).astype(np.uint8)
    for i, (name, bgr, is_band) in enumerate(entries):
        yc = 12 + 16 * i
        if is_band:
            cv2.rectangle(canvas, (6, yc - 5), (22, yc + 5), BAND_BGR, -1)
        cv2.line(canvas, (6, yc), (22, yc), bgr, 2, cv2.LINE_AA)
        cv2.putText(canvas, name + (" (band)" if is_band else ""), (28, yc + 4), font, scale, bgr, 1, cv2.LINE_AA)


def ar_overlay(image: np.ndarray, overlay: dict, band_half_width_m: float = 0.9, near_m: float = 4.0,
               legend: bool = True) -> np.ndarray:
    """AR overlay (H, W, 3) uint8 BGR of an NIR image (H, W) uint8 (module docstring).

    ``overlay`` is a runner's ``overlays/<key>.json``: ``camera`` (CameraModel fields), ``lookahead_m``
    (M,) [m] and per variant ``lateral_m`` (M,) [m] (None where invalid). Courses are drawn from
    ``near_m`` on (the camera does not see the road nearer); ``legend``: the names in a box, top left.
    """
    import cv2

    from roadpred.records.camera import CameraModel

    cam = CameraModel(**overlay["camera"])
    x = np.asarray(overlay["lookahead_m"], float)
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    variants = overlay["variants"]
    best = next((v for p in OVERLAY_PREFERENCE for v in variants if v.startswith(p)), None)
    courses = {v: np.array([np.nan if a is None else a for a in rec["lateral_m"]], float) for v, rec in variants.items()}
    for y in courses.values():
        y[x < near_m] = np.nan
    if best is not None and np.isfinite(courses[best]).sum() >= 2:
        mask = band_mask(cam, x, courses[best], band_half_width_m, canvas.shape[:2])
        layer = canvas.copy()
        layer[mask > 0] = BAND_BGR
        _chevrons(layer, cam, x, courses[best])
        canvas = cv2.addWeighted(layer, 0.45, canvas, 0.55, 0.0)
    for v, y in courses.items():
        ok = np.isfinite(y)
        if ok.sum() < 2:
            continue
        line = ground_px(cam, x[ok], y[ok])
        line = np.round(line[np.isfinite(line).all(axis=1)]).astype(np.int32)
        cv2.polylines(canvas, [line], False, (0, 0, 0), 4, cv2.LINE_AA)  # a dark rim: visible on the band
        cv2.polylines(canvas, [line], False, colour_of(v), 2, cv2.LINE_AA)
    if legend:
        _legend(canvas, [(v, colour_of(v), v == best) for v in variants])
    return canvas
