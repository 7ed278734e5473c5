"""A copy of a model without its picture-quality bands: the baseline `make bands-bench` scores beside it.

python benchmarks/without_bands.py MODEL.onnx OUT.onnx
"""

from __future__ import annotations

import sys

from siwnet.export.picture_bands import write_bands
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL

if __name__ == "__main__":
    write_bands(sys.argv[1], (), DEFAULT_INTERVAL_LEVEL, sys.argv[2])
