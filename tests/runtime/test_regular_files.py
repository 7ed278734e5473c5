"""Only regular files are replaced; reading an existing output never blocks on a FIFO or reads a device."""

from __future__ import annotations

import os
import stat

import pytest

from siwnet.regular_files import NotARegularFileError, open_regular, replacing


def char_device(path):
    """A /dev/null-like character device at path (needs the right to make device nodes)."""
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("cannot make a device node here (no CAP_MKNOD)")
    return path


@pytest.fixture(params=["fifo", "char device", "directory"])
def special(request, tmp_path):
    path = tmp_path / "target"
    if request.param == "fifo":
        os.mkfifo(path)
    elif request.param == "char device":
        char_device(path)
    else:
        path.mkdir()
    return path, request.param


def test_replacing_refuses_anything_but_a_regular_file_and_leaves_it_as_it_was(special):
    path, kind = special
    before = os.stat(path)
    with pytest.raises(NotARegularFileError) as refused, replacing(path) as file:
        file.write(b"new")
    assert kind.split()[0] in str(refused.value).lower() and "\n" not in str(refused.value)
    after = os.stat(path)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode) and after.st_ino == before.st_ino
    assert os.listdir(path.parent) == ["target"] or kind == "directory"  # no temporary left behind


def test_open_regular_refuses_a_fifo_without_waiting_for_a_writer(special):
    path, _ = special
    with pytest.raises(NotARegularFileError):
        open_regular(path)


def test_replacing_writes_atomically_keeps_the_mode_and_cleans_up_on_failure(tmp_path):
    path = tmp_path / "model.onnx"
    path.write_bytes(b"old")
    os.chmod(path, 0o640)
    with pytest.raises(RuntimeError), replacing(path) as file:
        file.write(b"half")
        raise RuntimeError("export failed")
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["model.onnx"]
    with replacing(path, "w", encoding="utf-8") as file:
        file.write("new ✓")
    assert path.read_text(encoding="utf-8") == "new ✓"
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640 and os.listdir(tmp_path) == ["model.onnx"]


def test_a_target_swapped_for_a_fifo_during_the_write_is_not_replaced(tmp_path):
    path = tmp_path / "results.csv"
    with pytest.raises(NotARegularFileError), replacing(path) as file:
        file.write(b"rows")
        os.mkfifo(path)  # another program put a FIFO there meanwhile
    assert stat.S_ISFIFO(os.stat(path).st_mode) and os.listdir(tmp_path) == ["results.csv"]
