"""Test hosts on one Linux machine: network namespaces joined by a bridge, links optionally
impaired by the user-space relay (``netlab.relay``).

``Lab(prefix)`` makes a switch namespace ``<prefix>sw`` with bridge ``br0`` (multicast snooping
off, so DDS discovery floods to every host); ``lab.add_host(name, delay=..., loss=...)`` makes
the namespace ``<prefix><name>`` with ``eth0`` = 10.77.0.<10+i>/24 plugged into the bridge,
directly or through a relay (``Host.link``) that delays and drops frames both ways::

    host eth0 ══ v<i> ─relay─ w<i> ══ x<i> ─ br0        (══ veth pair, all but eth0 in <prefix>sw)

``host.command(argv)`` is argv run inside the host (``ip netns exec``). ``lab.close()`` stops the
relays and deletes the namespaces it made, nothing else. Needs root (CAP_SYS_ADMIN, CAP_NET_RAW)
and iproute2; ``unavailable()`` says why a machine cannot, or None.
"""

import ctypes
import fcntl
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading

SUBNET = "10.77.0"
CLONE_NEWNET = 0x40000000
SIOCETHTOOL = 0x8946
ETHTOOL_GTXCSUM, ETHTOOL_STXCSUM = 0x16, 0x17


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def unavailable():
    """Why network-namespace hosts cannot be made here (text), or None when they can."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces and packet sockets need root"
    if shutil.which("ip") is None:
        return "iproute2's 'ip' is not installed"
    probe = f"pitchsim-probe-{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"'ip netns add' failed: {made.stderr.strip()}"
    try:
        veth = _ip("-n", probe, "link", "add", "p0", "type", "veth", "peer", "name", "p1", check=False)
        if veth.returncode != 0:
            return f"veth pairs unavailable: {veth.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


def in_namespace(namespace, function):
    """``function()`` run on a thread that entered ``namespace``'s network namespace (sockets
    it creates belong there); returns its result or raises its exception."""
    outcome = {}

    def target():
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            fd = os.open(f"/run/netns/{namespace}", os.O_RDONLY)
            try:
                if libc.setns(fd, CLONE_NEWNET) != 0:
                    errno = ctypes.get_errno()
                    raise OSError(errno, f"setns into {namespace}: {os.strerror(errno)}")
            finally:
                os.close(fd)
            outcome["value"] = function()
        except BaseException as exc:  # handed to the caller's thread
            outcome["error"] = exc
    thread = threading.Thread(target=target)
    thread.start()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


def _ethtool_value(interface, command, value=0):
    """One legacy ethtool get/set (struct ethtool_value) on ``interface``; the value after."""
    data = ctypes.create_string_buffer(struct.pack("II", command, value))
    request = struct.pack("16sP", interface.encode(), ctypes.addressof(data)).ljust(40, b"\0")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        fcntl.ioctl(sock, SIOCETHTOOL, request)
    return struct.unpack("II", data.raw[:8])[1]


def disable_tx_checksum(namespace, interface):
    """Turn transmit checksum offload off on ``interface`` (``ethtool -K IF tx off``), so frames
    leave with their checksums computed and survive the relay's packet sockets."""
    def off():
        _ethtool_value(interface, ETHTOOL_STXCSUM, 0)
        return _ethtool_value(interface, ETHTOOL_GTXCSUM)
    if in_namespace(namespace, off):
        raise OSError(f"transmit checksum offload still on for {interface} in {namespace}")


