#!/usr/bin/env python3
"""A standalone UDP delay proxy for SITL flights: a radio link's latency between an autopilot and
the bridge, FIFO, seeded.

    autopilot (sends to --listen)  <->  [listen socket]  proxy  [bridge socket]  <->  bridge (--bridge)

Every datagram, in each direction, is held `delay ± jitter` ms (uniform, wall clock) and released
in arrival order (a later datagram never overtakes: its release time is at least the previous
one's, as on a serial radio link). The autopilot's address is learned from what it sends (PX4 SITL
sends from 127.0.0.1:14580 to 14540); the bridge listens on --bridge (`udpin:` that address) and
answers the proxy's bridge socket. On SIGINT/SIGTERM (or --duration) it prints, per direction, the
datagrams forwarded and the median, minimum and maximum delay they were given, and exits 0.

PX4 SITL through it (fly.sh runs the command in PX4's loopback namespace):

    ../shared/px4-sih/fly.sh -o out/px4-delay -- sh -c '
      python3 scripts/delay_proxy.py --listen 127.0.0.1:14540 --bridge 127.0.0.1:14640 \\
        --delay-ms 100 --jitter-ms 50 --seed 1 & P=$!
      target/release/adp-bridge fly --connect udpin:127.0.0.1:14640 --log out/px4-delay/flight.csv
      R=$?; kill -TERM $P; wait $P; exit $R'

Loopback only by default; nothing is logged but the summary (stderr).
"""

import argparse
import asyncio
import random
import signal
import socket
import statistics
import sys
import time


def addr(s):
    host, _, port = s.rpartition(":")
    return (host or "127.0.0.1", int(port))


class Lane:
    """One direction: FIFO, each datagram held delay ± jitter (s), never overtaking."""

    def __init__(self, name, delay_s, jitter_s, rng):
        self.name = name
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self.rng = rng
        self.last_release = 0.0
        self.applied = []
        self.queue = asyncio.Queue()

    def push(self, data, now):
        d = self.delay_s + (self.rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s > 0 else 0.0)
        release = max(now + max(d, 0.0), self.last_release)
        self.last_release = release
        self.applied.append(release - now)
        self.queue.put_nowait((release, data))

    async def run(self, send):
        while True:
            release, data = await self.queue.get()
            wait = release - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            send(data)

    def summary(self):
        if not self.applied:
            return f"{self.name}: 0 datagrams"
        ms = [x * 1e3 for x in self.applied]
        return (
            f"{self.name}: {len(ms)} datagrams, delay median {statistics.median(ms):.1f} ms "
            f"(min {min(ms):.1f}, max {max(ms):.1f})"
        )


class Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram):
        self.on_datagram = on_datagram
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, src):
        self.on_datagram(data, src)


async def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", default="127.0.0.1:14540", help="where the autopilot sends (default 127.0.0.1:14540)")
    ap.add_argument("--bridge", default="127.0.0.1:14640", help="where the bridge listens (default 127.0.0.1:14640)")
    ap.add_argument("--delay-ms", type=float, default=100.0, help="one-way delay, each direction (default 100)")
    ap.add_argument("--jitter-ms", type=float, default=50.0, help="uniform jitter ± (default 50)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many s (0 = on a signal)")
    a = ap.parse_args()
    if a.delay_ms < 0 or a.jitter_ms < 0 or a.jitter_ms > a.delay_ms:
        sys.exit("delay_proxy: need 0 <= jitter <= delay")
    loop = asyncio.get_running_loop()
    up = Lane("bridge -> autopilot", a.delay_ms / 1e3, a.jitter_ms / 1e3, random.Random(2 * a.seed))
    down = Lane("autopilot -> bridge", a.delay_ms / 1e3, a.jitter_ms / 1e3, random.Random(2 * a.seed + 1))
    autopilot = {"addr": None}
    bridge_addr = addr(a.bridge)

    def from_autopilot(data, src):
        autopilot["addr"] = src
        down.push(data, time.monotonic())

    def from_bridge(data, src):
        if src == bridge_addr:
            up.push(data, time.monotonic())

    listen_t, listen = await loop.create_datagram_endpoint(
        lambda: Side(from_autopilot), local_addr=addr(a.listen), family=socket.AF_INET
    )
    bridge_t, bridge = await loop.create_datagram_endpoint(
        lambda: Side(from_bridge), local_addr=("127.0.0.1", 0), family=socket.AF_INET
    )

    def to_bridge(data):
        bridge_t.sendto(data, bridge_addr)

    def to_autopilot(data):
        if autopilot["addr"] is not None:
            listen_t.sendto(data, autopilot["addr"])

    tasks = [asyncio.create_task(down.run(to_bridge)), asyncio.create_task(up.run(to_autopilot))]
    print(
        f"delay_proxy: {a.listen} <-> {a.bridge}, {a.delay_ms:g} ± {a.jitter_ms:g} ms each way, FIFO, seed {a.seed}",
        file=sys.stderr,
        flush=True,
    )
    stop = asyncio.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(s, stop.set)
    if a.duration > 0:
        loop.call_later(a.duration, stop.set)
    await stop.wait()
    for t in tasks:
        t.cancel()
    listen_t.close()
    bridge_t.close()
    print(f"delay_proxy: {down.summary()}; {up.summary()}", file=sys.stderr, flush=True)


if __name__ == "__main__":
    asyncio.run(main())
