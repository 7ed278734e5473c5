"""siwnet-infer's output file as a careless or hostile user meets it: odd file names, two
writers, a wrong --resume, an output that is an input or a device, and renders that collide."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from siwnet.batch import result_writer, results
from siwnet.batch.render import render_file_names
from siwnet.commands import infer
from siwnet.models import DEFAULT_MODEL
from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import Estimate


@pytest.fixture(scope="module")
def frame(tmp_path_factory, write_frames):
    """F of the reports: one frame of the small camera."""
    return write_frames(tmp_path_factory.mktemp("f"), 1)[0]


@pytest.fixture
def run(small_camera_path, capsys):
    """siwnet-infer with the bundled model on the small camera, in the test's folder; (code, stderr)."""

    def run_infer(*argv: str) -> tuple[int, str]:
        code = infer.main([*argv, "--model", str(DEFAULT_MODEL), "--calib", str(small_camera_path), "--no-progress"])
        return code, capsys.readouterr().err

    return run_infer


def csv_rows(path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as file:
        return list(csv.reader(file))


def test_a_name_with_a_carriage_return_keeps_every_row_through_resume(run, frame, tmp_path, monkeypatch):
    # mkdir r; for n in a b c d; do cp F r/$n.jpg; done; cp F $'r/b\rx.jpg'
    # siwnet-infer r -o r.csv; siwnet-infer r -o r.csv --resume   (left 1 of 5 rows, exit 0)
    monkeypatch.chdir(tmp_path)
    os.mkdir("r")
    for name in ["a", "b", "c", "d", "b\rx"]:
        shutil.copy(frame, f"r/{name}.jpg")
    assert run("r", "-o", "r.csv")[0] == 0
    first = Path("r.csv").read_bytes()
    assert first.count(b"\r") == 0 and first.count(b"\n") == 6  # one line per row, header included
    code, err = run("r", "-o", "r.csv", "--resume")
    assert code == 0 and "5 already done" in err
    rows = csv_rows("r.csv")
    assert [row[0] for row in rows[1:]] == ["r/a.jpg", "r/b\\x0dx.jpg", "r/b.jpg", "r/c.jpg", "r/d.jpg"]  # input order
    assert all(row[1] == "ok" for row in rows[1:])
    assert Path("r.csv").read_bytes() == first  # resume kept every row as it was


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_a_non_utf8_name_is_written_escaped_and_resume_matches_it(run, frame, tmp_path, monkeypatch, fmt):
    # cp F $'b\xff.jpg' crashed the run (UnicodeEncodeError) and left later inputs without a row
    monkeypatch.chdir(tmp_path)
    os.mkdir(b"u")
    for name in [b"a.jpg", b"b\xff.jpg", b"c.jpg"]:
        shutil.copy(frame, b"u/" + name)
    out = f"u.{fmt}"
    assert run("u", "-o", out)[0] == 0
    text = Path(out).read_text(encoding="utf-8")  # strict UTF-8: the whole file decodes
    names = [row["image"] for row in results.read_rows(out, fmt)]
    assert names == ["u/a.jpg", os.fsdecode(b"u/b\xff.jpg"), "u/c.jpg"]  # read back losslessly
    assert "u/b\\xff.jpg" in (
        text if fmt == "csv" else "".join(json.loads(line)["image"] for line in text.splitlines())
    )
    code, err = run("u", "-o", out, "--resume")
    assert code == 0 and "3 already done" in err and Path(out).read_text(encoding="utf-8") == text


def test_csv_cells_never_start_a_formula_and_read_back_unchanged(tmp_path):
    out = tmp_path / "r.csv"
    names = ['=HYPERLINK("http://x")', "+1.jpg", "-2.jpg", "@SUM(A1).jpg", "\t3.jpg", "ok=1.jpg"]
    with result_writer.ResultWriter(out, "csv") as writer:
        for name in names:
            writer.write(results.ResultRow.failed(name, "-- cut short"))
        writer.write(results.ResultRow.ok("=ok.jpg", Estimate(0.5, 0.1, 0.33, 0.66, 0.455)))
    cells = [cell for row in csv_rows(out)[1:] for cell in (row[0], row[7]) if cell]
    assert not [cell for cell in cells if cell[0] in "=+-@\t\r"]
    assert cells[0] == '\\x3dHYPERLINK("http://x")' and cells[1] == "\\x2d- cut short"
    rows = list(results.read_rows(out, "csv"))
    assert [row["image"] for row in rows] == names + ["=ok.jpg"] and rows[0]["error"] == "-- cut short"
    jsonl = tmp_path / "r.jsonl"
    with result_writer.ResultWriter(jsonl, "jsonl") as writer:
        writer.write(results.ResultRow.failed("=a.jpg", "x"))
    assert json.loads(jsonl.read_text())["image"] == "=a.jpg"  # JSONL is not opened as a spreadsheet


def start(folder, out, camera, *extra) -> subprocess.Popen:
    command = [
        sys.executable,
        "-m",
        "siwnet.commands.infer",
        str(folder),
        "--model",
        str(DEFAULT_MODEL),
        "--calib",
        str(camera),
        "-o",
        str(out),
        "--no-progress",
        *extra,
    ]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_a_second_writer_of_the_same_output_is_refused_and_the_first_loses_nothing(
    tmp_path, write_frames, small_camera_path, run
):
    # Two runs on one output left 55 of 68 rows and a garbled line, both exit 0.
    frames = tmp_path / "frames"
    write_frames(frames, 12)
    out = tmp_path / "results.csv"
    first = start(frames, out, small_camera_path)
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and out.read_bytes().count(b"\n") >= 3):
            assert first.poll() is None and time.monotonic() < deadline, "the first run did not start writing"
            time.sleep(0.005)
        first.send_signal(signal.SIGSTOP)  # it holds the file, mid-run, as long as the test needs
        held = out.read_bytes()
        for extra in ([], ["--resume"]):  # the second writer: this test's own process
            code, err = run(str(frames), "-o", str(out), *extra)
            assert code == 2 and "being written by another run" in err and err.count("\n") == 1, err
            assert out.read_bytes() == held  # nothing truncated, appended or rewritten
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    rows = csv_rows(out)
    assert [row[0] for row in rows[1:]] == sorted(str(path) for path in frames.iterdir())
    assert all(row[1] == "ok" for row in rows[1:])


