"""The siwnet-infer run: inputs through the folder pipeline into a result file, resumably.

One row per input, written and flushed as it is produced, in input order. A stop signal
or a failing output ends the run between two rows, so every row written is complete and
`resume=True` continues where it ended.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from siwnet.runtime import results
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frame_timeout import FrameTimeout, ModelRunStuck
from siwnet.runtime.latency import LatencyHistogram
from siwnet.runtime.pipeline import FrameResult, run_pipeline
from siwnet.runtime.progress import ProgressBar
from siwnet.runtime.render import render_frame, write_render
from siwnet.runtime.results import ResultRow, ResultWriter
from siwnet.runtime.stop_signals import StopRequested, stop_on_signals


class OutputWriteError(OSError):
    """The result file cannot be created or written; str() says which and why."""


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
            text += f", {self.skipped} already done (--resume)"
        text += f"; {self.done / max(elapsed, 1e-9):.1f} frames/s"
        if self.ok:
            text += f", median latency {self.latency.median() * 1000:.1f} ms per frame"
        return text


def open_output(output: Path | None, fmt: str, resume: bool) -> tuple[ResultWriter, set[str]]:
    """The writer, and the names that already have an ok row when resuming."""
    try:
        done: set[str] = set()
        if output is not None:
            output.parent.mkdir(parents=True, exist_ok=True)
            if resume:
                done = results.keep_ok_rows(output, fmt)
        return ResultWriter(output, fmt, append=resume), done
    except BrokenPipeError:
        raise
    except OSError as error:
        raise OutputWriteError(f"cannot write the output {output or 'stdout'}: {error.strerror or error}") from None


def run_folder(estimator: FrictionEstimator, inputs: list[tuple[str, Path]], output: Path | None, fmt: str,
               resume: bool = False, render_dir: Path | None = None, batch_size: int = 1, workers: int = 2,
               progress: bool = False, warn: Callable[[str], None] | None = None,
               frame_timeout: float | None = None) -> RunSummary:
    """Estimate every input and write its row; OutputWriteError when the output cannot be opened.

    frame_timeout: seconds per frame a model run may take (None: no limit); a run over it
    gives its frames error rows, and one that cannot be stopped ends the run (model_stuck).

    warn gets one-line notes that are not rows (a render that could not be written); by
    default they go to stderr, never to stdout, which may be the result file.
    """
    warn = warn or (lambda line: print(line, file=sys.stderr))
    writer, done = open_output(output, fmt, resume)
    todo = [item for item in inputs if item[0] not in done]
    summary = RunSummary(len(todo), skipped=len(done))
    bar = ProgressBar(len(todo)) if progress else None
    watchdog = FrameTimeout(frame_timeout) if frame_timeout else None
    try:
        with stop_on_signals(), writer:
            for result in run_pipeline(estimator, todo, batch_size, workers, keep_frames=render_dir is not None,
                                       frame_timeout=watchdog):
                _write(writer, result, estimator, render_dir, warn)
                summary.add(result)
                if bar:
                    bar.update(summary.done, summary.failed)
    except StopRequested as stop:
        summary.stopped_by = stop.signum
    except ModelRunStuck as error:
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
    if summary.stopped_by is None and summary.write_error is None and summary.model_stuck is None and resume and done and output is not None:
        results.sort_rows(output, fmt, [name for name, _ in inputs])
    return summary


def _write(writer: ResultWriter, result: FrameResult, estimator: FrictionEstimator, render_dir: Path | None,
           warn: Callable[[str], None]) -> None:
    if not result.ok:
        writer.write(ResultRow.failed(result.name, result.error))
        return
    writer.write(ResultRow.ok(result.name, result.estimate))
    if render_dir is not None:
        picture = render_frame(result.frame, result.bev, result.estimate, estimator.calibration,
                               estimator.contract.interval_level)
        try:
            write_render(render_dir, result.name, picture)
        except OSError as error:
            warn(f"could not write the render of {result.name}: {error}")
