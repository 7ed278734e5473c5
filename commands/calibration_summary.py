"""The summary `siwnet calibrate check` prints: the camera, the ROI, the ground geometry, the
wheel tracks and how densely the warp samples the frame."""

from __future__ import annotations

from siwnet.calibration.calibration import Calibration
from siwnet.calibration.sampling import roi_area_px, sampling_across_edges, sampling_at_edges
from siwnet.calibration.warp import supersampling_for
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.text_escape import escape_text


def tracks_summary(calibration: Calibration) -> str:
    """One line: the wheel tracks in metres and the BEV columns each strip covers."""
    tracks = calibration.wheel_tracks
    assert tracks is not None
    spans = "; ".join(
        f"{name} BEV columns {first:.1f} to {last:.1f}"
        for name, (first, last) in track_columns(calibration, tracks).items()
    )
    width = "" if tracks.roi_width_m is None else f", ROI {tracks.roi_width_m:g} m wide"
    return f"wheel tracks: {tracks.track_width_m:g} m apart, strips {tracks.strip_width_m:g} m wide{width}: {spans}"


def summary(calibration: Calibration) -> str:
    """The human-readable summary `calibrate check` prints."""
    # The name is the file's text: escaped, so that it cannot move the cursor or hide a line.
    lines = [
        f"camera: {escape_text(calibration.camera_name)}, {calibration.image_width}x{calibration.image_height} pixels"
    ]
    if calibration.camera_matrix is not None:
        k = calibration.camera_matrix
        lens = f"{calibration.distortion_model} distortion" if calibration.has_distortion else "no lens distortion"
        lines.append(f"intrinsics: fx {k[0, 0]:.2f}, fy {k[1, 1]:.2f}, cx {k[0, 2]:.2f}, cy {k[1, 2]:.2f}; {lens}")
    else:
        lines.append("intrinsics: none (ROI from image points; frames taken as undistorted)")
    lines.append(f"bev: {calibration.bev_size[0]}x{calibration.bev_size[1]} pixels")
    corners = "  ".join(
        f"{name} ({x:.1f}, {y:.1f})" for name, (x, y) in zip(("TL", "TR", "BR", "BL"), calibration.roi_image_points)
    )
    lines.append(f"roi corners (undistorted image px): {corners}")
    area = roi_area_px(calibration)
    share = 100 * area / (calibration.image_width * calibration.image_height)
    lines.append(f"roi area: {area:.0f} px^2 ({share:.1f}% of the image)")
    if calibration.ground_roi_m is not None:
        roi = calibration.ground_roi_m
        lines.append(
            f"ground roi: {roi['near']:g} to {roi['far']:g} m ahead, {roi['left']:g} m left, {roi['right']:g} m right"
        )
    if calibration.mount is not None:
        mount = calibration.mount
        lines.append(
            f"mount: {mount['height_m']:g} m above the road, pitch {mount['pitch_deg']:g}, "
            f"roll {mount['roll_deg']:g}, yaw {mount['yaw_deg']:g} deg"
        )
    if calibration.wheel_tracks is not None:
        lines.append(tracks_summary(calibration))
    near_along, far_along = sampling_at_edges(calibration)
    near_across, far_across = sampling_across_edges(calibration)
    lines.append(
        f"sampling (frame px per BEV px): near edge {near_along:.2f} across, {near_across:.2f} in depth; "
        f"far edge {far_along:.2f} across, {far_across:.2f} in depth"
    )
    for name, value in (("across", far_along), ("in depth", far_across)):
        if value < 1:
            lines.append(
                f"warning: the far edge is upsampled {1 / value:.1f}x {name} ({value:.2f} frame px per BEV px); "
                "detail there is limited by the camera, not by the BEV"
            )
    sx, sy = supersampling_for(calibration)
    lines.append(f"anti-aliased warp: {sx}x{sy} sub-samples per BEV pixel")
    return "\n".join(lines)
