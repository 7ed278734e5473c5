"""siwnet-infer on bags: the topic rules, damaged bags, --resume, and the refusal without the [ros] extra."""

from __future__ import annotations

import csv
import subprocess
import sys
import textwrap

import pytest

from siwnet.commands import infer

TOPIC = "/camera/image/compressed"


def rows(path) -> list[dict]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def run(paths, model, calib, out, *extra) -> int:
    return infer.main(
        [*map(str, paths), "--model", str(model), "--calib", str(calib), "-o", str(out), "--no-progress", *extra]
    )


def last_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_the_topic_rules(tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path, capsys):
    frame = textured_frame(50, noise=5)
    start = bag_tools.START_NS
    two = bag_tools.write_bag(
        tmp_path / "two",
        "ros2-mcap",
        [
            bag_tools.compressed(TOPIC, start, frame),
            bag_tools.raw("/camera/image_raw", start + 1, frame),
            bag_tools.compressed(TOPIC, start + 2, frame),
        ],
        extra_topics={"/imu": "sensor_msgs/msg/Imu"},
    )
    out = tmp_path / "r.csv"
    assert run([two], onnx_model_path, small_camera_path, out) == 2
    line = last_line(capsys)
    assert "2 image topics: /camera/image/compressed, /camera/image_raw" in line and "--topic TOPIC" in line
    assert run([two], onnx_model_path, small_camera_path, out, "--topic", "/nope") == 2
    line = last_line(capsys)
    assert "no topic /nope" in line and "/imu (sensor_msgs/msg/Imu)" in line
    assert run([two], onnx_model_path, small_camera_path, out, "--topic", "/imu") == 2
    assert "carries sensor_msgs/msg/Imu, not images" in last_line(capsys)
    assert run([two], onnx_model_path, small_camera_path, out, "--topic", TOPIC) == 0
    assert [row["image"] for row in rows(out)] == [f"{two}:{TOPIC}@{start}", f"{two}:{TOPIC}@{start + 2}"]
    capsys.readouterr()

    log_only = bag_tools.write_bag(tmp_path / "logs", "ros1", [], extra_topics={"/imu": "sensor_msgs/msg/Imu"})
    assert run([log_only], onnx_model_path, small_camera_path, out) == 2
    assert "no image topics in the bag" in last_line(capsys)
    assert run([two, tmp_path / "r.csv"], onnx_model_path, small_camera_path, tmp_path / "x.csv") == 2
    assert "separate runs" in last_line(capsys)
    assert run([tmp_path / "r.csv"], onnx_model_path, small_camera_path, tmp_path / "x.csv", "--topic", TOPIC) == 2
    assert "--topic is for bags" in last_line(capsys)


