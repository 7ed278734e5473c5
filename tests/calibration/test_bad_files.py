"""A corpus of unusable calibration files, each refused by `siwnet calibrate check` in a
subprocess with exit code 2 and one line naming the file and the problem."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from siwnet.cameras import DEFAULT_CAMERA

VALID_TEXT = Path(DEFAULT_CAMERA).read_text()
VALID = yaml.safe_load(VALID_TEXT)


def mutated(change) -> str:
    document = copy.deepcopy(VALID)
    change(document)
    return yaml.safe_dump(document, sort_keys=False)


def set_path(path: str, value):
    def change(document):
        *parents, last = path.split(".")
        node = document
        for key in parents:
            node = node[key]
        node[last] = value

    return change


def delete(path: str):
    def change(document):
        *parents, last = path.split(".")
        node = document
        for key in parents:
            node = node[key]
        del node[last]

    return change


def roi(points):
    """A calibration whose ROI is `points` with a homography that agrees with them, so
    that the only fault is the ROI's shape."""

    def change(document):
        document["siwnet"]["roi_image_points"] = points
        # Drop the metric ROI: it would (rightly) disagree with the new points first.
        del document["siwnet"]["ground_roi_m"], document["siwnet"]["mount"]

    return change


def homography(data):
    def change(document):
        document["siwnet"]["bev_from_image"]["data"] = data
        del document["siwnet"]["ground_roi_m"], document["siwnet"]["mount"]

    return change


H = VALID["siwnet"]["bev_from_image"]["data"]
BILLION_LAUGHS = (
    "\n".join(
        ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
        + [f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]" for i in range(8)]
    )
    + "\n"
)

