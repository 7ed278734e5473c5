"""A contact sheet of a synthetic data set: each frame beside its BEV, captioned.

python -m siwnet.commands.contact_sheet examples -o docs/synth_examples.jpg
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2

from siwnet.calibration.calibration import CalibrationError
from siwnet.runtime.frames import FrameError
from siwnet.synth.contact_sheet import contact_sheet


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m siwnet.commands.contact_sheet", description=__doc__.splitlines()[0]
    )
    parser.add_argument("folder", type=Path, help="a folder written by `siwnet synth`")
    parser.add_argument("-o", "--output", type=Path, required=True, help="JPEG to write")
    parser.add_argument("--quality", type=int, default=80)
    args = parser.parse_args(argv)
    try:
        sheet = contact_sheet(args.folder)
    except (CalibrationError, FrameError, OSError, KeyError, json.JSONDecodeError) as error:
        print(f"contact_sheet: {args.folder}: {error}", file=sys.stderr)
        return 2
    args.output.parent.mkdir(parents=True, exist_ok=True)
    _, data = cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, args.quality])
    args.output.write_bytes(data.tobytes())
    print(f"wrote {args.output} ({sheet.shape[1]}x{sheet.shape[0]}, {len(data) // 1024} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
