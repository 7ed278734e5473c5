"""Where an int8 model's errors show: its outputs against its fp32 model's on the self-test's
textures, over a grid of brightness and contrast.

    python benchmarks/known_answer_grid.py --int8 M-int8.onnx [--fp32 M.onnx]

Prints a markdown table: for each texture mean (rows) and spread (columns), the largest of
|friction diff| / 0.01 and |bound diff| / 0.02, the export's drift limits (1 is the limit).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from siwnet.runtime.known_answers import QUANTISED_LIMITS, TextureSpec, known_inputs
from siwnet.runtime.session import open_session

REPO = Path(__file__).resolve().parent.parent
MEANS = (40, 90, 140, 190, 230)
SPREADS = (6, 25, 60, 110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--int8", required=True)
    parser.add_argument("--fp32", default=str(REPO / "models" / "siwnet-demo.onnx"))
    args = parser.parse_args(argv)
    specs = [
        TextureSpec(7 * mean + spread, (mean, mean - 6, mean - 12), (spread,) * 3)
        for mean in MEANS
        for spread in SPREADS
    ]
    bevs = known_inputs(specs, (324, 324, 3))
    fp32, int8 = (
        dict(zip(("friction", "sigma", "lower", "upper"), open_session(path).run(None, {"bev": bevs})))
        for path in (args.fp32, args.int8)
    )
    ratio = np.maximum.reduce(
        [np.abs(int8["friction"] - fp32["friction"]) / QUANTISED_LIMITS["friction"]]
        + [np.abs(int8[name] - fp32[name]) / QUANTISED_LIMITS["bounds"] for name in ("lower", "upper")]
    )
    print("| mean | " + " | ".join(f"spread {s}" for s in SPREADS) + " |")
    print("| ---: |" + " ---: |" * len(SPREADS))
    for row, mean in enumerate(MEANS):
        cells = ratio[row * len(SPREADS) : (row + 1) * len(SPREADS)]
        print(f"| {mean} | " + " | ".join(f"{v:.2f}" for v in cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
