"""`siwnet calibrate points|ground|tracks|check|preview|web`: make, inspect and preview a calibration.

Exit codes: 0 done, 2 unusable arguments or files (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.calibration import (
    DEFAULT_BEV_SIZE,
    Calibration,
    CalibrationError,
    FrameError,
)
from siwnet.calibration.create import calibration_from_ground, calibration_from_points
from siwnet.calibration.preview import draw_preview
from siwnet.calibration.reading import (
    MAX_BEV_SIDE,
    MAX_IMAGE_SIDE,
    calibration_from_text,
    load_calibration,
    load_camera_info,
)
from siwnet.calibration.warp import BevWarp
from siwnet.calibration.wheel_tracks import WheelTracks
from siwnet.calibration.writing import save_calibration
from siwnet.commands import options
from siwnet.commands.calibration_summary import summary
from siwnet.commands.options import UsageError
from siwnet.regular_files import NotARegularFileError, existing_regular_file
from siwnet.runtime.frames import decode_frame, read_frame_bytes


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse would print the usage block and exit
        raise UsageError(f"{message}; see {self.prog} --help")


def main(argv: list[str], prog: str = "siwnet calibrate") -> int:
    parser = build_parser(prog)
    try:
        args = parser.parse_args(argv)
        if args.action is None:
            parser.print_help()
            return 2
        return args.run(args)
    except UsageError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except (CalibrationError, FrameError) as error:
        print(f"{prog} {getattr(args, 'action', '') or ''}: {error}".replace(" :", ":"), file=sys.stderr)
        return 2


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = OneLineParser(prog=prog, description="Make, check and preview a per-camera calibration file.")
    actions = parser.add_subparsers(
        dest="action", parser_class=OneLineParser, metavar="{points,ground,tracks,check,preview,web}"
    )

    points = actions.add_parser(
        "points", help="calibration from four image points TL TR BR BL (e.g. picked on lane markings)"
    )
    points.add_argument(
        "--image-size", type=image_size_argument, required=True, metavar="WxH", help="frame size, e.g. 1920x1024"
    )
    points.add_argument(
        "--points",
        type=point_argument,
        nargs=4,
        required=True,
        metavar="X,Y",
        help="ROI corners in undistorted image pixels: far-left, far-right, near-right, near-left",
    )
    points.add_argument(
        "--intrinsics", type=Path, help="optional ROS camera_info YAML whose camera matrix and distortion to keep"
    )
    points.add_argument(
        "--camera-name", default="camera", help="camera_name to store (default: camera, or the intrinsics')"
    )
    _output_arguments(points)
    points.set_defaults(run=run_points)

    ground = actions.add_parser("ground", help="calibration from intrinsics, mount and a metric ROI on a flat road")
    ground.add_argument(
        "--intrinsics", type=Path, required=True, help="ROS camera_info YAML (camera_matrix, optional distortion)"
    )
    ground.add_argument("--height", type=float, required=True, help="camera height above the road, metres")
    ground.add_argument("--pitch-deg", type=float, default=0.0, help="downward tilt of the camera (default 0)")
    ground.add_argument(
        "--roll-deg", type=float, default=0.0, help="roll, positive lowers the camera's right side (default 0)"
    )
    ground.add_argument("--yaw-deg", type=float, default=0.0, help="yaw, positive turns the camera left (default 0)")
    ground.add_argument(
        "--near", type=float, default=6.5, help="near edge of the ROI, metres ahead (default 6.5, the paper's)"
    )
    ground.add_argument("--far", type=float, default=17.5, help="far edge of the ROI, metres ahead (default 17.5)")
    ground.add_argument("--left", type=float, default=2.0, help="ROI extent to the left, metres (default 2)")
    ground.add_argument("--right", type=float, default=2.0, help="ROI extent to the right, metres (default 2)")
    _output_arguments(ground)
    ground.set_defaults(run=run_ground)

    tracks = actions.add_parser("tracks", help="add the left and right wheel tracks (strips along the ROI) to a file")
    tracks.add_argument("calibration", type=Path, help="calibration file to add them to (rewritten in place)")
    tracks.add_argument(
        "--track-width",
        type=float,
        required=True,
        metavar="M",
        help="distance between the left and right wheel centres, metres (a car: about 1.55)",
    )
    tracks.add_argument(
        "--strip-width",
        type=float,
        default=0.5,
        metavar="M",
        help="width of each track's strip, centred on its wheels (default 0.5 m)",
    )
    tracks.add_argument(
        "--roi-width",
        type=float,
        metavar="M",
        help="the ROI's width on the ground, metres, centred on the vehicle; only for a file "
        "without ground_roi_m (made with `calibrate points`)",
    )
    tracks.add_argument("-o", "--output", type=Path, help="write to this file instead (with --force to replace one)")
    tracks.add_argument("--force", action="store_true", help="replace an existing -o file")
    tracks.set_defaults(run=run_tracks)

    check = actions.add_parser("check", help="validate a calibration file and print its summary")
    check.add_argument("calibration", type=Path, help="calibration file, or a baked model (its calibration)")
    check.add_argument("--frame", type=Path, help="also check that this frame (PNG or JPEG) has the calibration's size")
    check.set_defaults(run=run_check)

    preview = actions.add_parser("preview", help="picture of the frame with the ROI and the warped BEV beside it")
    preview.add_argument("calibration", type=Path)
    preview.add_argument("frame", type=Path, help="a frame of this camera (PNG or JPEG)")
    preview.add_argument("-o", "--output", type=Path, required=True, help="picture to write (.png or .jpg)")
    preview.add_argument("--antialias", action="store_true", help="warp with the anti-aliased mode")
    preview.add_argument("--width", type=int, help="scale the picture to this width in pixels")
    preview.set_defaults(run=run_preview)

    web = actions.add_parser("web", help="a page to drag the ROI's corners on a frame, with the live BEV and check")
    web.add_argument("frame", type=Path, help="a frame of this camera (PNG or JPEG)")
    start = web.add_mutually_exclusive_group()
    start.add_argument("--calib", type=Path, help="an existing calibration to start from (default output)")
    start.add_argument("--intrinsics", type=Path, help="ROS camera_info YAML: keeps its lens, allows ground geometry")
    web.add_argument("-o", "--output", type=Path, help="calibration file the page saves (default: the --calib file)")
    web.add_argument("--force", action="store_true", help="let the page replace an existing output file")
    web.add_argument(
        "--bev-size",
        type=bev_size_argument,
        default=DEFAULT_BEV_SIZE,
        metavar="WxH",
        help="warp output size without --calib (default 324x324)",
    )
    web.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; another address needs --token-file)",
    )
    options.add_token_file(web)
    options.add_trust(web)
    web.add_argument("--port", type=int, default=8765, help="port to listen on (default 8765; 0 picks a free one)")
    web.set_defaults(run=run_web)
    return parser


def _output_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bev-size",
        type=bev_size_argument,
        default=DEFAULT_BEV_SIZE,
        metavar="WxH",
        help="warp output size (default 324x324)",
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="calibration file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing output file")


def size_argument(text: str, smallest: int = 1, largest: int = MAX_IMAGE_SIDE) -> tuple[int, int]:
    """WIDTHxHEIGHT within the sides a calibration file may hold (so that `check` reads it back)."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(part.isdigit() and int(part) > 0 for part in parts):
        raise argparse.ArgumentTypeError(f"{text!r} is not a size; expected WIDTHxHEIGHT such as 1920x1024")
    if not all(smallest <= int(part) <= largest for part in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected sides from {smallest} to {largest} pixels")
    return int(parts[0]), int(parts[1])


def image_size_argument(text: str) -> tuple[int, int]:
    return size_argument(text, 1, MAX_IMAGE_SIDE)


def bev_size_argument(text: str) -> tuple[int, int]:
    return size_argument(text, 2, MAX_BEV_SIDE)


def point_argument(text: str) -> tuple[float, float]:
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a point; expected X,Y such as 719,675") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite point")
    return x, y


