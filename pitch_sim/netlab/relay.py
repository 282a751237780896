"""An impaired link in user space: a relay that forwards Ethernet frames between two interfaces
and delays and drops them (this kernel has no netem).

    python -m pitch_sim.netlab.relay IF_A IF_B [--delay 2ms] [--jitter 0] [--loss 5%] [--seed 1]

Each frame received on one interface is sent out on the other after ``delay`` (+ a uniform
jitter in [0, ``jitter``], order kept), unless dropped: with probability ``loss``, independently
per frame and per direction, from a seeded RNG (``random.Random(seed)``, one stream per
direction), or always while the link is cut. Frames the relay itself sent (seen again as
outgoing) are skipped. Both interfaces should carry no address of their own (the relay is a
wire), run in promiscuous mode (set here) and face senders without transmit checksum offload
(``hosts.disable_tx_checksum``): a frame read from a packet socket keeps a partial checksum
otherwise, and the far end drops it.

Control, one command a line on stdin: ``loss 0.05``, ``delay 0.002``, ``jitter 0``, ``cut``,
``restore``, ``stats``. Each prints one JSON line on stdout: the settings and, per direction
(``a>b``, ``b>a``), frames received, forwarded, dropped (random), cut (dropped while cut) and the
largest number in flight. SIGINT/SIGTERM print the same line and exit 0. Linux only, needs
CAP_NET_RAW.
"""

import argparse
import heapq
import json
import os
import random
import select
import signal
import socket
import struct
import sys
import time

ETH_P_ALL = 0x0003
SOL_PACKET = 263
PACKET_ADD_MEMBERSHIP = 1
PACKET_MR_PROMISC = 1
PACKET_OUTGOING = 4
MAX_FRAME = 65536


def packet_socket(interface):
    """A raw AF_PACKET socket on ``interface`` receiving every frame, interface promiscuous."""
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.bind((interface, 0))
    index = socket.if_nametoindex(interface)
    sock.setsockopt(SOL_PACKET, PACKET_ADD_MEMBERSHIP, struct.pack("iHH8s", index, PACKET_MR_PROMISC, 0, b""))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.setblocking(False)
    return sock


def parse_seconds(text):
    """'2ms', '20 ms', '0.002', '1s', '500us' -> seconds (float >= 0)."""
    s = str(text).strip().lower().replace(" ", "")
    for suffix, scale in (("us", 1e-6), ("ms", 1e-3), ("s", 1.0)):
        if s.endswith(suffix):
            s, factor = s[:-len(suffix)], scale
            break
    else:
        factor = 1.0
    try:
        value = float(s) * factor
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a duration (e.g. 2ms, 0.002)") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite duration >= 0")
    return value


def parse_fraction(text):
    """'5%', '0.05' -> 0.05 (in [0, 1])."""
    s = str(text).strip()
    try:
        value = float(s[:-1]) / 100 if s.endswith("%") else float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a fraction (e.g. 5%, 0.05)") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be in [0, 1] (0 %–100 %)")
    return value


class Direction:
    """One way through the relay: its RNG, counters and the time its newest frame leaves."""

    def __init__(self, name, source, target, seed):
        self.name, self.source, self.target = name, source, target
        self.rng = random.Random(seed)
        self.last_due = 0.0
        self.in_flight = 0
        self.counts = {"received": 0, "forwarded": 0, "dropped": 0, "cut": 0, "max_in_flight": 0}


