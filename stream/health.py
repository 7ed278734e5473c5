"""Record statuses and when a result is `late` or the stream `stale`.

ok     an estimate of a frame no older than --max-frame-age when it was finished
late   an estimate whose frame was older than that: the numbers are right for that
       frame's time but may no longer describe the road under the wheels
error  the frame could not be decoded, warped or estimated; no numbers
stale  no frame for --stale-after seconds (repeated every --stale-after seconds while it
       lasts, as the source is reconnected); no numbers
"""

from __future__ import annotations

from dataclasses import dataclass

OK, LATE, ERROR, STALE = "ok", "late", "error", "stale"
STATUSES = (OK, LATE, ERROR, STALE)
WITH_NUMBERS = (OK, LATE)


@dataclass(frozen=True)
class HealthPolicy:
    max_frame_age_s: float = 0.5
    stale_after_s: float = 1.0

    def status(self, frame_age_s: float) -> str:
        return LATE if frame_age_s > self.max_frame_age_s else OK


class StaleClock:
    """When the next `stale` record is due: stale_after_s after the last frame arrived, then every
    stale_after_s for as long as none arrives. (The loop writes one only while no frame waits
    for the model: a busy model is not a silent camera.)"""

    def __init__(self, stale_after_s: float, start_mono: float):
        self.stale_after_s = stale_after_s
        self._last_frame = start_mono  # before the first frame, the wait counts from the start
        self._last_stale: float | None = None

    def frame_arrived(self, arrival_mono: float | None) -> None:
        if arrival_mono is not None and arrival_mono > self._last_frame:
            self._last_frame = arrival_mono
            self._last_stale = None

    def due_at(self) -> float:
        reference = self._last_frame if self._last_stale is None else self._last_stale
        return reference + self.stale_after_s

    def due(self, now_mono: float) -> bool:
        return now_mono >= self.due_at()

    def stale_emitted(self, now_mono: float) -> None:
        self._last_stale = now_mono

    def silence_s(self, now_mono: float) -> float:
        """Seconds since the last frame arrived (or since the start)."""
        return now_mono - self._last_frame
