"""A SOME/IP subscriber in a process of its own, as another ECU runs it: finds siwnet's service through its
own someipy daemon (SOME/IP-SD), subscribes to the event group and prints one JSON line per notification
with its arrival time on this host's monotonic clock. With `tracks` it also subscribes to the service of
friction per wheel track (from PORT + 1), its lines marked "service": "tracks".

    python someip_subscriber.py DAEMON_SOCKET HOST PORT SECONDS [tracks]
"""

import asyncio
import json
import logging
import math
import sys
import time

from someipy import (
    ClientServiceInstance,
    Event,
    EventGroup,
    ServiceBuilder,
    TransportLayerProtocol,
    connect_to_someipy_daemon,
)
from someipy.someipy_logging import set_someipy_log_level

from siwnet.stream.someip_output import SomeIpIds, unpack_payload
from siwnet.stream.someip_tracks import unpack_tracks_payload


async def main(daemon_socket: str, host: str, port: int, seconds: float, tracks: bool = False) -> None:
    set_someipy_log_level(logging.WARNING)
    ids = SomeIpIds()
    daemon = await connect_to_someipy_daemon({"socket_path": daemon_socket})
    group = EventGroup(id=ids.eventgroup, events=[Event(id=ids.event, protocol=TransportLayerProtocol.UDP)])

    def subscribe(service_id: int, endpoint_port: int, unpack, kind: str) -> None:
        service = (
            ServiceBuilder()
            .with_service_id(service_id)
            .with_major_version(ids.major_version)
            .with_eventgroup(group)
            .build()
        )
        client = ClientServiceInstance(
            daemon, service, instance_id=ids.instance, endpoint_ip=host, endpoint_port=endpoint_port
        )

        def received(event_id: int, payload: bytes) -> None:
            fields = {
                name: None if isinstance(value, float) and math.isnan(value) else value
                for name, value in unpack(payload).items()
            }
            line = {"t": time.monotonic(), "service": kind, "event": event_id, "fields": fields}
            print(json.dumps(line), flush=True)

        client.register_callback(received)
        client.subscribe_eventgroup(group, 5)
        clients.append(client)

    clients: list[ClientServiceInstance] = []
    subscribe(ids.service, port, unpack_payload, "friction")
    if tracks:
        subscribe(ids.tracks_service, port + 1, unpack_tracks_payload, "tracks")
    print(json.dumps({"subscribed": time.monotonic()}), flush=True)
    await asyncio.sleep(seconds)
    await daemon.disconnect_from_daemon()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), sys.argv[5:] == ["tracks"]))
