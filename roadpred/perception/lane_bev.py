"""Bird's-eye view and ridge features of the lane-marking baseline (:mod:`roadpred.perception.lanes`).

Steps 1-3 of that module's method: the ground grid and its image lookup, the dark-light-dark ridge
filter across each row, and the row-wise peaks that become marking candidates on flat ground.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from roadpred.records.camera import CameraModel

if TYPE_CHECKING:  # only the config's type is needed here
    from roadpred.perception.lane_config import LaneConfig

_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class BevGrid:
    """A bird's-eye-view ground grid and its lookup into the image.

    x_m : (R,) float [m] -- row distances (ego x, flat ground), increasing; dx_m : (R,) float [m] --
    the road length each row stands for; y_m : (C,) float [m] -- column offsets (ego y, left
    positive), increasing; map_u, map_v : (R, C) float32 [px] -- image position of each cell;
    filter_ok : (R, C) bool -- the whole ridge filter of the cell lies inside the image.
    """

    x_m: np.ndarray
    dx_m: np.ndarray
    y_m: np.ndarray
    map_u: np.ndarray
    map_v: np.ndarray
    filter_ok: np.ndarray


def bev_rows(camera: CameraModel, config: LaneConfig) -> np.ndarray:
    """Row distances (R,) [m] from ``x_min_m`` to ``x_max_m``, spaced ``max(row_min_m, one image row)``.

    The footprint of one image row at ``x`` is ``1 / |dv/dx|`` of the ground point ``(x, 0, 0)``.
    """
    xs = [config.x_min_m]
    while xs[-1] < config.x_max_m:
        x = xs[-1]
        pix = camera.ego_to_pixel(np.array([[x, 0.0, 0.0], [x + 0.01, 0.0, 0.0]])).pixels[:, 1]
        dv = abs(pix[0] - pix[1])
        footprint = 0.01 / dv if np.isfinite(dv) and dv > 0.0 else config.x_max_m
        xs.append(x + max(config.row_min_m, footprint))
    return np.asarray(xs[:-1] if xs[-1] > config.x_max_m + 1e-9 else xs)


def bev_grid(camera: CameraModel, config: LaneConfig) -> BevGrid:
    """The bird's-eye-view grid of ``camera`` (module docstring, step 1)."""
    x = bev_rows(camera, config)
    n_half = int(round(config.half_width_m / config.cell_m))
    y = np.arange(-n_half, n_half + 1) * config.cell_m
    gx, gy = np.meshgrid(x, y, indexing="ij")
    points = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    proj = camera.ego_to_pixel(points)
    pixels = np.where(proj.valid[:, None], proj.pixels, -1e4)
    map_u = pixels[:, 0].reshape(gx.shape).astype(np.float32)
    map_v = pixels[:, 1].reshape(gx.shape).astype(np.float32)
    inside = (map_u >= 0.0) & (map_u <= camera.width_px - 1) & (map_v >= 0.0) & (map_v <= camera.height_px - 1)
    half = config.filter_half_cells
    bad = np.cumsum(np.pad(~inside, ((0, 0), (half + 1, half))), axis=1, dtype=np.int32)
    filter_ok = (bad[:, 2 * half + 1:] - bad[:, : -2 * half - 1]) == 0
    dx = np.gradient(x) if len(x) > 1 else np.full(len(x), config.row_min_m)
    return BevGrid(x, dx, y, map_u, map_v, filter_ok)


def check_image(image: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Validate a NIR image: ``(H, W) uint8`` of the camera's size; returns it as an array."""
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array (H, W) uint8, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must have dtype uint8 (8-bit NIR), got {image.dtype}")
    expected = (camera.height_px, camera.width_px)
    if image.shape != expected:
        raise ValueError(f"image must have shape (H, W) = {expected} (the camera's), got {image.shape}")
    return image


def warp_to_bev(image: np.ndarray, grid: BevGrid) -> np.ndarray:
    """Bilinear bird's-eye view (R, C) float32 [grey levels] of an image (H, W) uint8 (0 outside)."""
    return cv2.remap(image.astype(np.float32), grid.map_u, grid.map_v, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def _box_means(bev: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Mean of each row over columns ``[j + lo, j + hi]`` (clipped at the ends) (R, C)."""
    n = bev.shape[1]
    cs = np.cumsum(np.pad(bev, ((0, 0), (1, 0))), axis=1)
    j = np.arange(n)
    a = np.clip(j + lo, 0, n)
    b = np.clip(j + hi + 1, 0, n)
    return (cs[:, b] - cs[:, a]) / np.maximum(b - a, 1)


def ridge_response(bev: np.ndarray, grid: BevGrid, config: LaneConfig) -> np.ndarray:
    """Dark-light-dark response (R, C) float [grey levels] (module docstring, step 2).

    ``min(c - l, c - r)`` where the centre is also ``min_ratio`` times as bright as the brighter side
    (a relative contrast, so a faint ridge on a bright surface does not count), else 0; 0 where the
    filter leaves the image.
    """
    half_c = config.centre_cells // 2
    c = _box_means(bev, -half_c, config.centre_cells - 1 - half_c)
    inner = half_c + config.gap_cells
    left = _box_means(bev, -inner - config.side_cells, -inner - 1)
    right = _box_means(bev, inner + 1, inner + config.side_cells)
    side = np.maximum(left, right)
    ok = grid.filter_ok & (c >= config.min_ratio * np.maximum(side, 1.0))
    return np.where(ok, c - side, 0.0)


@dataclass(frozen=True)
class Candidates:
    """Marking candidates: ``points_m`` (N, 2) ``(x, y)`` [m] on flat ground (ego frame),
    ``row`` (N,) int BEV row, ``strength`` (N,) float [grey levels], ``threshold`` float used."""

    points_m: np.ndarray
    row: np.ndarray
    strength: np.ndarray
    threshold: float


def ridge_candidates(response: np.ndarray, grid: BevGrid, config: LaneConfig) -> Candidates:
    """Row-wise local maxima of the ridge response above the noise threshold (module docstring, 3)."""
    inside = response[grid.filter_ok]
    if inside.size == 0:
        return Candidates(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0), float("inf"))
    med = float(np.median(inside))
    sigma = _MAD_TO_SIGMA * float(np.median(np.abs(inside - med)))
    threshold = max(config.min_response, config.k_noise * sigma)
    r = config.peak_radius_cells
    padded = np.pad(response, ((0, 0), (r, r)), constant_values=-np.inf)
    n = response.shape[1]
    local_max = np.max(np.stack([padded[:, k:k + n] for k in range(2 * r + 1)]), axis=0)
    peak = (response >= threshold) & (response >= local_max) & grid.filter_ok
    peak[:, [0, -1]] = False
    rows, cols = np.nonzero(peak)
    f0 = response[rows, cols - 1]
    f1 = response[rows, cols]
    f2 = response[rows, cols + 1]
    denom = f0 - 2.0 * f1 + f2
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(denom < 0.0, 0.5 * (f0 - f2) / denom, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    y = grid.y_m[cols] + delta * config.cell_m
    points = np.column_stack([grid.x_m[rows], y])
    return Candidates(points, rows, f1, threshold)


