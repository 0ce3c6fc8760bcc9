"""What the bench's NIR frames look like: clipped road pixels, and the appearance cues at the road border.

Per sequence, from the images the methods saw and their exact label images (nothing here reaches an
estimator):

- **saturation**: the share of road pixels (class road) at full scale (255) in every frame: its
  maximum, 95th percentile and mean, and the frames above :data:`SATURATION_LIMIT` (issue 19: "no
  sequence saturates");
- **border cues** (every :data:`CUE_EVERY`-th frame): what separates the road from the ground beside
  it in the image, measured in two bands of :data:`BAND_PX` pixels on either side of the label
  boundary between road and background, in the image's lower half (the near and middle range): the
  mean grey value outside over inside (a **brightness step**: a verge brighter than the road gives
  > 1) and the mean local contrast (standard deviation in 5x5 windows) outside over inside (a
  **texture step**). A ratio far from 1 is a cue a segmentation network can use without learning
  the road's shape; the report names the larger one where the CNN's IU_road is far above the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: share of a frame's road pixels at full scale above which the frame counts as saturated
SATURATION_LIMIT = 0.05
#: every how many frames the border cues are measured
CUE_EVERY = 10
#: width of the bands on either side of the road border [px]
BAND_PX = 6
CLASS_ROAD, CLASS_BACKGROUND = 1, 0


@dataclass
class ImageStats:
    """Accumulates :meth:`add` over one sequence's frames; :meth:`summary` is the JSON record."""

    saturated: list = field(default_factory=list)
    grey: list = field(default_factory=list)  # (inside sum, outside sum, inside n, outside n)
    texture: list = field(default_factory=list)

    def add(self, index: int, image: np.ndarray, label: np.ndarray) -> None:
        """Frame ``index``'s NIR image (H, W) uint8 and label image (H, W) uint8 (same size)."""
        if image.shape != label.shape:
            import cv2

            label = cv2.resize(label, (image.shape[1], image.shape[0]), interpolation=cv2.INTER_NEAREST)
        road = label == CLASS_ROAD
        n = int(road.sum())
        self.saturated.append(float((image[road] == 255).sum()) / n if n else 0.0)
        if index % CUE_EVERY == 0:
            self._cues(image, road, label == CLASS_BACKGROUND)

    def _cues(self, image: np.ndarray, road: np.ndarray, background: np.ndarray) -> None:
        import cv2

        h = image.shape[0]
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * BAND_PX + 1, 2 * BAND_PX + 1))
        r8 = road.astype(np.uint8)
        inside = road & (cv2.erode(r8, kernel) == 0)
        outside = background & (cv2.dilate(r8, kernel) > 0)
        inside[: h // 2] = False
        outside[: h // 2] = False
        if inside.sum() < 50 or outside.sum() < 50:
            return
        img = image.astype(np.float32)
        mean = cv2.blur(img, (5, 5))
        local = np.sqrt(np.maximum(cv2.blur(img * img, (5, 5)) - mean * mean, 0.0))
        self.grey.append((float(img[inside].sum()), float(img[outside].sum()), int(inside.sum()), int(outside.sum())))
        self.texture.append((float(local[inside].sum()), float(local[outside].sum()), int(inside.sum()),
                             int(outside.sum())))

    def summary(self) -> dict:
        """``{"road_saturated": {max, p95, mean, frames_over_limit, frames}, "border": {...}}`` (rounded)."""
        s = np.asarray(self.saturated, float)
        out: dict = {"road_saturated": None if not len(s) else {
            "max": round(float(s.max()), 6), "p95": round(float(np.percentile(s, 95)), 6),
            "mean": round(float(s.mean()), 6), "frames_over_limit": int((s > SATURATION_LIMIT).sum()),
            "frames": int(len(s)), "limit": SATURATION_LIMIT}}
        border = {}
        for name, rows in (("grey", self.grey), ("texture", self.texture)):
            if rows:
                a = np.asarray(rows, float).sum(axis=0)
                inside, outside = a[0] / a[2], a[1] / a[3]
                border[name] = {"road": round(inside, 3), "beside": round(outside, 3),
                                "ratio": round(outside / inside, 3) if inside > 0 else None}
        out["border"] = border | {"frames": len(self.grey)} if border else None
        return out


def strongest_cue(border: dict | None) -> tuple[str, float] | None:
    """(``"brightness"`` or ``"texture"``, its ratio) of the border cue farthest from 1 (in log), or None."""
    if not border:
        return None
    cues = [(name, border[key]["ratio"]) for name, key in (("brightness", "grey"), ("texture", "texture"))
            if key in border and border[key]["ratio"]]
    return max(cues, key=lambda c: abs(np.log(c[1])), default=None)
