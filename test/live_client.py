"""A Foxglove WebSocket protocol client for the tests (``websockets``, sync): connect, read the
server's advertisements, subscribe to channels by topic, collect binary message frames, get and
set parameters, call a service."""

import json
import struct
import time

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


class LiveClient:
    def __init__(self, url, timeout=10.0):
        # No client keepalive: the server answers a ping behind every data frame it already queued
        # for this client (up to live_view's backlog, seconds at 1 kHz), and a test client on a
        # loaded box reads slower than that; an unbounded queue keeps the socket drained.
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None,
                          ping_interval=None, max_queue=None)
        self.ws.__enter__()  # (entered as its context manager, as websockets ≥ 17.1 asks; ``close`` exits it)
        self.channels, self.server_info, self.messages, self.texts = {}, None, {}, []
        self._sub_topic, self._requests = {}, 0

    def _handle(self, frame):
        if isinstance(frame, bytes):
            if frame[0] == 0x01:  # MessageData: subscription id u32, log time u64, payload
                sub, stamp = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(self._sub_topic.get(sub), []).append((stamp, frame[13:]))
            return
        data = json.loads(frame)
        op = data.get("op")
        if op == "serverInfo":
            self.server_info = data
        elif op == "advertise":
            for channel in data["channels"]:
                self.channels[channel["topic"]] = channel
        self.texts.append(data)

    def pump(self, seconds, until=None):
        """Read frames for ``seconds`` (or until ``until()`` is true)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            try:
                self._handle(self.ws.recv(timeout=max(0.01, min(0.1, end - time.monotonic()))))
            except TimeoutError:
                pass

    def subscribe(self, topics):
        subs = []
        for i, topic in enumerate(topics, start=1):
            self._sub_topic[i] = topic
            subs.append({"id": i, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def last(self, op):
        found = [t for t in self.texts if t.get("op") == op]
        return found[-1] if found else None

    def _request(self, request, seconds):
        """Send a parameters request under a fresh id; the values of its answer ({} if none came)."""
        self._requests += 1
        request_id = request["id"] = f"{request['op']}-{self._requests}"
        self.ws.send(json.dumps(request))

        def answer():
            return next((t for t in self.texts if t.get("op") == "parameterValues" and t.get("id") == request_id), None)
        self.pump(seconds, until=answer)
        found = answer()
        return {p["name"]: p.get("value") for p in found["parameters"]} if found else {}

    def get_parameters(self, names=()):
        return self._request({"op": "getParameters", "parameterNames": list(names)}, 5.0)

    def set_parameters(self, values):
        return self._request({"op": "setParameters",
                              "parameters": [{"name": k, "value": v} for k, v in values.items()]}, 8.0)

    def call_service(self, name, request, call_id=7):
        service = next(s for s in self.server_info_services() if s["name"] == name)
        payload = json.dumps(request).encode()
        self.ws.send(struct.pack("<BIII", 0x02, service["id"], call_id, 4) + b"json" + payload)
        result = {}

        def answered():
            return bool(result)
        end = time.monotonic() + 8.0
        while time.monotonic() < end and not result:
            try:
                frame = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == 0x03:
                sid, cid, n = struct.unpack_from("<III", frame, 1)
                result = {"call": cid, "encoding": frame[13:13 + n].decode(), "payload": json.loads(frame[13 + n:])}
            elif isinstance(frame, str):
                data = json.loads(frame)
                self.texts.append(data)
                if data.get("op") == "serviceCallFailure":
                    result = {"failure": data.get("message")}
            else:
                self._handle(frame)
        return result

    def server_info_services(self):
        return [s for t in self.texts if t.get("op") == "advertiseServices" for s in t["services"]]

    def close(self):
        self.ws.__exit__(None, None, None)
