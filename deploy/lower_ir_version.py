"""Rewrite ONNX models in place with the lowest IR version they need (needs the [train] extra):

    python deploy/lower_ir_version.py models/siwnet-demo.onnx models/siwnet-demo-int8.onnx

Sets the IR version and the `siwnet.min_onnxruntime` metadata as `siwnet export` writes
them (siwnet.export.ir_version), for models written before the export did so. The graph is
not touched; each model is replaced only when onnxruntime gives bit-identical outputs
before and after on random, smooth and constant-colour BEVs.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import onnx

from siwnet.export.ir_version import lower_ir_version
from siwnet.export.onnx_export import parity_images, run_onnx, save_model
from siwnet.model_contract import MIN_ONNXRUNTIME_KEY


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", help="ONNX model files, rewritten in place")
    args = parser.parse_args(argv)
    bevs = parity_images()
    failed = 0
    for path in args.models:
        try:
            model = onnx.load(path)
        except Exception as error:  # OSError, or protobuf's DecodeError for a file that is not ONNX
            print(f"lower_ir_version.py: {path}: not readable as ONNX ({error})", file=sys.stderr)
            failed += 1
            continue
        before_ir = model.ir_version
        before = run_onnx(model, bevs)
        lower_ir_version(model)
        onnx.checker.check_model(model, full_check=True)
        after = run_onnx(model, bevs)
        different = [name for name in before if not np.array_equal(before[name], after[name])]
        if different:
            print(
                f"lower_ir_version.py: {path}: outputs {', '.join(different)} changed, not rewritten", file=sys.stderr
            )
            failed += 1
            continue
        save_model(model, path)
        opens = {p.key: p.value for p in model.metadata_props}.get(MIN_ONNXRUNTIME_KEY, "unknown")
        print(
            f"{path}: IR version {before_ir} -> {model.ir_version}, opens on onnxruntime >= {opens}; "
            f"outputs identical on {len(bevs)} BEVs"
        )
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
