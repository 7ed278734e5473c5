"""The siwnet-infer run: inputs through the folder pipeline into a result file, resumably.

One row per input, written and flushed as it is produced, in input order. A stop signal
or a failing output ends the run between two rows, so every row written is complete and
`resume=True` continues where it ended.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from siwnet.batch.frame_timeout import FrameTimeout, StuckModelError
from siwnet.batch.frame_times import DriveResume
from siwnet.batch.pipeline import FrameResult, run_pipeline
from siwnet.batch.progress import ProgressBar
from siwnet.batch.render import render_file_names, render_frame, write_render
from siwnet.batch.result_writer import ResultWriter
from siwnet.batch.results import ResultRow, read_rows
from siwnet.batch.resume_check import check_resumable
from siwnet.regular_files import NotARegularFileError, OutputError
from siwnet.runtime import frames
from siwnet.runtime.estimate import Estimate
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.latency import LatencyHistogram
from siwnet.stop_signals import StopSignalError, stop_on_signals
from siwnet.text_escape import escape_text


class FrameSource(Protocol):
    """Inputs that are not files: feed(todo) gives the (name, source) pairs to run, read as they are
    taken; read(source) the frame's bytes or BGR array (FrameError with the reason)."""

    def feed(self, todo: list[tuple[str, Any]]) -> Iterable[tuple[str, Any]]: ...

    def read(self, source: Any) -> bytes | np.ndarray: ...


@dataclass
class RunSummary:
    """Counts, throughput and latency of a run, and how it ended."""

    total: int  # inputs this run was to process (after --resume's skips)
    skipped: int = 0  # inputs with an ok row from an earlier run
    ok: int = 0
    failed: int = 0
    stopped_by: int | None = None  # the signal that ended the run early
    write_error: str | None = None  # why the output could not be written to the end
    model_stuck: str | None = None  # a model run could not be stopped: the run ended there
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)
    start: float = field(default_factory=time.perf_counter)

    @property
    def done(self) -> int:
        return self.ok + self.failed

    def add(self, result: FrameResult) -> None:
        if result.ok:
            self.ok += 1
            self.latency.add(result.prepare_seconds + result.infer_seconds)
        else:
            self.failed += 1

    def describe(self) -> str:
        elapsed = time.perf_counter() - self.start
        text = f"{self.ok} ok, {self.failed} failed"
        if self.skipped:
            text += f", {self.skipped} already done (resumed)"
        text += f"; {self.done / max(elapsed, 1e-9):.1f} frames/s"
        if self.ok:
            text += f", median latency {self.latency.median() * 1000:.1f} ms per frame"
        return text


def open_output(
    output: Path | None,
    fmt: str,
    resume: bool,
    inputs: Sequence[tuple[str, Path]] = (),
    keep: Callable[[set[str]], set[str]] | None = None,
    self_test_skipped: bool = False,
    tracks: bool = False,
) -> ResultWriter:
    """The locked writer (its `done`: the names that already have an ok row when resuming).

    OutputError, with one line that says why, when the output cannot or must not be
    written: another run holds it, it is one of the inputs, or --resume finds a file that
    is not a results file of the format or not a regular file. The file is then untouched.
    """
    try:
        if output is not None:
            output.parent.mkdir(parents=True, exist_ok=True)
        return ResultWriter(
            output,
            fmt,
            resume=resume,
            inputs=[path for _, path in inputs],
            keep=keep,
            self_test_skipped=self_test_skipped,
            tracks=tracks,
        )
    except (OutputError, BrokenPipeError):
        raise
    except NotARegularFileError as error:
        raise OutputError(f"cannot {'resume' if resume else 'write'} the output {error}") from None
    except OSError as error:
        raise OutputError(f"cannot write the output {output or 'stdout'}: {error.strerror or error}") from None


