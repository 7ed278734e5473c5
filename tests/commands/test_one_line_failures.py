"""Closed standard streams, interrupts while the program starts, unwritable predictions:
one line on stderr, the right exit code, and every row that can be written is written.

The console scripts run as installed (`siwnet-infer`, `siwnet` next to this interpreter),
in child processes whose file descriptors are closed before they start.
"""

from __future__ import annotations

import csv
import io
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from siwnet.commands import evaluate
from siwnet.models import DEFAULT_MODEL

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def frames(tmp_path_factory, write_frames):
    return write_frames(tmp_path_factory.mktemp("frames"), 3, seed=40, noise=8)[0].parent


def infer_command(frames, camera, *extra) -> list[str]:
    return [str(BIN / "siwnet-infer"), str(frames), "--model", str(DEFAULT_MODEL), "--calib", str(camera), *extra]


def closing(*fds):
    return lambda: [os.close(fd) for fd in fds]


def rows(text: str) -> list[dict]:
    return list(csv.DictReader(io.StringIO(text)))


@pytest.mark.slow
def test_closed_stdout_refuses_results_for_stdout_and_writes_a_result_file(frames, small_camera_path, tmp_path):
    """`siwnet-infer DIR >&-` crashed with AttributeError; with -o the rows go to the file."""
    refused = subprocess.run(
        infer_command(frames, small_camera_path), preexec_fn=closing(1), stderr=subprocess.PIPE, text=True, timeout=120
    )
    assert refused.returncode == 2
    assert refused.stderr == (
        "siwnet-infer: stdout is closed, so the results have nowhere to go: give a result file with -o FILE\n"
    )
    output = tmp_path / "results.csv"
    written = subprocess.run(
        infer_command(frames, small_camera_path, "-o", str(output)),
        preexec_fn=closing(1),
        stderr=subprocess.PIPE,
        text=True,
        timeout=120,
    )
    assert written.returncode == 0, written.stderr
    assert written.stderr.count("\n") == 1 and "3 ok, 0 failed" in written.stderr
    assert [row["status"] for row in rows(output.read_text())] == ["ok"] * 3


def test_closed_stderr_leaves_the_results_on_stdout_intact(frames, small_camera_path):
    """`siwnet-infer DIR 2>&-` gave no rows at all (the progress check crashed on sys.stderr None)."""
    result = subprocess.run(
        infer_command(frames, small_camera_path), preexec_fn=closing(2), stdout=subprocess.PIPE, text=True, timeout=120
    )
    assert result.returncode == 0
    assert result.stdout.splitlines()[0].startswith("image,status")
    assert [row["status"] for row in rows(result.stdout)] == ["ok"] * 3  # no summary line among the rows


def run_into_a_closed_pipe(argv: list[str]) -> subprocess.CompletedProcess:
    """argv with stdout a pipe whose reader went away before the first write (as after `| head`):
    every write to it fails."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run(argv, stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)


@pytest.mark.slow
def test_a_closed_pipe_stops_the_run_in_one_line_and_a_result_file_is_still_written(
    frames, small_camera_path, tmp_path
):
    to_pipe = run_into_a_closed_pipe(infer_command(frames, small_camera_path))
    output = tmp_path / "results.csv"
    to_file = run_into_a_closed_pipe(infer_command(frames, small_camera_path, "-o", str(output)))
    assert to_pipe.returncode == 128 + signal.SIGPIPE
    assert to_pipe.stderr.count("\n") == 1 and "stdout was closed by its reader" in to_pipe.stderr
    assert to_file.returncode == 0 and "Traceback" not in to_file.stderr
    assert [row["status"] for row in rows(output.read_text())] == ["ok"] * 3


# The child interrupts itself at a chosen moment of its start, as a Ctrl-C there would.
INTERRUPTED_START = textwrap.dedent("""
    import signal, sys
    when, argv = sys.argv[1], sys.argv[2:]

    class InterruptOnImport:
        def find_spec(self, name, path=None, target=None):
            if name == when:
                signal.raise_signal(signal.SIGINT)
            return None

    if when == "model":
        import siwnet.runtime.estimator as estimator
        opening = estimator.open_session
        def interrupted_open(*args, **kwargs):
            signal.raise_signal(signal.SIGINT)
            return opening(*args, **kwargs)
        estimator.open_session = interrupted_open
    else:
        sys.meta_path.insert(0, InterruptOnImport())
    from siwnet.commands.main import infer, main
    sys.exit(infer(argv[1:]) if argv[0] == "siwnet-infer" else main(argv[1:]))
""")


@pytest.mark.parametrize("when", ["onnxruntime", "cv2", "model"])
def test_an_interrupt_while_siwnet_infer_starts_is_one_line(when, frames, small_camera_path, tmp_path):
    """A SIGINT in the first moments (libraries loading, the model opening) printed a traceback."""
    output = tmp_path / "results.csv"
    argv = infer_command(frames, small_camera_path, "-o", str(output))[1:]
    result = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_START, when, "siwnet-infer", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 128 + signal.SIGINT
    assert result.stderr == "siwnet-infer: interrupted\n"
    assert not output.exists()


def test_an_interrupt_while_a_siwnet_command_loads_is_one_line(small_camera_path):
    result = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_START, "cv2", "siwnet", "calibrate", "check", str(small_camera_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 128 + signal.SIGINT
    assert result.stderr == "siwnet: interrupted\n" and result.stdout == ""


def test_a_siwnet_command_whose_reader_went_away_is_one_line(small_camera_path):
    """`siwnet calibrate check ... | head -0` printed a BrokenPipeError traceback."""
    result = run_into_a_closed_pipe([str(BIN / "siwnet"), "calibrate", "check", str(small_camera_path)])
    assert result.returncode == 128 + signal.SIGPIPE
    assert result.stderr == "siwnet: stdout was closed by its reader, so what followed was not printed\n"


def test_eval_predictions_into_a_missing_folder_or_onto_a_folder(frames, tmp_path, capsys):
    """The predictions were written after the evaluation, into a folder that did not exist: a traceback."""
    names = sorted(path.name for path in frames.iterdir())
    labels = tmp_path / "labels.csv"
    labels.write_text("".join(f"{frames / name},0.5\n" for name in names))
    missing = tmp_path / "absent" / "predictions.csv"
    assert evaluate.main(["--model", str(DEFAULT_MODEL), "--data", str(labels), "--predictions", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err == f"siwnet eval: cannot write {missing}: folder {missing.parent} does not exist\n"
    folder = tmp_path / "taken.csv"
    folder.mkdir()
    assert evaluate.main(["--model", str(DEFAULT_MODEL), "--data", str(labels), "--predictions", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err == f"siwnet eval: cannot write {folder}: Is a directory\n"
