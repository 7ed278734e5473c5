"""`siwnet synth`: draw synthetic winter road frames with grip labels."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siwnet.calibration.calibration import CalibrationError
from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.options import UsageError
from siwnet.runtime.machine import usable_cores
from siwnet.synth import SynthError
from siwnet.synth.dataset import print_progress, write_dataset
from siwnet.synth.view import check_drawing_size

DESCRIPTION = """Draw synthetic winter road frames (dry, wet, slush, snow, ice; lighting,
shadows, dusk, vehicles ahead) through a calibrated camera, with grip labels from the
wheel tracks in the ROI. Writes DIR/frames/*.jpg, DIR/labels.csv (image,grip,timestamp,group),
DIR/metadata.jsonl and DIR/camera.yaml. The same seed gives the same frames."""


def main(argv: list[str], prog: str = "siwnet synth") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--count", type=int, required=True, help="number of frames")
    parser.add_argument("--seed", type=int, default=0, help="data set seed (default %(default)s)")
    parser.add_argument(
        "--calib", type=Path, default=DEFAULT_CAMERA, help="calibration file (default: the bundled camera)"
    )
    parser.add_argument(
        "--size", default=None, help="draw WIDTHxHEIGHT instead of the calibration's size (camera.yaml follows)"
    )
    parser.add_argument(
        "--workers", type=int, default=usable_cores(), help="draw processes (default: the usable cores, %(default)s)"
    )
    parser.add_argument(
        "--drive-frames",
        type=int,
        default=None,
        help="frames per drive (default: 4 ... 12 at random; 1: every frame its own drive)",
    )
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality (default %(default)s)")
    parser.add_argument(
        "--split-scenes",
        type=float,
        default=None,
        metavar="SHARE",
        help="draw this share (0 ... 1) of the drives as split scenes (ice in one wheel track, "
        "wet left / dry right, a slush ridge between the tracks, snow at the edge) and label every "
        "frame per wheel track of the camera file too: labels.csv gains grip_left,grip_right",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace a data set already in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)

    try:
        if args.workers < 1:
            raise UsageError(f"--workers {args.workers}: expected 1 or more")
        if args.seed < 0:
            raise UsageError(f"--seed {args.seed}: expected 0 or more")
        size = check_drawing_size(args.size) if args.size is not None else None
        calibration = load_calibration(args.calib)
        summary = write_dataset(
            args.out,
            args.count,
            args.seed,
            calibration,
            calibration_path=args.calib,
            size=size,
            workers=args.workers,
            quality=args.quality,
            overwrite=args.overwrite,
            progress=None if args.quiet else print_progress,
            drive_frames=args.drive_frames,
            split_share=args.split_scenes,
        )
    except (UsageError, CalibrationError, SynthError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{prog}: cannot write {error.filename or args.out}: {error.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; {args.out}/labels.csv was not written", file=sys.stderr)
        return 130
    states = ", ".join(f"{state} {number}" for state, number in sorted(summary.road_states.items()))
    print(
        f"wrote {summary.count} frames to {summary.out_dir} in {summary.seconds:.1f} s "
        f"({summary.count / max(summary.seconds, 1e-9):.1f} frames/s): {states}; "
        f"{summary.occluded} with the ROI partly hidden"
    )
    return 0
