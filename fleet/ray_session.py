"""Ray for one command: started in-process or joined, with everything Ray prints kept in a log file.

Ray writes to the driver's stderr from Python loggers, from its C++ core (straight to file
descriptor 2) and, unless told otherwise, from every worker. Worker output is switched off
(`log_to_driver=False`) and file descriptors 1 and 2 of the driver point at the log file
while Ray runs, so nothing of Ray's lands between the command's own one-line messages,
which go to the original stderr through the stream this context gives.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from siwnet.fleet.inputs import FleetError


@contextlib.contextmanager
def ray_output_to(log_path: Path) -> Iterator[TextIO]:
    """Within the block, fds 1 and 2 write to log_path (appended); yields a stream to the real stderr."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved_out, saved_err = os.dup(1), os.dup(2)
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    messages = os.fdopen(os.dup(saved_err), "w", buffering=1, encoding="utf-8", errors="replace")
    streams = sys.stdout, sys.stderr
    try:
        os.dup2(log, 1)
        os.dup2(log, 2)
        # Ray's Python handlers write to whatever sys.stderr is when they emit: point it at the log too.
        # Open past this block (noqa): the finally below restores the streams and closes it.
        sys.stdout = sys.stderr = open(log_path, "a", buffering=1, encoding="utf-8", errors="replace")  # noqa: SIM115
        yield messages
    finally:
        if sys.stderr is not streams[1]:
            sys.stderr.close()
        sys.stdout, sys.stderr = streams
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved_out, 1)
        os.dup2(saved_err, 2)
        for descriptor in (saved_out, saved_err, log):
            os.close(descriptor)
        messages.close()


@contextlib.contextmanager
def ray_session(address: str | None, local_cpus: int) -> Iterator[dict]:
    """Join the cluster at `address`, or start a local Ray with `local_cpus` CPUs when it is None.

    A Ray already initialised in this process (a notebook, a test) is used as it is and left
    running. Yields the cluster's resources (CPU count under "CPU").
    """
    import ray

    started = not ray.is_initialized()
    if started:
        options = dict(log_to_driver=False, include_dashboard=False)
        try:
            if address is None:
                # "local": never attach to a cluster this machine happens to run (ray.init()'s default).
                ray.init(address="local", num_cpus=local_cpus, **options)
            else:
                ray.init(address=address, **options)
        except Exception as error:  # Ray's connection and start-up errors have many types
            where = f"join the Ray cluster at {address}" if address else "start a local Ray"
            reason = str(error).strip().splitlines()[0][:200] if str(error).strip() else type(error).__name__
            hint = " (is a Ray head node running there, with the same Ray version?)" if address else ""
            raise FleetError(f"cannot {where}: {reason}{hint}") from None
    try:
        yield ray.cluster_resources()
    finally:
        if started:
            ray.shutdown()