def check_output(path: Path, force: bool) -> None:
    try:
        existing_regular_file(path)  # --force replaces a file, never a device or FIFO
    except NotARegularFileError as error:
        raise UsageError(f"cannot write {error}") from None
    if path.exists() and not force:
        raise UsageError(f"{path} exists; pass --force to replace it")
    if not path.parent.is_dir():
        raise UsageError(f"cannot write {path}: folder {path.parent} does not exist")


def _save(calibration: Calibration, path: Path) -> None:
    try:
        save_calibration(calibration, path)
    except OSError as error:
        raise UsageError(f"cannot write {path}: {error.strerror or error}") from None
    print(f"wrote {path}")


def run_points(args) -> int:
    check_output(args.output, args.force)
    info = load_camera_info(args.intrinsics) if args.intrinsics else None
    calibration = calibration_from_points(
        args.image_size, np.array(args.points), args.bev_size, args.camera_name, info, source="--points"
    )
    _save(calibration, args.output)
    return 0


def run_ground(args) -> int:
    check_output(args.output, args.force)
    info = load_camera_info(args.intrinsics)
    calibration = calibration_from_ground(
        info,
        args.height,
        args.near,
        args.far,
        args.left,
        args.right,
        args.pitch_deg,
        args.roll_deg,
        args.yaw_deg,
        args.bev_size,
    )
    _save(calibration, args.output)
    return 0


