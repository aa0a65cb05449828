"""Pictures of the scene with PyBullet's CPU tiny renderer (works headless, needs no GPU)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient


@dataclass(frozen=True)
class Camera:
    """A look-at camera; the default frames both arms, the table region and the platform."""

    target: tuple[float, float, float] = (0.35, 0.0, 0.2)
    distance: float = 1.25
    yaw: float = 55.0
    pitch: float = -28.0
    width: int = 320
    height: int = 240
    fov: float = 55.0

    def render(self, client: BulletClient) -> np.ndarray:
        """An RGB frame, uint8 of shape (height, width, 3)."""
        view = client.computeViewMatrixFromYawPitchRoll(
            self.target, self.distance, self.yaw, self.pitch, 0.0, 2
        )
        projection = client.computeProjectionMatrixFOV(
            self.fov, self.width / self.height, 0.05, 5.0
        )
        _, _, rgba, _, _ = client.getCameraImage(
            self.width,
            self.height,
            view,
            projection,
            renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
        )
        frame = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return frame[:, :, :3].copy()
