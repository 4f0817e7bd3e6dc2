"""Training augmentation: the virtual camera's geometry, then colour and blur.

Geometry (applied through :func:`pose3d.crops.crop_camera`, so the labels follow exactly):
zoom, roll about the optical axis, shift of the looked-at point, horizontal mirror with the
left/right joint swap. Appearance (albumentations): colour jitter and Gaussian blur. Occlusion
comes last, from :mod:`occluders` (see :mod:`pose3d.data`).

The ranges are this example's defaults; the paper names the kinds of augmentation, not their
ranges. Everything random is drawn from an explicit generator, so an item depends only on its
seed (see :func:`occluders.torch.item_generator`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

os.environ.setdefault("NO_ALBUMENTATIONS_UPDATE", "1")


@dataclass(frozen=True)
class Geometry:
    """One draw of the geometric augmentation (arguments of :func:`pose3d.crops.crop_camera`)."""

    zoom: float = 1.0
    roll: float = 0.0
    shift: tuple[float, float] = (0.0, 0.0)
    flip: bool = False


@dataclass(frozen=True)
class Augmentation:
    """Ranges of the training augmentation.

    Attributes
    ----------
    zoom : (float, float)
        Extra magnification, drawn log-uniformly.
    roll : float
        Maximum in-plane rotation in degrees, drawn uniformly in ``[-roll, roll]``.
    shift : float
        Maximum shift of the looked-at point, as a fraction of the box's larger side (uniform in
        a disc).
    flip : float
        Probability of a horizontal mirror.
    brightness, contrast, saturation : float
        Colour-jitter factors are drawn from ``[1 - x, 1 + x]``.
    hue : float
        Hue shift drawn from ``[-hue, hue]`` (fraction of the hue circle).
    blur : float
        Probability of a Gaussian blur with sigma in ``blur_sigma`` pixels.
    blur_sigma : (float, float)
    """

    zoom: tuple[float, float] = (0.85, 1.15)
    roll: float = 20.0
    shift: float = 0.05
    flip: float = 0.5
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.05
    blur: float = 0.2
    blur_sigma: tuple[float, float] = (0.5, 1.5)

    def __post_init__(self) -> None:
        lo, hi = self.zoom
        if not 0 < lo <= hi:
            raise ValueError(f"zoom must be (lo, hi) with 0 < lo <= hi; got {self.zoom}")
        for name in ("flip", "blur"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be a probability in [0, 1]")
        object.__setattr__(self, "_pipeline", None)  # built lazily: albumentations imports slowly

    def geometry(self, rng: np.random.Generator) -> Geometry:
        """Draw the geometric augmentation."""
        lo, hi = self.zoom
        zoom = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        roll = float(rng.uniform(-self.roll, self.roll))
        angle, radius = rng.uniform(0, 2 * np.pi), self.shift * np.sqrt(rng.uniform())
        shift = (float(radius * np.cos(angle)), float(radius * np.sin(angle)))
        return Geometry(zoom, roll, shift, bool(rng.random() < self.flip))

    def pipeline(self) -> Any:
        """The albumentations pipeline of the appearance augmentation."""
        if self._pipeline is None:
            import albumentations as A

            b, c, s = self.brightness, self.contrast, self.saturation
            pipeline = A.Compose(
                [
                    A.ColorJitter(
                        brightness=(1 - b, 1 + b),
                        contrast=(1 - c, 1 + c),
                        saturation=(1 - s, 1 + s),
                        hue=(-self.hue, self.hue),
                        p=1.0,
                    ),
                    A.GaussianBlur(blur_limit=0, sigma_limit=self.blur_sigma, p=self.blur),
                ]
            )
            object.__setattr__(self, "_pipeline", pipeline)
        return self._pipeline

    def appearance(self, image: np.ndarray, seed: int) -> np.ndarray:
        """Colour jitter and blur of an RGB uint8 image, reproducibly from ``seed``."""
        pipeline = self.pipeline()
        pipeline.set_random_seed(int(seed))
        return pipeline(image=image)["image"]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_pipeline"] = None  # rebuilt in each DataLoader worker
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