def run_folder(
    estimator: FrictionEstimator,
    inputs: list[tuple[str, Path]],
    output: Path | None,
    fmt: str,
    resume: bool = False,
    render_dir: Path | None = None,
    batch_size: int = 1,
    workers: int = 2,
    progress: bool = False,
    warn: Callable[[str], None] | None = None,
    smooth: Callable[[str, Estimate], Estimate] | None = None,
    frame_timeout: float | None = None,
    drive: DriveResume | None = None,
    source: FrameSource | None = None,
    writer: ResultWriter | None = None,
) -> RunSummary:
    """Estimate every input and write its row; OutputError when the output cannot be opened.

    smooth(name, estimate) -> the estimate to write, called in input order (fusion along a drive).
    frame_timeout: seconds per frame a model run may take (None: no limit); a run over it
    gives its frames error rows, and one that cannot be stopped ends the run (model_stuck).
    drive: the time order of a fused run; resume then keeps only the rows before the point
    where its fusion can restart, and computes the others again. Before resume keeps any row,
    a few are computed again (batch/resume_check.py): rows fused or not, or by another model,
    are refused (ResumeMismatchError) instead of being continued with the other kind.

    source: where the inputs' frames come from when they are not files (a bag's messages).
    writer: a writer opened already (an MCAP file) instead of one for `output`.

    warn gets one-line notes that are not rows (a render that could not be written); by
    default they go to stderr, never to stdout, which may be the result file.
    """
    warn = warn or (lambda line: print(line, file=sys.stderr))
    if writer is None:
        if resume and output is not None:
            _check_resumable(estimator, output, fmt, inputs, drive)
        writer = open_output(
            output,
            fmt,
            resume,
            inputs,
            None if drive is None else drive.keep,
            self_test_skipped=not getattr(estimator, "self_tested", True),
            tracks=estimator.tracks is not None,
        )
    done = writer.done
    todo = [item for item in inputs if item[0] not in done]
    summary = RunSummary(len(todo), skipped=len(done))
    bar = ProgressBar(len(todo)) if progress else None
    renders = _Renders(render_dir, inputs) if render_dir is not None else None
    pictures = getattr(writer, "pictures", False)  # an MCAP output with the annotated frames
    watchdog = FrameTimeout(frame_timeout) if frame_timeout else None
    try:
        with stop_on_signals(), writer:
            feed, read = (todo, frames.read_frame_bytes) if source is None else (source.feed(todo), source.read)
            for result in run_pipeline(
                estimator,
                feed,
                batch_size,
                workers,
                keep_frames=render_dir is not None or pictures,
                frame_timeout=watchdog,
                read=read,
            ):
                if smooth is not None and result.estimate is not None:
                    result.estimate = smooth(result.name, result.estimate)
                _write(writer, result, estimator, renders, warn)
                summary.add(result)
                if bar:
                    bar.update(summary.done, summary.failed)
            if done:
                writer.sort_rows([name for name, _ in inputs])
    except StopSignalError as stop:
        summary.stopped_by = stop.signum
    except StuckModelError as error:
        summary.model_stuck = str(error)
    except BrokenPipeError:
        raise
    except OSError as error:
        summary.write_error = f"cannot write the output {output or 'stdout'}: {error.strerror or error}"
    finally:
        if bar:
            bar.finish()
        if watchdog is not None:
            watchdog.close()
    return summary


def _check_resumable(
    estimator: FrictionEstimator, output: Path, fmt: str, inputs: list[tuple[str, Path]], drive: DriveResume | None
) -> None:
    try:
        rows = list(
            read_rows(output, fmt, not getattr(estimator, "self_tested", True), tracks=estimator.tracks is not None)
        )
    except (OutputError, OSError):
        return  # missing, or not a results file: opening it for the run says so
    check_resumable(estimator, rows, dict(inputs), str(output), None if drive is None else drive.fused_rows)


class _Renders:
    """Where --render puts each input's picture: a distinct file per input, never an input."""

    def __init__(self, folder: Path, inputs: list[tuple[str, Path]]):
        self.folder = folder
        self.file_names = render_file_names(name for name, _ in inputs)
        self.inputs = frozenset(_file_ids(path for _, path in inputs))


def _file_ids(paths: Iterable[Path]) -> set[tuple[int, int]]:
    ids = set()
    for path in paths:
        try:
            status = os.stat(path)
        except OSError:
            continue
        ids.add((status.st_dev, status.st_ino))
    return ids


def _write(
    writer: ResultWriter,
    result: FrameResult,
    estimator: FrictionEstimator,
    renders: _Renders | None,
    warn: Callable[[str], None],
) -> None:
    if result.estimate is None:
        writer.write(ResultRow.failed(result.name, result.error or "no estimate"))
        return
    writer.write(ResultRow.ok(result.name, result.estimate))
    if renders is None and not getattr(writer, "pictures", False):
        return
    # The frames are kept for rendering (run_pipeline's keep_frames), of a calibrated camera.
    assert result.frame is not None and result.bev is not None and estimator.calibration is not None
    bev = estimator.shown_bev(result.frame, result.bev)
    picture = render_frame(result.frame, bev, result.estimate, estimator.calibration, estimator.contract.interval_level)
    if getattr(writer, "pictures", False):
        writer.write_picture(result.name, picture)  # type: ignore[attr-defined]  # ros McapResultWriter
    if renders is not None:
        try:
            write_render(renders.folder, result.name, picture, renders.file_names[result.name], renders.inputs)
        except OSError as error:
            warn(f"could not write the render of {escape_text(result.name)}: {error}")