class Link:
    """The relay process of one impaired host link; control it while it runs (relay doc)."""

    def __init__(self, argv):
        self.process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True, bufsize=1)
        first = self.process.stdout.readline()
        if not first:
            raise OSError(f"relay did not start: {self.process.stderr.read().strip()}")
        self.settings = json.loads(first)

    def _send(self, line):
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()
        reply = json.loads(self.process.stdout.readline())
        if "error" in reply:
            raise ValueError(reply["error"])
        return reply

    def set(self, loss=None, delay=None, jitter=None):
        """Change the impairment now (fractions and seconds)."""
        reply = None
        for name, value in (("loss", loss), ("delay", delay), ("jitter", jitter)):
            if value is not None:
                reply = self._send(f"{name} {value}")
        return reply

    def cut(self):
        """Drop every frame both ways until ``restore``."""
        return self._send("cut")

    def restore(self):
        return self._send("restore")

    def stats(self):
        """Settings and per-direction counters (relay doc)."""
        return self._send("stats")

    def close(self):
        """Stop the relay (SIGTERM, then SIGKILL); its final counters."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                out, _ = self.process.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                out, _ = self.process.communicate()
            lines = [line for line in out.splitlines() if line.startswith("{")]
            return json.loads(lines[-1]) if lines else None
        return None


class Host:
    """One namespace host: its name, namespace, address and (impaired hosts) its Link."""

    def __init__(self, name, namespace, address, link=None):
        self.name, self.namespace, self.address, self.link = name, namespace, address, link

    def command(self, argv):
        """``argv`` run inside this host."""
        return ["ip", "netns", "exec", self.namespace, *argv]


class Lab:
    """Hosts in network namespaces on one bridge (module doc); a context manager."""

    def __init__(self, prefix=None):
        self.prefix = prefix or f"ps{os.getpid() % 100000}"
        self.switch = f"{self.prefix}sw"
        self.namespaces = []
        self.hosts = {}
        self._add_namespace(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", self.switch, "link", "set", "br0", "up")

    def _add_namespace(self, namespace):
        _ip("netns", "add", namespace)
        self.namespaces.append(namespace)
        _ip("-n", namespace, "link", "set", "lo", "up")
        # IPv4 only: no IPv6 autoconfiguration chatter through the relays.
        subprocess.run(["ip", "netns", "exec", namespace, "sh", "-c",
                        "echo 1 > /proc/sys/net/ipv6/conf/all/disable_ipv6; "
                        "echo 1 > /proc/sys/net/ipv6/conf/default/disable_ipv6"], check=True)

    def _veth(self, a, ns_a, b, ns_b):
        _ip("-n", ns_a, "link", "add", a, "type", "veth", "peer", "name", b, "netns", ns_b)
        _ip("-n", ns_a, "link", "set", a, "up")
        _ip("-n", ns_b, "link", "set", b, "up")

    def add_host(self, name, delay=0.0, loss=0.0, jitter=0.0, seed=1, impaired=None):
        """A new host plugged into the bridge; through a relay when ``impaired`` (default:
        when delay, loss or jitter is non-zero). Returns the Host."""
        i = len(self.hosts)
        namespace = f"{self.prefix}{name}"
        address = f"{SUBNET}.{10 + i}"
        self._add_namespace(namespace)
        sw = self.switch
        self._veth("eth0", namespace, f"v{i}", sw)
        _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", "eth0")
        _ip("-n", namespace, "route", "add", "default", "dev", "eth0")
        disable_tx_checksum(namespace, "eth0")
        if impaired is None:
            impaired = bool(delay or loss or jitter)
        link = None
        if impaired:
            self._veth(f"w{i}", sw, f"x{i}", sw)
            _ip("-n", sw, "link", "set", f"x{i}", "master", "br0")
            link = Link(["ip", "netns", "exec", sw, sys.executable, "-m", "pitch_sim.netlab.relay",
                         f"v{i}", f"w{i}", "--delay", repr(delay), "--loss", repr(loss),
                         "--jitter", repr(jitter), "--seed", str(seed)])
        else:
            _ip("-n", sw, "link", "set", f"v{i}", "master", "br0")
        host = self.hosts[name] = Host(name, namespace, address, link)
        return host

    def close(self):
        """Stop the relays, delete the namespaces made here; {host: final relay counters}."""
        counters = {}
        for host in self.hosts.values():
            if host.link is not None:
                counters[host.name] = host.link.close()
        for namespace in reversed(self.namespaces):
            _ip("netns", "del", namespace, check=False)
        self.namespaces.clear()
        return counters

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
