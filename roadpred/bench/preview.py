"""Camera previews: NIR image, colourized labels and an overlay per frame, and a contact sheet of scenes.

Images are composed with OpenCV and written as PNG (deterministic for the same pixels).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from roadpred.io import write_bytes_atomic

#: BGR colours of the class ids (docs/frames.md): background, road, vehicle, sky, vru, infrastructure
CLASS_BGR = np.array([[40, 110, 40], [128, 128, 128], [200, 90, 20], [70, 30, 10], [0, 140, 255], [160, 40, 160]],
                     dtype=np.uint8)


def colourize(label: np.ndarray) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) BGR image (255 = ignore: white)."""
    out = np.full((*label.shape, 3), 255, np.uint8)
    ok = label < len(CLASS_BGR)
    out[ok] = CLASS_BGR[label[ok]]
    return out


def overlay(nir: np.ndarray, label: np.ndarray, alpha: float = 0.35) -> np.ndarray:
    """NIR image with the label colours blended in and the road's outline drawn."""
    base = cv2.cvtColor(nir, cv2.COLOR_GRAY2BGR).astype(np.float32)
    mixed = (1 - alpha) * base + alpha * colourize(label).astype(np.float32)
    out = np.clip(mixed, 0, 255).astype(np.uint8)
    road = (label == 1).astype(np.uint8)
    contours, _ = cv2.findContours(road, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (0, 255, 0), 1)
    return out


def png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def render_frames(world, frame_ids, out: Path, backend: str = "egl") -> list[np.ndarray]:
    """Render the frames and write ``frame_NNNNNN_{nir,label,overlay}.png``; return the NIR images."""
    from roadpred.sensors.nir.backend import make_offscreen_renderer
    from roadpred.sensors.nir.renderer import NirRenderer
    from roadpred.sensors.suite import actual_camera_of

    camera = actual_camera_of(world)  # the camera as mounted
    gl = make_offscreen_renderer(camera.width_px, camera.height_px, backend=backend)
    images = []
    try:
        renderer = NirRenderer(world, camera, gl)
        for f in frame_ids:
            nir, label, _ = renderer.render(f)
            write_bytes_atomic(out / f"frame_{f:06d}_nir.png", png(nir))
            write_bytes_atomic(out / f"frame_{f:06d}_label.png", png(colourize(label)))
            write_bytes_atomic(out / f"frame_{f:06d}_overlay.png", png(overlay(nir, label)))
            images.append(nir)
    finally:
        gl.delete()
    return images


def contact_sheet(rows: list[tuple[str, list[np.ndarray]]], frame_ids, width_px: int = 320) -> np.ndarray:
    """Grid of NIR images: one row per scene (its name on the left), one column per frame."""
    label_w = 150
    tiles = []
    for name, images in rows:
        cells = []
        for img in images:
            h = int(round(img.shape[0] * width_px / img.shape[1]))
            cells.append(cv2.cvtColor(cv2.resize(img, (width_px, h), interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2BGR))
        row = np.concatenate(cells, axis=1)
        tag = np.full((row.shape[0], label_w, 3), 255, np.uint8)
        cv2.putText(tag, name, (6, row.shape[0] // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([tag, row], axis=1))
    head = np.full((24, tiles[0].shape[1], 3), 255, np.uint8)
    for i, f in enumerate(frame_ids):
        cv2.putText(head, f"frame {f}", (label_w + i * width_px + 6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return np.concatenate([head, *tiles], axis=0)