def run_tracks(args) -> int:
    calibration = load_calibration(args.calibration)
    output = args.output or args.calibration
    if args.output is not None:
        check_output(args.output, args.force)
    for name in ("track_width", "strip_width", "roi_width"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise UsageError(f"--{name.replace('_', '-')} {value}: expected a finite number of metres")
    if calibration.ground_roi_m is not None and args.roi_width is not None:
        raise UsageError("--roi-width: the file has ground_roi_m, which sets the ROI's width; leave --roi-width out")
    if calibration.ground_roi_m is None and args.roi_width is None:
        raise UsageError(
            f"{args.calibration} has no ground geometry (ground_roi_m): give the ROI's width on the "
            "ground with --roi-width M"
        )
    tracks = WheelTracks(args.track_width, args.strip_width, args.roi_width)
    _save(dataclasses.replace(calibration, wheel_tracks=tracks), output)
    return 0


def run_check(args) -> int:
    if args.calibration.suffix.lower() == ".onnx":
        calibration = _baked_calibration(args.calibration)
        print(f"{args.calibration}: baked model; its calibration is valid")
    else:
        calibration = load_calibration(args.calibration)
        print(f"{args.calibration}: valid calibration")
    print(summary(calibration))
    if args.frame is not None:
        frame = read_frame(args.frame)
        BevWarp(calibration).check_frame(frame)
        print(f"frame {args.frame}: {frame.shape[1]}x{frame.shape[0]}, matches the calibration")
    return 0


def _baked_calibration(path: Path):
    """The calibration a baked model (`siwnet bake`) carries, read back as the runtime reads it."""
    from siwnet.model_contract import ModelContractError, is_baked, read_baked_input
    from siwnet.runtime.estimator import open_model
    from siwnet.runtime.session import SessionSettings

    try:
        session = open_model(path, SessionSettings(intra_op_threads=1), "cpu")
        if not is_baked(session):
            raise CalibrationError(
                f"{path}: not a baked model (its input is not the camera frame): "
                "give the calibration file, or bake the model with `siwnet bake`"
            )
        return calibration_from_text(read_baked_input(session, str(path)).calibration_text, f"{path} (its calibration)")
    except ModelContractError as error:
        raise CalibrationError(str(error)) from None


def run_preview(args) -> int:
    calibration = load_calibration(args.calibration)
    if args.output.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise UsageError(f"-o {args.output}: expected a .png or .jpg file name")
    if args.width is not None and not 64 <= args.width <= 16384:
        raise UsageError(f"--width {args.width}: expected 64 to 16384 pixels")
    frame = read_frame(args.frame)
    BevWarp(calibration).check_frame(frame)
    picture = draw_preview(calibration, frame, antialias=args.antialias, width=args.width)
    if not args.output.parent.is_dir() or not cv2.imwrite(str(args.output), picture):
        raise UsageError(f"cannot write {args.output}; check that its folder exists and is writable")
    print(f"wrote {args.output} ({picture.shape[1]}x{picture.shape[0]})")
    return 0


def run_web(args) -> int:
    from siwnet.commands.calibrate_web import run_web as run  # the pages' modules load only for this action

    return run(args)


def read_frame(path: Path) -> np.ndarray:
    """The frame as BGR, read as siwnet-infer reads it (pixel limit checked before decoding)."""
    try:
        return decode_frame(read_frame_bytes(path))
    except FrameError as error:
        raise FrameError(f"frame {path}: {error}") from None