class Relay:
    """Forward, delay and drop frames between two packet sockets (module doc)."""

    def __init__(self, sock_a, sock_b, delay=0.0, jitter=0.0, loss=0.0, seed=1):
        self.delay, self.jitter, self.loss = delay, jitter, loss
        self.cut = False
        self.directions = {sock_a.fileno(): Direction("a>b", sock_a, sock_b, seed),
                           sock_b.fileno(): Direction("b>a", sock_b, sock_a, seed + 1)}
        self._queue = []  # (due [s, monotonic], order, direction, frame)
        self._order = 0
        self.running = True

    def receive(self, direction, now):
        """Take every frame waiting on the direction's source; queue or drop each."""
        counts = direction.counts
        while True:
            try:
                frame, address = direction.source.recvfrom(MAX_FRAME)
            except BlockingIOError:
                return
            if address[2] == PACKET_OUTGOING:
                continue
            counts["received"] += 1
            if self.cut:
                counts["cut"] += 1
                continue
            if self.loss and direction.rng.random() < self.loss:
                counts["dropped"] += 1
                continue
            due = now + self.delay + (direction.rng.uniform(0.0, self.jitter) if self.jitter else 0.0)
            due = direction.last_due = max(due, direction.last_due)  # jitter never reorders
            self._order += 1
            heapq.heappush(self._queue, (due, self._order, direction, frame))
            direction.in_flight += 1
            counts["max_in_flight"] = max(counts["max_in_flight"], direction.in_flight)

    def send_due(self, now):
        """Send the queued frames that are due; seconds until the next one (None: queue empty)."""
        queue = self._queue
        while queue and queue[0][0] <= now:
            _, _, direction, frame = heapq.heappop(queue)
            direction.in_flight -= 1
            try:
                direction.target.send(frame)
                direction.counts["forwarded"] += 1
            except OSError:  # the far interface is down: the frame is lost like on a wire
                direction.counts["cut"] += 1
        return queue[0][0] - now if queue else None

    def command(self, line):
        """Apply one control line (module doc); returns the stats line to print."""
        words = line.split()
        if not words:
            return None
        name, args = words[0], words[1:]
        try:
            if name == "loss" and len(args) == 1:
                self.loss = parse_fraction(args[0])
            elif name in ("delay", "jitter") and len(args) == 1:
                setattr(self, name, parse_seconds(args[0]))
            elif name in ("cut", "restore") and not args:
                self.cut = name == "cut"
            elif not (name == "stats" and not args):
                raise argparse.ArgumentTypeError(
                    f"unknown command {line.strip()!r}: use loss F, delay S, jitter S, cut, restore, stats")
        except argparse.ArgumentTypeError as exc:
            return json.dumps({"error": str(exc)})
        return self.stats()

    def stats(self):
        """The settings and counters as one JSON line."""
        return json.dumps({"delay": self.delay, "jitter": self.jitter, "loss": self.loss, "cut": self.cut,
                           **{d.name: d.counts for d in self.directions.values()}})

    def run(self, control=None, out=sys.stdout, wakeup=None):
        """Relay until ``running`` is cleared; ``control``: file of command lines; ``wakeup``: a
        file descriptor that becomes readable when ``running`` changes (signal.set_wakeup_fd)."""
        poller = select.poll()
        for fd in self.directions:
            poller.register(fd, select.POLLIN)
        if wakeup is not None:
            poller.register(wakeup, select.POLLIN)
        control_fd = control.fileno() if control is not None else None
        if control_fd is not None:
            os.set_blocking(control_fd, False)
            poller.register(control_fd, select.POLLIN)
        pending = b""
        wait = None
        while self.running:
            timeout_ms = -1 if wait is None else max(0, int(wait * 1000 + 0.999))
            events = poller.poll(timeout_ms)
            now = time.monotonic()
            for fd, mask in events:
                if fd == wakeup:
                    os.read(fd, 512)
                elif fd == control_fd:
                    chunk = os.read(fd, 4096) if mask & (select.POLLIN | select.POLLHUP) else b""
                    if not chunk:  # stdin closed: no more commands, keep relaying
                        poller.unregister(fd)
                        control_fd = None
                        continue
                    pending += chunk
                    while b"\n" in pending:
                        line, pending = pending.split(b"\n", 1)
                        reply = self.command(line.decode(errors="replace"))
                        if reply:
                            print(reply, file=out, flush=True)
                else:
                    self.receive(self.directions[fd], now)
            wait = self.send_due(time.monotonic())


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m pitch_sim.netlab.relay", description=__doc__.splitlines()[0])
    parser.add_argument("interface_a")
    parser.add_argument("interface_b")
    parser.add_argument("--delay", type=parse_seconds, default=0.0, help="one-way delay, e.g. 2ms (default 0)")
    parser.add_argument("--jitter", type=parse_seconds, default=0.0, help="extra uniform delay in [0, J] (order kept)")
    parser.add_argument("--loss", type=parse_fraction, default=0.0, help="drop probability per frame, e.g. 5%%")
    parser.add_argument("--seed", type=int, default=1, help="RNG seed (a>b uses seed, b>a seed + 1)")
    args = parser.parse_args(argv)
    try:
        sockets = [packet_socket(args.interface_a), packet_socket(args.interface_b)]
    except OSError as exc:
        print(f"relay: error: cannot open packet sockets on {args.interface_a}, {args.interface_b}: {exc}",
              file=sys.stderr)
        return 2
    relay = Relay(*sockets, delay=args.delay, jitter=args.jitter, loss=args.loss, seed=args.seed)

    def stop(signum, frame):
        relay.running = False
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(relay.stats(), flush=True)
    relay.run(sys.stdin, wakeup=wake_r)
    print(relay.stats(), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
