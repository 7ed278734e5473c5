"""Core pinning and worker processes for timing runs (`siwnet profile`, benchmarks/compare_engines.py).

Two inference engines in one process spin against each other on a few cores, so each
engine measured gets its own worker process, pinned to the same cores as its parent.
A worker writes one JSON line once it is ready, {"error": "..."} if it cannot start,
then answers each command line on its stdin ("run 30") with one JSON line.

    cores = pin_cores(2)                       # this process and the workers it starts
    worker = WorkerProcess(["-m", "some.worker", config], name="the worker for m.onnx")
    for index, count in alternate(1, runs=200, block=10):
        times = worker.request(f"run {count}")
    worker.close()

Deployment side: standard library only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence


class CoreChoiceError(ValueError):
    """The cores asked for are not a count or a list of cores this process may use."""

    def __init__(self):
        allowed = sorted(os.sched_getaffinity(0))
        super().__init__(
            f"give a count from 1 to {len(allowed)} or a list of these cores: {','.join(map(str, allowed))}"
        )


def parse_cores(text: str) -> int | list[int]:
    """'2' is a count, '2,3' (or '3,') a list of cores."""
    try:
        if "," in text:
            return [int(part) for part in text.split(",") if part.strip()]
        return int(text)
    except ValueError:
        raise CoreChoiceError() from None


def choose_cores(choice: int | Sequence[int]) -> list[int]:
    """The first `choice` cores this process may use, or the listed ones if all are allowed."""
    allowed = sorted(os.sched_getaffinity(0))
    if isinstance(choice, int):
        chosen = allowed[:choice] if 1 <= choice <= len(allowed) else []
    else:
        chosen = list(choice)
    if not chosen or not set(chosen) <= set(allowed):
        raise CoreChoiceError()
    return chosen


def pin_cores(choice: int | Sequence[int]) -> list[int]:
    """Pin this process, and so every process it starts from now on, to the chosen cores."""
    chosen = choose_cores(choice)
    os.sched_setaffinity(0, chosen)
    return chosen


class WorkerError(RuntimeError):
    """A worker process could not start or give an answer; the message is the worker's own."""


class WorkerEndedError(WorkerError):
    """The worker ended without answering."""

    def __init__(self, name: str, exit_code: int | None):
        super().__init__(f"{name} ended unexpectedly (exit code {exit_code})")
        self.exit_code = exit_code


class WorkerProcess:
    """`python ARGV...` answering JSON lines; `ready` is its first reply."""

    def __init__(self, argv: Sequence[str], env: dict | None = None, name: str = "worker"):
        self.name = name
        self.process = subprocess.Popen(
            [sys.executable, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
        )
        self.ready = self._read()
        if "error" in self.ready:
            self.close()
            raise WorkerError(self.ready["error"])

    def request(self, line: str) -> dict:
        """Send one command line, return the worker's reply (WorkerEndedError if it has gone)."""
        if not self.process.stdin.closed:
            try:
                self.process.stdin.write(line + "\n")
                self.process.stdin.flush()
            except OSError:  # a worker that has ended: reading says so, with its exit code
                pass
        return self._read()

    def _read(self) -> dict:
        line = "" if self.process.stdout.closed else self.process.stdout.readline()
        if not line:
            self.close()
            raise WorkerEndedError(self.name, self.process.returncode)
        return json.loads(line)

    def close(self, timeout: float = 30) -> None:
        """End of input tells the worker to stop; one still running after `timeout` seconds is killed."""
        try:
            self.process.stdin.close()
        except OSError:  # unsent input to a worker that has ended
            pass
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.process.stdout.close()


def alternate(workers: int, runs: int, block: int) -> Iterator[tuple[int, int]]:
    """(worker index, count) turns: `runs` per worker, `block` at a time, every worker in each round.

    Short turns make slow drifts of the machine (clock, cache, other load) hit every worker
    alike; the order rotates each round so that no worker always runs right after the same other.
    """
    done = 0
    for round_index in range(-(-runs // block) if workers else 0):
        count = min(block, runs - done)
        for step in range(workers):
            yield (round_index + step) % workers, count
        done += count


def reply(message: dict) -> None:
    """Worker side: one JSON line to the parent."""
    sys.stdout.write(json.dumps(message) + "\n")
    sys.stdout.flush()


def serve(handlers: dict[str, Callable[..., dict]]) -> None:
    """Worker side: answer each command line ('run 30' calls handlers['run']('30')) until end of
    input or a command without a handler."""
    for line in sys.stdin:
        name, *words = line.split() or [""]
        if name not in handlers:
            return
        reply(handlers[name](*words))