def test_an_open_writer_holds_its_lock_through_the_resume_rewrites(tmp_path):
    out = tmp_path / "r.csv"
    with result_writer.ResultWriter(out, "csv") as writer:
        writer.write(results.ResultRow.ok("b.jpg", Estimate(0.5, 0.1, 0.33, 0.66, 0.455)))
    with result_writer.ResultWriter(out, "csv", resume=True) as writer:
        assert writer.done == {"b.jpg"}
        writer.write(results.ResultRow.failed("a.jpg", "bad"))
        for _ in range(2):
            with pytest.raises(OutputError):
                result_writer.ResultWriter(out, "csv")
            writer.sort_rows(["a.jpg", "b.jpg"])  # a new file, renamed into place, locked before
    assert [row[0] for row in csv_rows(out)[1:]] == ["a.jpg", "b.jpg"]
    result_writer.ResultWriter(out, "csv", resume=True).close()  # free again once closed


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_resume_refuses_a_file_that_is_not_results_of_the_format_and_leaves_it_byte_identical(
    run, frame, tmp_path, fmt
):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(frame, folder / "a.jpg")
    sixty = tmp_path / "old.csv"  # --resume --format jsonl -o old.csv on a 60-row CSV left 3 rows
    with result_writer.ResultWriter(sixty, "csv") as writer:
        for index in range(60):
            writer.write(results.ResultRow.ok(f"{index}.jpg", Estimate(0.5, 0.1, 0.33, 0.66, 0.455)))
    jsonl = tmp_path / "old.jsonl"
    with result_writer.ResultWriter(jsonl, "jsonl") as writer:
        writer.write(results.ResultRow.ok("0.jpg", Estimate(0.5, 0.1, 0.33, 0.66, 0.455)))
    labels = tmp_path / "labels.csv"  # --resume -o labels.csv wiped a labels file
    labels.write_text("image,grip,timestamp,group\nframes/0001.jpg,0.31,2024-01-01T00:00:00,a\n")
    garbled = tmp_path / "garbled.csv"
    garbled.write_bytes(sixty.read_bytes().replace(b"\n30.jpg,ok,", b"\n30.jpg,ok,0.5\n,ok,"))
    one_line = tmp_path / "note.jsonl"
    one_line.write_text("remember the milk")  # no newline: not a row cut by a kill either
    photo = tmp_path / "photo.csv"  # binary, not UTF-8 text
    photo.write_bytes(frame.read_bytes() * 4)
    targets = [sixty if fmt == "jsonl" else jsonl, labels, garbled if fmt == "csv" else one_line, photo]
    for target in targets:
        before = target.read_bytes()
        code, err = run(str(folder), "--resume", "--format", fmt, "-o", str(target))
        assert code == 2 and err.count("\n") == 1 and "is not a siwnet-infer" in err and "left as it was" in err, err
        assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == sorted(
        ["in", "old.csv", "old.jsonl", "labels.csv", "garbled.csv", "note.jsonl", "photo.csv"]
    )  # no temporary left behind


