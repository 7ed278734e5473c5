"""What `siwnet fleet` reads and refuses before Ray starts: inputs, manifests, URIs, model and calibration."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("pyarrow")

from siwnet.fleet.inputs import FleetError, expand_inputs, read_input
from siwnet.fleet.job import rows_per_call
from siwnet.runtime.frames import FrameError, read_frame_bytes


@pytest.fixture
def folder(tmp_path, write_frames):
    write_frames(tmp_path / "frames", 2)
    write_frames(tmp_path / "frames" / "deeper", 1, name="inner")
    (tmp_path / "frames" / "empty.jpg").write_bytes(b"")
    (tmp_path / "frames" / "dir.jpg").mkdir()
    (tmp_path / "frames" / "readme.txt").write_text("not a frame")
    return tmp_path / "frames"


def test_folders_globs_and_uris_list_the_same_files(folder):
    local = expand_inputs([str(folder)])
    assert [name.rsplit("/", 1)[1] for name, _ in local] == ["dir.jpg", "empty.jpg", "frame_0000.jpg", "frame_0001.jpg"]
    assert expand_inputs([str(folder / "frame_*.jpg")]) == local[2:]
    uri = expand_inputs([f"file://{folder}/"])
    assert [name for name, _ in uri] == [f"file://{name}" for name, _ in local]
    deep = expand_inputs([f"file://{folder}"], recursive=True)
    assert f"file://{folder}/deeper/inner.jpg" in dict(deep)
    assert f"{folder}/deeper/inner.jpg" in dict(expand_inputs([str(folder)], recursive=True))


def test_uri_reads_fail_with_siwnet_infers_reasons(folder):
    for name in ("empty.jpg", "dir.jpg", "gone.jpg"):
        with pytest.raises(FrameError) as local:
            read_frame_bytes(folder / name)
        with pytest.raises(FrameError) as remote:
            read_input(f"file://{folder}/{name}")
        assert str(remote.value) == str(local.value), name
    assert read_input(f"file://{folder}/frame_0000.jpg") == (folder / "frame_0000.jpg").read_bytes()
    with pytest.raises(FrameError, match="more than"):
        read_input(f"file://{folder}/frame_0000.jpg", max_bytes=100)


def test_manifest_paths_are_relative_to_it_and_missing_ones_kept(folder, tmp_path):
    manifest = tmp_path / "list.csv"
    manifest.write_text(f"path\nframes/frame_0001.jpg\n{folder}/frame_0000.jpg\nframes/gone.jpg\n\n")
    names = [name for name, _ in expand_inputs([str(manifest)])]
    assert names == sorted([f"{folder}/frame_0001.jpg", f"{folder}/frame_0000.jpg", f"{folder}/gone.jpg"])
    bare = tmp_path / "bare.csv"
    bare.write_text("frames/frame_0001.jpg,0.4\n")
    assert [name for name, _ in expand_inputs([str(bare)])] == [f"{folder}/frame_0001.jpg"]
    (tmp_path / "none.csv").write_text("image\n")
    with pytest.raises(FleetError, match="lists no paths"):
        expand_inputs([str(tmp_path / "none.csv")])


def test_arguments_that_name_nothing_are_refused(folder):
    for argument, reason in (
        (str(folder / "nope"), "no such file"),
        (str(folder / "*.jpeg"), "no file matches"),
        (f"file://{folder}/nope", "no such file"),
        ("bogus://x/y", "cannot open"),
    ):
        with pytest.raises(FleetError, match=reason):
            expand_inputs([argument])


def test_rows_per_call_spreads_small_jobs_and_keeps_whole_batches():
    assert rows_per_call(8, 2, 1) == 1
    assert rows_per_call(10_000, 2, 1) == 16
    assert rows_per_call(10_000, 2, 5) == 15
    assert rows_per_call(3, 4, 4) == 4


def run_fleet_command(*args):
    """The command in a fresh interpreter; also says whether Ray was imported."""
    code = (
        "import sys; from siwnet.commands.fleet import main; rc = main(sys.argv[1:]); "
        "print('ray' in sys.modules); sys.exit(rc)"
    )
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case", ["model", "calibration", "input", "format"])
@pytest.mark.slow
def test_refusals_exit_2_before_any_ray_work(case, folder, tmp_path, small_camera_path):
    args = {
        "model": [str(folder), "--model", str(tmp_path / "none.onnx")],
        "calibration": [str(folder), "--calib", str(tmp_path / "none.yaml")],
        "input": [str(tmp_path / "missing")],
        "format": [str(folder), "--calib", str(small_camera_path)],
    }[case]
    out = tmp_path / ("out.txt" if case == "format" else "out.parquet")
    result = run_fleet_command(*args, "-o", str(out))
    assert result.returncode == 2
    assert result.stdout.strip() == "False"  # Ray never imported
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("siwnet fleet: "), lines
    assert {"model": "none.onnx", "calibration": "none.yaml", "input": "no such file", "format": "unknown format"}[
        case
    ] in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("victim", ["manifest", "frame", "model", "calibration"])
@pytest.mark.slow
def test_an_output_that_is_one_of_the_inputs_is_refused_before_ray(
    victim, folder, tmp_path, small_camera_path, repo_root
):
    import shutil

    from siwnet.models import DEFAULT_MODEL

    manifest = tmp_path / "list.csv"
    manifest.write_text("image\nframes/frame_0000.jpg\n")
    model, calib, frame = tmp_path / "model.onnx", tmp_path / "camera.yaml", tmp_path / "frame.jpg"
    shutil.copy(DEFAULT_MODEL, model)
    shutil.copy(small_camera_path, calib)
    shutil.copy(folder / "frame_0001.jpg", frame)
    target = {"manifest": manifest, "frame": frame, "model": model, "calibration": calib}[victim]
    before = target.read_bytes()
    args = [
        str(manifest),
        str(frame),
        "--model",
        str(model),
        "--calib",
        str(calib),
        "-o",
        str(target),
        "--format",
        "csv",
    ]
    result = run_fleet_command(*args)
    assert result.returncode == 2, result.stderr
    assert result.stdout.strip() == "False"  # Ray never imported
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "is one of the inputs" in lines[0], lines
    assert target.read_bytes() == before


def test_a_manifest_field_too_long_for_csv_is_one_line(tmp_path):
    manifest = tmp_path / "list.csv"
    manifest.write_text("image\n" + "a" * 140_000 + ".jpg\n")
    result = run_fleet_command(str(manifest), "-o", str(tmp_path / "out.parquet"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "line 2: not a CSV list of paths (field larger than field limit" in lines[0], lines


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_a_bad_frame_timeout_is_refused(folder, tmp_path, value):
    result = run_fleet_command(str(folder), "-o", str(tmp_path / "out.parquet"), "--frame-timeout", value)
    assert result.returncode == 2 and "--frame-timeout must be a number of seconds >= 0" in result.stderr
