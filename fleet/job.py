"""The fleet job on Ray Data: (name, location) rows -> FrameScorer actors -> result rows, in input order.

Ray Data does the scheduling: the input rows are split into blocks, a fixed pool of
`workers` FrameScorer actors (one CPU each) scores them `rows_per_call` at a time, and
the driver streams the result rows into the output as they arrive. Order is preserved
(`preserve_order`), so the file lists the inputs sorted, as siwnet-infer does. Every
input gets exactly one row: if the job itself fails (a lost node, an actor that cannot
start), the inputs without a row get an error row saying so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from siwnet.batch.results import ResultRow
from siwnet.calibration.calibration import Calibration
from siwnet.fleet.scoring import FrameScorer, rows_from_columns
from siwnet.trust import SignedFile, TrustPolicy, UntrustedFileError

# Rows per actor call: enough to make Ray's per-call cost small next to the frames' work
# (about 10 ms each), few enough that the inputs still spread over all actors.
MAX_ROWS_PER_CALL = 16


@dataclass
class FleetSummary:
    total: int
    ok: int = 0
    failed: int = 0
    start: float = field(default_factory=time.perf_counter)
    first_row: float | None = None
    end: float | None = None

    @property
    def done(self) -> int:
        return self.ok + self.failed

    def add(self, row: ResultRow) -> None:
        if self.first_row is None:
            self.first_row = time.perf_counter()
        if row.status == "ok":
            self.ok += 1
        else:
            self.failed += 1

    def frames_per_second(self) -> float:
        return self.done / max((self.end or time.perf_counter()) - self.start, 1e-9)

    def steady_frames_per_second(self) -> float | None:
        """Rows per second after the first one: the rate once the actors are up."""
        if self.first_row is None or self.done < 2:
            return None
        return (self.done - 1) / max((self.end or time.perf_counter()) - self.first_row, 1e-9)

    def describe(self) -> str:
        text = f"{self.ok} ok, {self.failed} failed; {self.frames_per_second():.1f} frames/s"
        steady = self.steady_frames_per_second()
        if steady is not None:
            text += (
                f", {steady:.1f} frames/s after the first row ({self.first_row - self.start:.1f} s: actors starting)"
            )
        return text


def rows_per_call(inputs: int, workers: int, batch: int) -> int:
    """Rows per actor call: a multiple of the model batch, at most a quarter of each actor's share."""
    share = math.ceil(inputs / max(workers * 4, 1))
    calls = max(1, min(MAX_ROWS_PER_CALL, share) // batch)
    return calls * batch


def run_fleet(
    locations: list[tuple[str, str]],
    model: bytes | SignedFile,
    calibration: Calibration | SignedFile,
    write: Callable[[ResultRow], None],
    workers: int,
    batch: int = 1,
    decode: str = "auto",
    max_pixels: int | None = None,
    frame_timeout: float | None = None,
    self_test: bool = True,
    trust: TrustPolicy | None = None,
) -> FleetSummary:
    """Score every location on the Ray cluster this process is connected to; write() gets each row.

    frame_timeout: seconds per frame a model run may take on an actor (None: no limit).
    trust: the policy each actor checks the model and camera file against (as SignedFiles) before its
    session opens; an actor that refuses them fails the job, whose rows then say why."""
    import ray
    import ray.data

    context = ray.data.DataContext.get_current()
    context.execution_options.preserve_order = True
    context.enable_progress_bars = False
    summary = FleetSummary(len(locations))
    written: set[str] = set()
    per_call = rows_per_call(len(locations), workers, batch)
    blocks = max(1, min(len(locations), max(workers * 4, len(locations) // 1000)))
    dataset = ray.data.from_items(
        [{"image": name, "location": location} for name, location in locations], override_num_blocks=blocks
    )
    scored = dataset.map_batches(
        FrameScorer,
        fn_constructor_kwargs=dict(
            model=model,
            calibration=calibration,
            decode=decode,
            max_pixels=max_pixels,
            batch=batch,
            frame_timeout=frame_timeout,
            self_test=self_test,
            trust=trust,
        ),
        batch_size=per_call,
        batch_format="numpy",
        compute=ray.data.ActorPoolStrategy(size=workers),
        num_cpus=1,
    )
    try:
        for columns in scored.iter_batches(batch_size=None, batch_format="numpy"):
            for row in rows_from_columns(columns):
                write(row)
                written.add(row.name)
                summary.add(row)
    except Exception as error:  # the job failed as a whole: the inputs without a row still get one
        reason = _refusal(str(error)) or (
            str(error).strip().splitlines()[0][:200] if str(error).strip() else type(error).__name__
        )
        for name, _ in locations:
            if name not in written:
                row = ResultRow.failed(name, f"not scored: the Ray job failed ({type(error).__name__}: {reason})")
                write(row)
                written.add(name)
                summary.add(row)
    summary.end = time.perf_counter()
    return summary


def _refusal(text: str) -> str | None:
    """The one line of an actor's trust refusal inside Ray's error text (an actor that dies in its
    constructor reaches the driver as Ray's own exception, with the original traceback as text)."""
    marker = f"{UntrustedFileError.__module__}.{UntrustedFileError.__name__}: "
    start = text.find(marker)
    return None if start < 0 else "refused on the actor: " + text[start + len(marker) :].splitlines()[0][:300]
