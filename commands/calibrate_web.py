"""`siwnet calibrate web`: the calibration page (web/calibration_editor.py) on a frame, saving to OUT."""

from __future__ import annotations

from pathlib import Path

from siwnet.calibration.calibration import Calibration, CalibrationError, FrameError
from siwnet.calibration.reading import calibration_from_text, load_calibration, load_camera_info
from siwnet.calibration.safe_yaml import MAX_FILE_BYTES
from siwnet.commands import options
from siwnet.commands.calibrate import check_output, read_frame
from siwnet.commands.options import UsageError
from siwnet.trust import TrustPolicy, UntrustedFileError
from siwnet.web.page_access import PageAccess, login_link, page_lines


def run_web(args) -> int:
    from siwnet.web.calibration_editor import CalibrationEditor
    from siwnet.web.calibration_server import calibration_server

    output = args.output or args.calib
    if output is None:
        raise UsageError("expected -o OUT.yaml (or --calib EXISTING, which the page then saves to)")
    check_output(output, args.force)
    if not 0 <= args.port < 65536:
        raise UsageError(f"--port {args.port}: expected 0 to 65535")
    token = options.page_token(args.token_file, args.host, "--host")
    calibration = _start_calibration(args.calib, options.trust_policy(args.trusted_key)) if args.calib else None
    info = load_camera_info(args.intrinsics) if args.intrinsics else None
    frame = read_frame(args.frame)
    try:
        editor = CalibrationEditor(frame, output, args.force, calibration, info, args.bev_size)
    except FrameError as error:
        raise FrameError(f"frame {args.frame}: {error}") from None
    access = None if token is None else PageAccess(token)
    try:
        server = calibration_server(editor, args.host, args.port, access)
    except OSError as error:
        raise UsageError(f"cannot listen on {args.host}:{args.port}: {error.strerror or error}") from None
    print(f"calibration page on {server.url} (saves {output}); Ctrl-C to stop", flush=True)
    if access is not None:
        access.announce = lambda code: print(
            f"calibration page: next one-time login link {login_link(server.url, code)}", flush=True
        )
        for line in page_lines(server.url, args.host, args.token_file, access, "calibration page"):
            print(line, flush=True)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


def _start_calibration(path: Path, trust: TrustPolicy | None) -> Calibration:
    """The --calib the page starts from; under a trust policy only a signed one, parsed from the bytes checked."""
    if trust is None:
        return load_calibration(path)
    try:
        data = trust.read_checked(path, "camera file", MAX_FILE_BYTES)
    except UntrustedFileError as error:
        raise CalibrationError(str(error)) from None
    try:
        return calibration_from_text(data.decode("utf-8"), str(path))
    except UnicodeDecodeError as error:
        raise CalibrationError(f"{path}: is not UTF-8 text (byte {error.start}); expected a YAML file") from None
