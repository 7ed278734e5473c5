"""BEV images of a labelled data set, for training, the conformal sigma scale and the int8 activation frames.

With a calibration, full frames are decoded in full and warped by the calibration's
BevWarp, the code the runtime uses; without one, the images are taken as already-cropped
BEVs and resized to the model's input (cv2.INTER_AREA), as the reference implementation did.
(`siwnet eval` runs the deployed FrictionEstimator instead, reduced JPEG decode included.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siwnet.calibration.calibration import Calibration, FrameError
from siwnet.calibration.warp import BevWarp, resize_bev_image
from siwnet.model_contract import INPUT_SIZE
from siwnet.runtime import frames


class BevSource:
    """path -> uint8 BGR BEV of size x size."""

    def __init__(self, calibration: Calibration | None = None, size: int = INPUT_SIZE):
        if calibration is not None and tuple(calibration.bev_size) != (size, size):
            width, height = calibration.bev_size
            raise ValueError(f"the calibration's BEV is {width}x{height}, the model needs {size}x{size}")
        self.size = size
        self.warp = BevWarp(calibration) if calibration is not None else None

    def load(self, path: str | Path) -> np.ndarray:
        """The BEV of one frame file; FrameError with the reason when it cannot be read, decoded or warped."""
        try:
            frame = frames.decode_frame(frames.read_frame_bytes(path))
            if self.warp is not None:
                return self.warp.warp(frame)
            return resize_bev_image(frame, self.size)
        except ValueError as error:
            raise FrameError(str(error)) from None
