"""siwnet-stream --someip: record-to-subscriber latency on loopback, and the CPU the SOME/IP output costs at --rate 5.

    python benchmarks/someip_cost.py [--latency-seconds 60] [--idle-seconds 30] [--rate 5] [--fifo N]

Two someipy daemons stand for two ECUs on loopback: siwnet's on 127.0.0.1, the consumer's on
127.0.0.2, with SOME/IP-SD between them; the subscriber is tests/stream/someip_subscriber.py in
a process of its own. Latency: `siwnet-stream URL --int8 --rate 10 --someip 127.0.0.1:30501
--someip-notify 127.0.0.1:PORT` on the example frames served at 30 fps; for each record, the
time from the record being made (its capture_mono + age_ms) to its arrival at the SD
subscriber and at the static endpoint (a socket in this process), on the host's monotonic
clock, and to the packet leaving siwnet's endpoint on lo (tshark's time, as root).
CPU: SomeIpOutput alone in this process, sending one record every 1/rate s for --idle-seconds
to the subscribed service, against the same loop without the output: this process's CPU time
(the cost inside siwnet-stream) and siwnet's daemon's (/proc), each as a share of one core.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent
REPO = BENCHMARKS.parent
sys.path.insert(0, str(BENCHMARKS))

from mjpeg_server import MjpegServer  # noqa: E402

SUBSCRIBER = REPO / "tests" / "stream" / "someip_subscriber.py"
SERVICE = "127.0.0.1:30501"
PRIORITY: list[str] = []  # --fifo N: every process of the path under SCHED_FIFO priority N (chrt, root)


def start_daemon(folder: Path, name: str, interface: str) -> tuple[subprocess.Popen, Path]:
    path = folder / f"{name}.sock"
    config = folder / f"{name}.json"
    config.write_text(json.dumps({"socket_path": str(path), "interface": interface, "log_level": "ERROR"}))
    daemon = subprocess.Popen(
        [*PRIORITY, sys.executable, "-m", "someipy.someipyd", "--config", str(config)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    while not path.exists():
        if daemon.poll() is not None:
            raise SystemExit("the someipy daemon did not start")
        time.sleep(0.05)
    return daemon, path


def subscriber(consumer_socket: Path, seconds: float, heard: Path) -> subprocess.Popen:
    """The subscriber process, its lines into a file (a pipe nobody reads until the end would stall it)."""
    with open(heard, "w") as lines:
        return subprocess.Popen(
            [*PRIORITY, sys.executable, str(SUBSCRIBER), str(consumer_socket), "127.0.0.2", "30502", str(seconds)],
            stdout=lines,
        )


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def quantiles(values: list[float]) -> str:
    values = sorted(values)
    p99 = values[min(len(values) - 1, int(0.99 * len(values)))]
    return f"p50 {statistics.median(values):.2f} ms, p99 {p99:.2f} ms, max {values[-1]:.2f} ms (n={len(values)})"


def latency(seconds: float, daemons: list[tuple[subprocess.Popen, Path]]) -> None:
    static = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    static.bind(("127.0.0.1", 0))
    static.settimeout(0.2)
    heard = daemons[1][1].with_name("heard.jsonl")
    consumer = subscriber(daemons[1][1], seconds + 20, heard)
    frames = [p.read_bytes() for p in sorted((REPO / "examples" / "frames").glob("*.jpg"))]
    arrivals: list[tuple[float, bytes]] = []
    with MjpegServer(frames, fps=30) as camera, tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "records.jsonl"
        wire = WireCapture(Path(folder) / "someip.pcapng")
        stream = subprocess.Popen(
            [
                *PRIORITY,
                sys.executable,
                "-m",
                "siwnet.commands.stream",
                camera.url,
                "--int8",
                "--rate",
                "10",
                "--duration",
                str(seconds),
                "-o",
                str(out),
                "--quiet",
                "--someip",
                SERVICE,
                "--someip-daemon",
                str(daemons[0][1]),
                "--someip-notify",
                f"127.0.0.1:{static.getsockname()[1]}",
            ]
        )
        while stream.poll() is None:
            try:
                data = static.recv(2048)
            except TimeoutError:
                continue
            arrivals.append((time.monotonic(), data))
        records = {r["seq"]: r for r in map(json.loads, out.read_text().splitlines())}
        sent = wire.packets()
    consumer.send_signal(signal.SIGTERM)
    consumer.wait(timeout=30)
    lines = heard.read_text().splitlines()
    from siwnet.stream.someip_output import unpack_payload

    def made(seq: int) -> float:
        return records[seq]["capture_mono"] + records[seq]["age_ms"] / 1000

    notified = [json.loads(line) for line in lines if '"fields"' in line]
    sd = [1000 * (n["t"] - made(n["fields"]["seq"])) for n in notified]
    fixed = [1000 * (t - made(unpack_payload(data[16:])["seq"])) for t, data in arrivals]
    print(f"records: {len(records)}; SD subscriber got {len(notified)}, static endpoint {len(arrivals)}")
    print(f"record to SD subscriber (through both daemons): {quantiles(sd)}")
    print(f"record to static subscriber (--someip-notify): {quantiles(fixed)}")
    if sent:
        from datetime import datetime

        def made_utc(seq: int) -> float:
            utc = datetime.fromisoformat(records[seq]["capture_utc"].replace("Z", "+00:00")).timestamp()
            return utc + records[seq]["age_ms"] / 1000

        on_wire = [1000 * (t - made_utc(unpack_payload(data[16:])["seq"])) for t, data in sent]
        print(f"record to the subscriber's endpoint (tshark's time of the packet on lo): {quantiles(on_wire)}")


class WireCapture:
    """tshark on lo, the notifications leaving siwnet's service endpoint (skipped without tshark or root)."""

    def __init__(self, path: Path):
        import shutil

        self.path = path
        self.process = None
        if shutil.which("tshark") is None or os.geteuid() != 0:
            print("no tshark (or not root): the time on the wire is not measured")
            return
        self.process = subprocess.Popen(
            ["tshark", "-i", "lo", "-f", f"udp src port {SERVICE.split(':')[1]}", "-w", str(path)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        while "Capturing on" not in self.process.stderr.readline():
            if self.process.poll() is not None:
                raise SystemExit("tshark did not start")

    def packets(self) -> list[tuple[float, bytes]]:
        """(time of the packet, UNIX seconds, its UDP payload) of each notification."""
        if self.process is None:
            return []
        time.sleep(0.5)
        self.process.send_signal(signal.SIGINT)
        self.process.wait(timeout=30)
        self.process.stderr.close()
        done = subprocess.run(
            ["tshark", "-r", str(self.path), "-T", "fields", "-e", "frame.time_epoch", "-e", "udp.payload"],
            capture_output=True,
            text=True,
            check=True,
        )
        rows = [line.split("\t") for line in done.stdout.splitlines()]
        return [
            (float(epoch), bytes.fromhex(payload.replace(":", "")))
            for epoch, payload in rows
            if len(payload.replace(":", "")) == 2 * 76
        ]


def idle_cpu(seconds: float, rate: float, daemons: list[tuple[subprocess.Popen, Path]]) -> None:
    from siwnet.runtime.estimate import Estimate
    from siwnet.stream.records import StreamRecord
    from siwnet.stream.someip_output import SomeIpOutput

    def loop(output) -> tuple[float, float]:
        start, cpu, daemon_cpu = time.monotonic(), time.process_time(), cpu_seconds(daemons[0][0].pid)
        for seq in range(int(seconds * rate)):
            record = StreamRecord(
                seq=seq,
                status="ok",
                frame=seq,
                capture_utc="2026-12-16T10:00:00.000000Z",
                capture_mono=time.monotonic(),
                time_source="arrival",
                position_s=None,
                estimate=Estimate(0.5, 0.05, 0.4, 0.6, 0.45),
                age_ms=40.0,
                latency_ms=30.0,
            )
            if output is not None:
                output.send(record)
            time.sleep(max(0.0, start + (seq + 1) / rate - time.monotonic()))
        wall = time.monotonic() - start
        return (time.process_time() - cpu) / wall, (cpu_seconds(daemons[0][0].pid) - daemon_cpu) / wall

    consumer = subscriber(daemons[1][1], 3 * seconds + 30, daemons[1][1].with_name("idle.jsonl"))
    output = SomeIpOutput(SERVICE, [], daemon_socket=str(daemons[0][1]))
    time.sleep(3)  # the subscription is made
    try:
        bare = loop(None)
        sending = loop(output)
        bare_again = loop(None)
    finally:
        output.close()
        consumer.send_signal(signal.SIGTERM)
        consumer.wait(timeout=30)
    baseline = (bare[0] + bare_again[0]) / 2
    print(
        f"at {rate:g} records/s for {seconds:g} s: this process {100 * sending[0]:.2f}% of a core with the "
        f"output, {100 * baseline:.2f}% without (the loop alone): --someip costs "
        f"{100 * (sending[0] - baseline):.2f}%;"
        f" siwnet's someipy daemon {100 * sending[1]:.2f}% while sending, {100 * bare[1]:.2f}% idle (offers only)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--latency-seconds", type=float, default=60.0)
    parser.add_argument("--idle-seconds", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=5.0)
    parser.add_argument(
        "--fifo",
        type=int,
        metavar="N",
        help="run the stream, the daemons and the subscriber under "
        "SCHED_FIFO priority N (chrt; root), as a vehicle gives its network path priority",
    )
    args = parser.parse_args()
    if args.fifo:
        PRIORITY.extend(["chrt", "-f", str(args.fifo)])
    print(f"load average at the start: {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(dir="/tmp") as folder:
        daemons = [
            start_daemon(Path(folder), "vehicle", "127.0.0.1"),
            start_daemon(Path(folder), "consumer", "127.0.0.2"),
        ]
        try:
            if args.latency_seconds > 0:
                latency(args.latency_seconds, daemons)
            if args.idle_seconds > 0:
                idle_cpu(args.idle_seconds, args.rate, daemons)
        finally:
            for daemon, _ in daemons:
                daemon.send_signal(signal.SIGINT)
                daemon.wait(timeout=10)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
