#!/usr/bin/env python3
"""A serial line between two pseudo-terminals, held to a baud rate's byte rate: what a UART or
a radio modem does to a MAVLink link that a bare pty (which carries any rate) does not.

    autopilot <-> [pty pair A] <-> relay <-> [pty pair B] <-> bridge

    socat pty,raw,echo=0,link=$D/ap pty,raw,echo=0,link=$D/ap.relay &
    socat pty,raw,echo=0,link=$D/br.relay pty,raw,echo=0,link=$D/br &
    python3 scripts/serial_relay.py --a $D/ap.relay --b $D/br.relay --baud 115200

Each direction moves at most baud / bits_per_byte bytes per second (8N1: 10 bits a byte),
through a driver buffer of --buffer bytes (4096): what does not fit when it arrives is dropped
and counted, as a UART without flow control drops it. A side that goes away (its socat killed:
the cable unplugged) is reopened every 100 ms; the other side keeps running, and what it sends
meanwhile is lost (dropped, as bytes a UART sends into a pulled cable), with what was queued for
the side that went. Every --every
seconds and at SIGINT/SIGTERM it prints one JSON line per direction to stderr (bytes in, out,
dropped, the largest queue) and, with --stats FILE, writes the final figures there. Exit 0.
Standard library only.
"""

import argparse
import errno
import json
import os
import select
import signal
import sys
import termios
import time
import tty


class Side:
    def __init__(self, path):
        self.path = path
        self.fd = None
        self.reopened = 0

    def open(self):
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return False
        try:
            tty.setraw(fd)
        except termios.error:
            pass
        self.fd = fd
        return True

    def close(self):
        if self.fd is not None:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = None


class Lane:
    """One direction: a bounded driver buffer drained at the line's byte rate."""

    def __init__(self, name, rate, buffer):
        self.name, self.rate, self.buffer = name, rate, buffer
        self.queue = bytearray()
        self.credit = 0.0
        self.stamp = time.monotonic()
        self.bytes_in = self.bytes_out = self.dropped = self.max_queue = 0

    def push(self, data):
        self.bytes_in += len(data)
        room = self.buffer - len(self.queue)
        if room < len(data):
            self.dropped += len(data) - max(room, 0)
            data = data[: max(room, 0)]
        self.queue += data
        self.max_queue = max(self.max_queue, len(self.queue))

    def drain(self, side):
        """Write what the line's rate allows to `side`; a side that went away (EIO: its socat
        killed, the cable unplugged) is closed and what was queued for it is lost."""
        now = time.monotonic()
        # At most 2 ms of the line's bytes at once (a UART's FIFO), at least one frame's worth.
        self.credit = min(self.credit + self.rate * (now - self.stamp), max(64.0, self.rate * 0.002))
        self.stamp = now
        n = min(int(self.credit), len(self.queue))
        if n <= 0 or side.fd is None:
            return
        try:
            w = os.write(side.fd, bytes(self.queue[:n]))
        except BlockingIOError:
            return
        except OSError as e:
            if e.errno != errno.EIO:
                raise
            side.close()
            self.dropped += len(self.queue)
            self.queue.clear()
            return
        del self.queue[:w]
        self.credit -= w
        self.bytes_out += w

    def figures(self, elapsed):
        return {
            "dir": self.name,
            "in": self.bytes_in,
            "out": self.bytes_out,
            "dropped": self.dropped,
            "max_queue": self.max_queue,
            "bytes_per_s": round(self.bytes_out / elapsed, 1) if elapsed > 0 else 0.0,
        }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--a", required=True, help="pty on the autopilot's side")
    ap.add_argument("--b", required=True, help="pty on the bridge's side")
    ap.add_argument("--baud", type=int, required=True)
    ap.add_argument("--bits-per-byte", type=float, default=10.0, help="8N1: 10")
    ap.add_argument("--buffer", type=int, default=4096, help="driver buffer per direction (bytes)")
    ap.add_argument("--every", type=float, default=5.0, help="print the figures every N s (0: never)")
    ap.add_argument("--stats", help="write the final figures (JSON) here")
    args = ap.parse_args()
    if args.baud <= 0 or args.buffer <= 0 or args.bits_per_byte <= 0:
        ap.error("--baud, --buffer and --bits-per-byte must be > 0")
    rate = args.baud / args.bits_per_byte
    a, b = Side(args.a), Side(args.b)
    lanes = {"a": Lane("a->b", rate, args.buffer), "b": Lane("b->a", rate, args.buffer)}
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    start = last_print = last_open = time.monotonic()

    def report(final=False):
        elapsed = time.monotonic() - start
        figs = [lanes["a"].figures(elapsed), lanes["b"].figures(elapsed)]
        for f in figs:
            f["reopened"] = (a if f["dir"] == "a->b" else b).reopened
            print(json.dumps(f), file=sys.stderr, flush=True)
        if final and args.stats:
            with open(args.stats, "w") as fh:
                json.dump({"baud": args.baud, "buffer": args.buffer, "lanes": figs}, fh)

    while not stop:
        now = time.monotonic()
        if now - last_open >= 0.1:
            last_open = now
            for s in (a, b):
                if s.fd is None and s.open() and now - start > 0.5:
                    s.reopened += 1
        fds = [s.fd for s in (a, b) if s.fd is not None]
        try:
            # 1 ms while a lane drains (the pacing), else sleep until bytes arrive (or 50 ms).
            busy = lanes["a"].queue or lanes["b"].queue
            ready, _, _ = select.select(fds, [], [], 0.001 if busy else 0.05)
        except InterruptedError:
            continue
        for side, lane, other in ((a, lanes["a"], b), (b, lanes["b"], a)):
            if side.fd is not None and side.fd in ready:
                try:
                    data = os.read(side.fd, 4096)
                except BlockingIOError:
                    data = None
                except OSError as e:
                    if e.errno != errno.EIO:
                        raise
                    data = b""  # the other end of the pair closed: unplugged
                if data == b"":
                    side.close()
                elif data and other.fd is None:
                    lane.bytes_in += len(data)
                    lane.dropped += len(data)  # sent into an unplugged line: lost, not queued
                elif data:
                    lane.push(data)
        lanes["a"].drain(b)
        lanes["b"].drain(a)
        if args.every > 0 and now - last_print >= args.every:
            last_print = now
            report()
    report(final=True)
    a.close()
    b.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
