"""Add the self-test to a float model that an earlier export wrote without one (needs [train]):

    python deploy/stamp_self_test.py MODEL.onnx [-o OUT.onnx]

The model's graph is left as it is (its outputs do not change); its known answers are its
own outputs here on the road-like default textures, and its graph's hash is recorded, as
`siwnet export` does for every model it writes. int8 models get theirs from their fp32
model instead: make them again with `siwnet export --quantize` or deploy/int8_model.py.
"""

from __future__ import annotations

import argparse
import sys

import onnx

from siwnet.export import ExportError
from siwnet.export.onnx_export import save_model
from siwnet.export.self_test import stamp_self_test
from siwnet.model_contract import QUANTIZATION_KEY


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("-o", "--output", help="where to write it (default: replace MODEL)")
    args = parser.parse_args(argv)
    try:
        model = onnx.load(args.model)
        quantization = {p.key: p.value for p in model.metadata_props}.get(QUANTIZATION_KEY)
        if quantization != "none":
            raise ExportError(f"{QUANTIZATION_KEY} is {quantization!r}: only a float model is its own reference")
        stamp_self_test(model, model)
        save_model(model, args.output or args.model)
    except (OSError, ValueError, ExportError) as error:
        print(f"stamp_self_test.py: {args.model}: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.output or args.model} with its self-test")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
