"""Whether a screenshot of the viewer shows the scene: pixels of the viz's own colours in the 3D view.

The viewer draws on a canvas the page cannot be asked about, so the screenshot script checks the
image: the people (crimson), the base plan (dodger blue), the predictions (hot pink) and the robot
(steel blue spheres) each need some pixels near their colour (:mod:`services.viz.scene`) inside the
3D view's part of the window. Lighting shades the spheres, so the match is by distance in RGB.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from services.viz.scene import HUMAN_COLOR, PLAN_BASE_COLOR, PREDICTION_COLOR, ROBOT_COLOR

#: What must be seen, by its colour.
SUBJECTS = {"robot": ROBOT_COLOR[:3], "people": HUMAN_COLOR, "plan": PLAN_BASE_COLOR,
            "predictions": PREDICTION_COLOR}  # fmt: skip
#: The 3D view in the default blueprint: the left 3/5 of the window below the top bar (fractions).
SCENE_BOX = (0.0, 0.05, 0.58, 0.95)


def color_counts(png: bytes, colors: dict[str, tuple[int, int, int]] = SUBJECTS,
                 box: tuple[float, float, float, float] = SCENE_BOX, tolerance: float = 40.0) -> dict[str, int]:
    """Pixels within ``tolerance`` (RGB distance) of each colour inside ``box`` of the image."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)
    h, w, _ = rgb.shape
    part = rgb[int(box[1] * h):int(box[3] * h), int(box[0] * w):int(box[2] * w)]
    return {name: int((np.linalg.norm(part - np.array(c), axis=2) < tolerance).sum()) for name, c in colors.items()}


def missing(counts: dict[str, int], min_pixels: int = 30) -> list[str]:
    """The subjects with fewer than ``min_pixels`` pixels."""
    return [name for name, n in counts.items() if n < min_pixels]
