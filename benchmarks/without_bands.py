"""A copy of a model without its picture-quality bands: the baseline `make bands-bench` scores beside it.

python benchmarks/without_bands.py MODEL.onnx OUT.onnx
"""

from __future__ import annotations

import sys
from pathlib import Path

import onnx

from siwnet.picture_quality import PICTURE_BANDS_KEY


def main(source: str, target: str) -> None:
    model = onnx.load(source)
    for prop in list(model.metadata_props):
        if prop.key == PICTURE_BANDS_KEY:
            model.metadata_props.remove(prop)
    Path(target).parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, target)


if __name__ == "__main__":
    main(*sys.argv[1:3])