def test_an_output_that_is_one_of_the_inputs_is_refused(run, frame, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ["a.jpg", "b.jpg"]:
        shutil.copy(frame, folder / name)
    os.symlink(folder / "b.jpg", tmp_path / "link.csv")
    before = (folder / "a.jpg").read_bytes()
    for argv in (
        ["-o", str(folder / "a.jpg"), "--format", "csv"],
        ["-o", str(folder / "a.jpg"), "--format", "csv", "--resume"],
        ["-o", str(tmp_path / "link.csv")],
    ):
        code, err = run(str(folder), *argv)
        assert code == 2 and "is one of the inputs" in err and err.count("\n") == 1, err
    assert (folder / "a.jpg").read_bytes() == before == (folder / "b.jpg").read_bytes()
    assert cv2.imread(str(folder / "b.jpg")) is not None


def test_a_fifo_or_device_output_is_never_replaced_and_never_read_by_resume(run, frame, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(frame, folder / "a.jpg")
    fifo = tmp_path / "rows.csv"
    os.mkfifo(fifo)
    code, err = run(str(folder), "-o", str(fifo), "--resume")
    assert code == 2 and "FIFO" in err and "not a regular file" in err and err.count("\n") == 1
    code, err = run(str(folder), "-o", str(fifo))  # no reader: refused, never a hang
    assert code == 2 and "no program reads" in err
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    device = tmp_path / "zero.csv"
    try:
        os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 5))  # like /dev/zero: it never ends
    except OSError:
        pytest.skip("cannot make a device node here")
    code, err = run(str(folder), "-o", str(device), "--resume")
    assert code == 2 and "character device" in err
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_a_fifo_with_a_reader_gets_the_rows_as_a_stream(small_camera_path, frame, tmp_path):
    fifo = tmp_path / "rows.csv"
    os.mkfifo(fifo)
    reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE)
    process = start(frame, fifo, small_camera_path)
    _, err = process.communicate(timeout=120)
    rows = list(csv.reader(reader.communicate(timeout=30)[0].decode().splitlines()))
    assert process.returncode == 0, err
    assert rows[0] == list(results.FIELDS) and rows[1][:2] == [str(frame), "ok"]


@pytest.mark.slow
def test_two_inputs_never_render_to_the_same_picture(run, frame, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ["d/a/b.jpg", "d/a__b.jpg", "d/X.jpg", "d/x.jpg", "d/c:d.jpg", "d/c_d.jpg"]:
        os.makedirs(os.path.dirname(name), exist_ok=True)
        shutil.copy(frame, name)
    code, err = run("d", "-r", "-o", "r.csv", "--render", "renders")
    assert code == 0, err
    pictures = sorted(os.listdir("renders"))
    assert len(pictures) == 6 and len({name.casefold() for name in pictures}) == 6
    assert all(cv2.imread(os.path.join("renders", name)) is not None for name in pictures)


def test_render_file_names_are_readable_unique_and_short_enough():
    long = "a/" * 200 + "b.jpg"
    names = render_file_names(["x/b.jpg", "y.jpg", "../y.jpg", "q\rz.jpg", long])
    assert names["x/b.jpg"] == "x__b.jpg.jpg" and names["q\rz.jpg"] == "q\\x0dz.jpg.jpg"  # unique: as it reads
    assert names["y.jpg"] != names["../y.jpg"] and names["y.jpg"].startswith("y.jpg-")  # both get a hash
    assert len(os.fsencode(names[long])) <= 255 and names[long] != render_file_names([long + "x"])[long + "x"]