# name -> (file content (text or bytes), text the one-line message must contain)
CORPUS = {
    "yaml_list": ("- 1\n- 2\n", "expected a mapping"),
    "empty_file": ("", "expected a mapping"),
    "only_a_comment": ("# nothing here\n", "expected a mapping"),
    "scalar": ("just text\n", "expected a mapping"),
    "deeply_nested": ("a: " + "[" * 5000 + "]" * 5000 + "\n", "nested more than"),
    "deep_mappings": ("".join(f"{' ' * i}k{i}:\n" for i in range(40)) + " " * 40 + "v: 1\n", "nested more than"),
    "billion_laughs": (BILLION_LAUGHS, "anchor or alias"),
    "anchor_and_alias": (VALID_TEXT.replace("bev_size: [324, 324]", "bev_size: &s [324, 324]"), "anchor or alias"),
    "larger_than_1_mib": ("# " + "x" * (1 << 20) + "\n", "limit"),
    "not_utf8": (b"\xff\xfe\x00garbage\x80\x81", "not UTF-8"),
    "bad_yaml_syntax": ("image_width: [1920\n", "not valid YAML"),
    "python_object_tag": ("!!python/object/apply:os.system ['echo owned']\n", "could not determine a constructor"),
    "duplicate_key": (mutated(lambda d: None) + "image_width: 640\n", "repeats the key 'image_width'"),
    "two_documents": (mutated(lambda d: None) + "---\nimage_width: 1\n", "several YAML documents"),
    "camera_info_only": (mutated(delete("siwnet")), "siwnet: missing"),
    "missing_image_width": (mutated(delete("image_width")), "image_width: missing"),
    "missing_bev_from_image": (mutated(delete("siwnet.bev_from_image")), "siwnet.bev_from_image: missing"),
    "missing_roi_points": (mutated(delete("siwnet.roi_image_points")), "siwnet.roi_image_points: missing"),
    "siwnet_not_a_mapping": (mutated(set_path("siwnet", [1, 2])), "siwnet: a list"),
    "unknown_top_level_key": (mutated(set_path("camera_matrx", 1)), "camera_matrx: unknown key"),
    "unknown_siwnet_key": (mutated(set_path("siwnet.bev_sise", [324, 324])), "siwnet.bev_sise: unknown key"),
    "width_is_text": (mutated(set_path("image_width", "1920")), "image_width"),
    "width_is_bool": (mutated(set_path("image_height", True)), "image_height"),
    "width_is_negative": (mutated(set_path("image_width", -5)), "image_width"),
    "unknown_version": (mutated(set_path("siwnet.version", 2)), "siwnet.version: 2 is not supported"),
    "bev_size_zero": (mutated(set_path("siwnet.bev_size", [0, 324])), "siwnet.bev_size"),
    "homography_wrong_rows": (
        mutated(set_path("siwnet.bev_from_image.rows", 2)),
        "siwnet.bev_from_image: rows 2, cols 3",
    ),
    "homography_wrong_count": (mutated(set_path("siwnet.bev_from_image.data", H[:8])), "siwnet.bev_from_image.data"),
    "camera_matrix_4x4": (mutated(set_path("camera_matrix.cols", 4)), "camera_matrix: rows 3, cols 4"),
    "camera_matrix_not_intrinsic": (
        mutated(set_path("camera_matrix.data", [1, 0, 0, 0, 1, 0, 0.1, 0, 1])),
        "camera_matrix",
    ),
    "distortion_wrong_count": (mutated(set_path("distortion_coefficients.cols", 4)), "distortion_coefficients"),
    "distortion_unknown_model": (
        mutated(set_path("distortion_model", "fisheye_magic")),
        "distortion_model: 'fisheye_magic'",
    ),
    "homography_nan": (mutated(set_path("siwnet.bev_from_image.data", [float("nan")] + H[1:])), "is not finite"),
    "point_infinite": (
        mutated(set_path("siwnet.roi_image_points", [[float("inf"), 675]] + VALID["siwnet"]["roi_image_points"][1:])),
        "is not finite",
    ),
    "point_is_text": (
        mutated(set_path("siwnet.roi_image_points", [["a", 675]] + VALID["siwnet"]["roi_image_points"][1:])),
        "expected a number",
    ),
    "three_points": (
        mutated(set_path("siwnet.roi_image_points", VALID["siwnet"]["roi_image_points"][:3])),
        "roi_image_points",
    ),
    "point_outside_image": (
        mutated(roi([[719, 675], [1257, 675], [1713, 1100], [263, 958]])),
        "outside the 1920x1024 image",
    ),
    "degenerate_roi": (mutated(roi([[700, 675], [1000, 675], [1300, 675], [263, 958]])), "degenerate"),
    "coincident_corners": (mutated(roi([[719, 675], [719, 675], [1713, 958], [263, 958]])), "degenerate"),
    "non_convex_roi": (mutated(roi([[719, 675], [1257, 675], [1713, 958], [1000, 700]])), "not convex"),
    "self_intersecting_roi": (mutated(roi([[719, 675], [1257, 675], [263, 958], [1713, 958]])), "self-intersecting"),
    "anticlockwise_roi": (mutated(roi([[719, 675], [263, 958], [1713, 958], [1257, 675]])), "anticlockwise"),
    "homography_disagrees": (mutated(homography(H[:2] + [H[2] + 0.001] + H[3:])), "does not map roi_image_points"),
    "homography_singular": (mutated(homography([0.0] * 9)), "singular"),
    "homography_badly_conditioned": (mutated(homography([1, 0, 0, 0, 1e-9, 0, 0, 0, 1])), "badly conditioned"),
    "ground_roi_disagrees": (mutated(set_path("siwnet.ground_roi_m.far", 18.5)), "differ by"),
    "ground_roi_inverted": (mutated(set_path("siwnet.ground_roi_m.near", 20.0)), "0 < near < far"),
    "mount_below_road": (mutated(set_path("siwnet.mount.height_m", -1.0)), "siwnet.mount.height_m"),
    "mount_missing_height": (mutated(delete("siwnet.mount.height_m")), "siwnet.mount.height_m: missing"),
    "tracks_not_a_mapping": (
        mutated(set_path("siwnet.wheel_tracks", [1.55, 0.5])),
        "siwnet.wheel_tracks: expected a mapping",
    ),
    "tracks_unknown_key": (
        mutated(set_path("siwnet.wheel_tracks.gauge_m", 1.5)),
        "siwnet.wheel_tracks.gauge_m: unknown key",
    ),
    "tracks_width_missing": (mutated(delete("siwnet.wheel_tracks.track_width_m")), "track_width_m: missing"),
    "tracks_width_is_text": (mutated(set_path("siwnet.wheel_tracks.track_width_m", "1.55")), "track_width_m: str"),
    "tracks_width_is_bool": (mutated(set_path("siwnet.wheel_tracks.track_width_m", True)), "track_width_m: bool"),
    "tracks_width_nan": (
        mutated(set_path("siwnet.wheel_tracks.track_width_m", float("nan"))),
        "finite number of metres",
    ),
    "tracks_width_huge_integer": (
        mutated(set_path("siwnet.wheel_tracks.track_width_m", 10**400)),
        "beyond the float range",
    ),
    "tracks_width_negative": (mutated(set_path("siwnet.wheel_tracks.track_width_m", -1.55)), "track_width_m: -1.55"),
    "tracks_strips_overlap": (mutated(set_path("siwnet.wheel_tracks.strip_width_m", 1.6)), "do not overlap"),
    "tracks_strip_too_thin": (mutated(set_path("siwnet.wheel_tracks.strip_width_m", 0.01)), "strip_width_m: 0.01"),
    "tracks_outside_roi": (mutated(set_path("siwnet.wheel_tracks.track_width_m", 3.8)), "beyond the ROI"),
    "tracks_roi_width_with_ground": (mutated(set_path("siwnet.wheel_tracks.roi_width_m", 4.0)), "remove roi_width_m"),
    "distortion_pushes_roi_out": (
        mutated(lambda d: d.update(distortion_coefficients={"rows": 1, "cols": 5, "data": [5.0, 0, 0, 0, 0]})),
        "through the lens distortion",
    ),
}


def check(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "siwnet", "calibrate", "check", str(path)], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize("name", sorted(CORPUS))
@pytest.mark.slow
def test_bad_file_is_refused_with_one_line(name, tmp_path):
    content, expected = CORPUS[name]
    path = tmp_path / f"{name}.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    result = check(path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert str(path) in lines[0]
    assert expected in lines[0]


def test_missing_file_and_folder_are_refused(tmp_path):
    for path in (tmp_path / "absent.yaml", tmp_path):
        result = check(path)
        assert result.returncode == 2
        assert len(result.stderr.splitlines()) == 1 and "not found or not a regular file" in result.stderr
        assert "Traceback" not in result.stderr


def test_the_valid_base_file_passes(tmp_path):
    # The corpus is made by changing one thing in this file, so it must itself be valid.
    path = tmp_path / "valid.yaml"
    path.write_text(mutated(lambda d: None))
    result = check(path)
    assert result.returncode == 0, result.stderr
    assert "valid calibration" in result.stdout
