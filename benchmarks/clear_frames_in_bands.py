"""How many clear frames of a labelled set lie in each of a model's picture-quality bands (those
whose interval the bands widen, or refuse). benchmarks/README.md, Picture-quality bands.

    python benchmarks/clear_frames_in_bands.py MODEL.onnx CAMERA.yaml LABELS.csv [LABELS.csv ...]
"""

from __future__ import annotations

import sys
from collections import Counter

from siwnet.labelled.labels import read_labels
from siwnet.picture_quality import band_of
from siwnet.runtime import frames
from siwnet.runtime.estimator import FrictionEstimator


def main(model: str, camera: str, *label_files: str) -> None:
    estimator = FrictionEstimator(model, camera, decode="full", threads=1)
    for path in label_files:
        counts: Counter[str] = Counter()
        labels = read_labels(path)
        for labelled in labels.frames:
            data = frames.read_frame_bytes(labelled.image)
            band = band_of(estimator.picture_bands, estimator.checks.check(estimator.decode(data), data) or {})
            counts["outside every band" if band is None else band.name] += 1
        print(f"{path}: {len(labels.frames)} frames: " + ", ".join(f"{n} {c}" for n, c in counts.most_common()))


if __name__ == "__main__":
    main(*sys.argv[1:])
