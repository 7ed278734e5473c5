"""The one output file of `siwnet export`, `siwnet import-reference` and `siwnet bake`: checked
before the work starts (an export takes minutes), never one of the inputs, and a failed write
told in one line."""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

from siwnet.regular_files import NotARegularFileError, OutputError, existing_regular_file


def check_output_path(path: str | os.PathLike) -> None:
    """Refuse an output that exists but is not a regular file (a folder, device or FIFO), or whose
    folder is a file, is read-only or not writable.

    The writers create missing folders, so the first existing folder above the output is the
    one that must be writable. The write itself may still fail (a full disk): see write_failure.
    """
    path = Path(path)
    try:
        existing_regular_file(path)  # only a regular file is ever replaced
    except NotARegularFileError as error:
        raise OutputError(f"cannot write {error}") from None
    existing = path.parent
    while not os.path.lexists(existing) and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"cannot write {path}: {existing} is a file, not a folder")
    if os.statvfs(existing).f_flag & os.ST_RDONLY:
        raise OutputError(f"cannot write {path}: {existing} is on a read-only file system")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: no permission to write in {existing}")


def check_not_an_input(path: str | os.PathLike, inputs: dict[str, str | os.PathLike]) -> None:
    """Refuse an output that is one of the inputs ({role: path}), by device and inode, so that
    another name for the same file (a link, `./M`) is caught too: the write would replace the input."""
    try:
        output = os.stat(path)
    except OSError:
        return  # not there yet: it cannot be an input
    if not stat.S_ISREG(output.st_mode):
        return
    for role, name in inputs.items():
        try:
            status = os.stat(name)
        except OSError:
            continue  # an input that cannot be read is told when it is read
        if (status.st_dev, status.st_ino) == (output.st_dev, output.st_ino):
            raise OutputError(
                f"cannot write {path}: it is the {role} ({name}), which the write would replace; "
                "give another output file"
            )


def write_failure(path: str | os.PathLike, error: Exception, needed_bytes: int = 0) -> str:
    """One line for an error raised while writing path (an OSError, or the RuntimeError that
    torch.save raises for a failed write)."""
    if isinstance(error, OSError):
        reason = error.strerror or str(error)
        culprit = Path(error.filename) if error.filename else None
        if culprit is not None and culprit != Path(path) and culprit.parent != Path(path).parent:
            return f"{culprit}: {reason}"  # another file than the output (e.g. an input)
    else:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        reason = f"the write failed ({first[:160]})"
        if needed_bytes and _free_bytes(Path(path)) < needed_bytes:
            reason = f"No space left on device ({reason})"
    return f"cannot write {path}: {reason}"


def _free_bytes(path: Path) -> int:
    folder = path.parent
    while not folder.is_dir() and folder != folder.parent:
        folder = folder.parent
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return 0
