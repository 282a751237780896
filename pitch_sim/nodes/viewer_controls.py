"""What live_view offers a Foxglove client beyond the topics: the loop's live parameters (the
protocol's parameters capability) and its pitch/reset and pitch/pause services (the services
capability), each through the loop nodes' own ROS interfaces.

Parameters are named ``/plant.damping``, ``/pd_controller.kp``, …: the live ones of each node's
table, their values from the nodes' ``pitch/parameters`` announcements (updated as they change);
a value set in the viewer goes to that node's ``set_parameters`` service — the same validation
as ``ros2 param set`` — and a refusal comes back as a status message with the node's reason.
The services take JSON requests (``{}``, ``{"data": true}``) and answer ``{"success", "message"}``.
The server's callbacks run on its own threads; a ROS call from there waits on an event that the
node's executor sets when the answer comes.
"""

import json
import threading

from ..core import parameters
from . import topics

#: Wall time [s] a parameter set or service call through ROS may take.
CALL_TIMEOUT = 3.0


class ViewerControls:
    """The parameters and services of ``nodes`` (fully qualified names) for a Foxglove server;
    ``server`` is set once the server runs (module doc)."""

    def __init__(self, node, nodes):
        from std_msgs.msg import String

        self.node, self.nodes, self.server = node, list(nodes), None
        self.offered = {}  # '/plant.kp' -> value, from the announcements
        self.plant_mode = None  # the plant's announced mode (live_view's max_rate -1 follows it)
        self._ros_clients = {}
        node.create_subscription(String, topics.PARAMETERS, self._on_announcement, topics.observer_qos(10))

    def _on_announcement(self, msg):
        try:
            data = json.loads(msg.data)
        except ValueError:
            return
        node = data.get("node")
        if node not in self.nodes or not isinstance(data.get("parameters"), dict):
            return
        if node.endswith("/plant"):
            self.plant_mode = data["parameters"].get("mode")
        table = {p.name: p for p in (parameters.PLANT if node.endswith("/plant") else parameters.CONTROLLER)}
        changed = []
        for name, value in data["parameters"].items():
            p = table.get(name)
            if p is None or not p.live or isinstance(value, list):
                continue
            key = f"{node}.{name}"
            if self.offered.get(key) != value:
                self.offered[key] = value
                changed.append(key)
        if changed:
            self.server.publish_parameter_values([self._parameter(k) for k in changed])

    def _parameter(self, key):
        import foxglove
        value = self.offered.get(key)
        if isinstance(value, float) and value != value or value in (float("inf"), float("-inf")):
            value = str(value)  # (JSON has no NaN or infinity)
        return foxglove.Parameter(key, value=value)

    def get(self, names):
        """The offered parameters named (all for none)."""
        return [self._parameter(k) for k in (names or sorted(self.offered)) if k in self.offered]

    def set(self, requested):
        """Set each parameter through its node's set_parameters service; the values in effect after."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter as RclpyParameter

        for p in requested:
            node, _, name = p.name.rpartition(".")
            if node not in self.nodes:
                self.server.publish_status(f"{p.name}: not a parameter of {', '.join(self.nodes)}", _error())
                continue
            value = p.get_value()
            current = self.offered.get(p.name)
            if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)  # (a JSON number typed by the viewer keeps the declared type)
            request = SetParameters.Request(parameters=[RclpyParameter(name, value=value).to_parameter_msg()])
            result = self._call(SetParameters, f"{node}/set_parameters", request)
            if result is None:
                self.server.publish_status(f"{p.name}: {node} did not answer within {CALL_TIMEOUT:g} s", _error())
            elif not result.results[0].successful:
                self.server.publish_status(f"{p.name}: {result.results[0].reason}", _error())
            else:
                self.offered[p.name] = value
        return self.get([p.name for p in requested])

    def _call(self, srv_type, name, request):
        """Response of a ROS service call from a server thread (the executor answers it), or None."""
        client = self._ros_clients.get(name)
        if client is None:
            client = self._ros_clients[name] = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=CALL_TIMEOUT):
            return None
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        return future.result() if done.wait(CALL_TIMEOUT) else None

    def services(self):
        """The foxglove.Service list of pitch/reset and pitch/pause (resolved in the node's namespace)."""
        import foxglove
        from foxglove import MessageSchema, Schema, ServiceSchema
        from std_srvs.srv import SetBool, Trigger

        def schema(name, properties):
            data = json.dumps({"type": "object", "properties": properties}).encode()
            return MessageSchema(encoding="json", schema=Schema(name=name, encoding="jsonschema", data=data))

        reply = schema("response", {"success": {"type": "boolean"}, "message": {"type": "string"}})
        out = []
        for topic, srv, request in ((topics.RESET, Trigger, {}), (topics.PAUSE, SetBool, {"data": {"type": "boolean"}})):
            name = self.node.resolve_service_name(topic)
            out.append(foxglove.Service(name, schema=ServiceSchema(srv.__name__, request=schema("request", request),
                                                                   response=reply),
                                        handler=self._service_handler(srv, name)))
        return out

    def _service_handler(self, srv_type, name):
        def handle(request):
            body = json.loads(request.payload or b"{}") if request.payload else {}
            ros_request = srv_type.Request()
            if hasattr(ros_request, "data"):
                ros_request.data = bool(body.get("data", True))
            result = self._call(srv_type, name, ros_request)
            if result is None:
                raise RuntimeError(f"{name} did not answer within {CALL_TIMEOUT:g} s")
            return json.dumps({"success": result.success, "message": result.message}).encode()
        return handle


def _error():
    from foxglove import StatusLevel
    return StatusLevel.Error