@pytest.mark.parametrize("kind", ["ros2-mcap", "mcap-file"])
def test_a_cut_short_mcap_bag_gives_its_frames_before_the_cut_and_one_error_row(
    kind, tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    start = bag_tools.START_NS
    # Noisy frames of ~200 kB: the 14 messages fill more than one MCAP chunk.
    bag = bag_tools.write_bag(
        tmp_path / "drive",
        kind,
        [bag_tools.compressed(TOPIC, start + i * 100_000_000, textured_frame(60 + i, noise=40)) for i in range(14)],
    )
    storage = bag if bag.is_file() else next(bag.glob("*.mcap"))
    with open(storage, "r+b") as file:  # the recorder was killed: no index, no footer, a chunk cut in two
        file.truncate(storage.stat().st_size * 3 // 4)
    out = tmp_path / "r.csv"
    assert run([bag], onnx_model_path, small_camera_path, out) == 1
    got = rows(out)
    assert len(got) >= 2
    assert all(row["status"] == "ok" for row in got[:-1])
    assert got[-1]["status"] == "error" and "cut short" in got[-1]["error"]
    assert got[-1]["error"].startswith(f"the bag is damaged after {len(got) - 1} messages")


@pytest.mark.parametrize("kind", ["ros1", "db3-file"])
def test_a_bag_that_cannot_be_opened_is_an_error_row_and_other_bags_still_run(
    kind, tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    start = bag_tools.START_NS
    good = bag_tools.write_bag(tmp_path / "good", kind, [bag_tools.compressed(TOPIC, start, textured_frame(70))])
    bad = bag_tools.write_bag(
        tmp_path / "bad", kind, [bag_tools.compressed(TOPIC, start + i, textured_frame(71 + i)) for i in range(3)]
    )
    with open(bad, "r+b") as file:
        file.truncate(bad.stat().st_size // 2)
    out = tmp_path / "r.csv"
    assert run([bad, good], onnx_model_path, small_camera_path, out) == 1
    got = rows(out)
    assert [(row["image"], row["status"]) for row in got] == [(str(bad), "error"), (f"{good}:{TOPIC}@{start}", "ok")]
    assert got[0]["error"].startswith("cannot read the bag: ")
    if kind == "ros1":
        assert "rosbag reindex" in got[0]["error"]


def test_resume_runs_only_what_a_bag_run_left(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path, capsys
):
    start = bag_tools.START_NS
    bag = bag_tools.write_bag(
        tmp_path / "drive",
        "ros2-sqlite3",
        [bag_tools.compressed(TOPIC, start + i * 50_000_000, textured_frame(80 + i)) for i in range(5)],
    )
    out = tmp_path / "r.csv"
    assert run([bag], onnx_model_path, small_camera_path, out) == 0
    full = out.read_text()
    lines = full.splitlines(keepends=True)
    out.write_text("".join(lines[:3]))  # the header and two rows: as if the run had been stopped there
    capsys.readouterr()
    assert run([bag], onnx_model_path, small_camera_path, out, "--resume") == 0
    assert "3 ok, 0 failed, 2 already done (resumed)" in capsys.readouterr().err
    assert out.read_text() == full


def test_a_bag_without_the_ros_extra_is_refused_in_one_line(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    bag = bag_tools.write_bag(tmp_path / "drive", "ros1", [bag_tools.compressed(TOPIC, 1, textured_frame(90))])
    frame = tmp_path / "f.jpg"
    frame.write_bytes(b"")
    code = textwrap.dedent("""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('rosbags', 'mcap', 'mcap_ros2', 'cyclonedds'):
                    raise ImportError(name)
        sys.meta_path.insert(0, Block())
        import importlib.util
        real = importlib.util.find_spec
        importlib.util.find_spec = lambda name, *a: None if name.split('.')[0] in (
            'rosbags', 'mcap', 'mcap_ros2', 'cyclonedds') else real(name, *a)
        from siwnet.commands import infer
        sys.exit(infer.main(sys.argv[1:]))
    """)
    common = ["--model", str(onnx_model_path), "--calib", str(small_camera_path)]
    for arguments, what in (
        ([str(bag), "-o", str(tmp_path / "r.csv")], "reading a bag"),
        ([str(frame), "-o", str(tmp_path / "r.mcap")], "an MCAP output"),
    ):
        done = subprocess.run(
            [sys.executable, "-c", code, *arguments, *common], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip() == (
            f"siwnet-infer: {what} needs the [ros] extra "
            f"({'rosbags' if what == 'reading a bag' else 'mcap, mcap_ros2'} not installed): "
            "pip install 'siwnet[ros]'"
        )


@pytest.mark.slow
def test_stream_refuses_a_bag_an_mcap_output_and_dds_without_the_ros_extra(
    tmp_path, bag_tools, textured_frame, small_camera_path
):
    bag = bag_tools.write_bag(tmp_path / "drive", "ros1", [bag_tools.compressed(TOPIC, 1, textured_frame(91))])
    folder = tmp_path / "spool"
    folder.mkdir()
    code = textwrap.dedent("""
        import importlib.util, sys
        real = importlib.util.find_spec
        importlib.util.find_spec = lambda name, *a: None if name.split('.')[0] in (
            'rosbags', 'mcap', 'mcap_ros2', 'cyclonedds') else real(name, *a)
        from siwnet.commands import stream
        sys.exit(stream.main(sys.argv[1:]))
    """)
    common = ["--int8", "--calib", str(small_camera_path), "--duration", "1"]
    for arguments, what in (
        ([str(bag)], "reading a bag"),
        ([str(folder), "-o", str(tmp_path / "r.mcap")], "an MCAP output"),
        ([str(folder), "--ros2", "/road/friction"], "--ros2"),
        (["ros2:/camera/image/compressed"], "a ros2: source"),
    ):
        done = subprocess.run(
            [sys.executable, "-c", code, *arguments, *common], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"siwnet-stream: {what} needs the [ros] extra ("), lines
        assert lines[0].endswith("pip install 'siwnet[ros]'")
