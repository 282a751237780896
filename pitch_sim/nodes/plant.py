"""Plant node: the ROS shell over the pitch axis I·θ'' + c·θ' + k·θ = u.

The named parts, each in its own module:

* ``sim.plant.PlantSimulation`` (ROS-free): x_n = [θ_n, q_n], t_n, input(t_n), the step
  function ``Stepper.step`` (the offline engine's), duration, control period;
* ``command_gate.CommandGate`` (ROS-free): validation, limits, timeout policy, counters;
* ``command_mux.CommandMux`` (ROS-free): the command inputs (``command_inputs``: topics by
  priority, with timeouts; blocked by ``allowed_controllers``) and which state a lockstep
  answer belongs to; ``command_inputs.CommandInputs`` wires them to subscriptions;
* ``lockstep.Lockstep`` / ``realtime.RealTime``: when a step happens and with which command;
* ``plant_diagnostics``: latency statistics and the /diagnostics message.

This node declares the parameters, owns the publishers, subscription and services, waits
for the loop to be wired (start gate) and watches the graph (several command publishers,
``allowed_controllers``). State n carries effort = u_{n−1} (0 for n = 0), the applied moment.
With the sensor model on (``core.sensor``) ``pitch/state`` is the measurement and the true
state goes out on ``pitch/truth`` with the same stamp, published first. Whether ``pitch/truth``
exists is decided at start-up: a plant started with an ideal sensor refuses a live change that
would turn the sensor on (``sim.plant.ideal_sensor_kept``); one started with it on keeps
publishing the truth, also while its live noises are set to 0. Stepping starts
once ``command_publishers`` publishers on the inputs and ``state_subscribers``
subscribers on ``pitch/state`` (or ``pitch/sample``) are matched and stayed so for ``start_settle`` s, or after
``start_timeout``. With ``control_period`` m > 1 the state of every control instant is also
published on ``pitch/sample``: the controller's input (remap ``pitch/state:=pitch/sample``).

Delivery: in lockstep a ``topics.AckPacer`` keeps the state, sample and clock writers from
overwriting a sample a subscriber has not acknowledged (the loop waits for the slowest one
instead). After a finite ``duration`` the node is ``done()`` unless ``stay_up``: ``close``
waits until every subscriber acknowledged what was published and the process exits 0; on
SIGINT/SIGTERM ``close`` waits at most INTERRUPT_ACK_TIMEOUT s.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool, Trigger

from ..core import parameters
from ..base.validation import ParameterError
from ..core.delayed_loop import PLANT_PARAMETERS, instability
from ..sim.command_gate import CommandGate
from ..sim.command_mux import CommandMux
from ..sim.plant import PlantSimulation, ideal_sensor_kept
from . import topics
from .command_inputs import CommandInputs
from .display_copy import DisplayCopy
from .lockstep import Lockstep
from .plant_diagnostics import LatencyStats, diagnostic_array, status_name
from .realtime import RealTime
from .ros_params import Announcement, LoopPeers, ParameterSet, params_files
from .spin import spin_node
from .wire import StateWriter, clock_bytes

#: Time [s] the start condition must hold before the first state goes out. The plant sees only
#: its own side of each match; the subscriber's side (its reader matching our writer) may lag,
#: and a state sent before it would only be repaired at the next DDS heartbeat (3 s).
START_SETTLE = 0.3
#: Period [s] of the start-condition check while waiting to start: each check is an executor
#: turn, so a plant waiting for its controller cost 2.1 % of a core at 50 ms and 6.4 % at 10 ms
#: here (its CPU in /proc/PID/stat over 10 s), and it starts at most one period after the
#: condition settled.
START_POLL = 0.05
#: Period [s] of the graph checks; diagnostics go out every DIAGNOSTICS_EVERY of them (1 Hz).
HOUSEKEEPING = 0.25
DIAGNOSTICS_EVERY = 4
#: Longest wait [s] for acknowledgements when stopped by a signal (ros2 launch escalates after 5 s).
INTERRUPT_ACK_TIMEOUT = 2.0


class Plant(Node):
    """The simulated pitch axis and owner of simulation time."""

    def __init__(self, start_settle=START_SETTLE, **kwargs):
        super().__init__("plant", **kwargs)
        self.sim = None
        self.mux = None
        self.controller = None
        self.timing = None
        self.published_ns = 0  # system-clock publish time of the newest state
        self.announcement = Announcement(self, params_files(kwargs))
        self.params = ParameterSet(self, parameters.PLANT, self._apply, self.announcement.publish)
        self.gate = CommandGate(self.params.values)
        self.latency = LatencyStats()
        self.started = self.finished = False
        self.finished_mono = None
        self.start_settle = start_settle
        self.start_mono = self._run_mono = time.monotonic()
        self._ready_since = None
        self._run_wall = None
        self._housekeeping_n = 0

        depth = self.params["qos_depth"]
        out = topics.writer_qos(depth)
        template = topics.state_message()
        self._wire = StateWriter(template)  # states and /clock are published serialized (nodes/wire.py)
        self._truth = None  # the newest true state (bytes) when pitch/truth is published
        self.state_pub = self.create_publisher(type(template), topics.STATE, out)
        self.sample_pub = (self.create_publisher(type(template), topics.SAMPLE, out)
                           if self.sim.control_period > 1 else None)
        self.truth_pub = (self.create_publisher(type(template), topics.TRUTH, out)
                          if self.sim.flight is not None and self.sim.flight.sensor is not None else None)
        self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, out) if self.params["publish_clock"] else None
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                             topics.writer_qos(topics.DIAGNOSTICS_HISTORY))
        self.display = DisplayCopy(self, type(template), self.truth_pub is not None)
        self._command = 0.0
        self.pacer = (topics.AckPacer([self.state_pub, self.sample_pub, self.truth_pub, self.clock_pub],
                                      self.params["qos_depth"])
                      if self.params["mode"] == "lockstep" else None)
        self.create_service(Trigger, topics.RESET, self._on_reset)
        self.create_service(SetBool, topics.PAUSE, self._on_pause)
        self.timing = (RealTime if self.params["mode"] == "realtime" else Lockstep)(self)
        self.inputs = CommandInputs(self, self.mux, self.timing.on_command, topics.qos(depth), self.gate.counts)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(HOUSEKEEPING, self._housekeeping, clock=steady)
        self._start_timer = self.create_timer(START_POLL, self._try_start, clock=steady)
        self.announcement.publish(dict(self.params.values))
        self.controller = LoopPeers(self, "pd_controller", self._controller_announced)
        self.get_logger().info(
            f"plant ready: mode={self.params['mode']}, dt={self.params['dt']} s, "
            f"control_period={self.sim.control_period}, inputs {', '.join(i.topic for i in self.mux)}, "
            f"waiting for {self.params['command_publishers']} command publisher(s) and {self.params['state_subscribers']} state subscriber(s)")

    # parameters ------------------------------------------------------------------------------
    def _apply(self, values, changed):
        """Validate a full candidate set of values, then switch to it (all or nothing)."""
        if self.sim is None:
            self.sim = PlantSimulation(values)
            self.mux = CommandMux(values["command_inputs"], values["command_timeout"], values["qos_depth"])
            return
        if self.truth_pub is None:  # no pitch/truth: the sensor stays ideal (sensor.* at start-up)
            ideal_sensor_kept(values, changed)
        controller = self.controller.values if self.controller is not None else None
        if controller is not None and changed & set(PLANT_PARAMETERS):  # (with the delays and the lag)
            why = instability(values, controller, self.sim.control_period)
            if why and not values["allow_unstable"]:
                name = sorted(changed & set(PLANT_PARAMETERS))[0]
                raise ParameterError(name, values[name], f"{why} (set allow_unstable:=true to allow it)")
            if why:
                self.get_logger().warning(f"allow_unstable: {why}")
        self.sim.configure(values, changed)
        self.gate.configure(values)
        self.mux.configure(values["command_timeout"])
        self.timing.configure(changed)

    def _controller_announced(self, controller):
        """pd_controller's gains arrived (or changed): warn when the loop is unstable with them."""
        why = instability(self.params.values, controller, self.sim.control_period)
        if why:
            self.get_logger().warning(f"with pd_controller's gains {why}")

    # stepping --------------------------------------------------------------------------------
    def publish_state(self, again=False):
        """Publish /clock and the current state (and sample at a control instant); ``again``: the
        same state once more for a controller whose answer was lost (lockstep's re-sent first
        state), without /clock and pitch/truth, which have it already (one of each a step)."""
        sim = self.sim
        t_ns = topics.to_nanoseconds(sim.t)
        if self.clock_pub is not None and not again:  # every step, also before a subscriber: its history is the log's clock
            self.clock_pub.publish(clock_bytes(t_ns))
        theta, q = sim.measured
        state = self._wire.state(t_ns, theta, q, sim.last_moment)
        self.published_ns = time.time_ns()
        if self.truth_pub is not None and not again:
            self._truth = self._wire.state(t_ns, sim.theta, sim.q, sim.last_moment)
            self.truth_pub.publish(self._truth)
        self.state_pub.publish(state)
        self.display.offer(state, self._truth, self._command)
        if self.sample_pub is not None and sim.control_instant():
            self.sample_pub.publish(state)
        if self.pacer is not None:
            timeouts = self.pacer.timeouts
            self.pacer.published()
            if self.pacer.timeouts != timeouts:
                self.get_logger().warning(
                    f"a subscriber of {', '.join(self.pacer.pending)} acknowledged nothing for "
                    f"{self.pacer.timeout:g} s at t={sim.t:.6g} s; going on (it may miss states)")

    def state_delivered(self):
        """True when every subscriber of the controller's input (pitch/sample at control_period
        > 1, else pitch/state) acknowledged what was published (no wait)."""
        pub = self.sample_pub if self.sample_pub is not None else self.state_pub
        return pub.wait_for_all_acked(Duration(nanoseconds=0))

    def step(self, moment):
        """Integrate one step with ``moment`` (+ input) held and publish the new state.

        Returns False when the run's duration is reached (the run is then finished)."""
        self.sim.step(moment)
        self._command = moment
        self.publish_state()
        if self.sim.finished:
            self._finish()
            return False
        return True

    def _finish(self):
        self._run_wall = time.monotonic() - self._run_mono
        self.finished = True
        self.finished_mono = time.monotonic()
        self.timing.finish()
        c = self.gate.counts
        linger = self.params.values["linger"]
        stays = (" (stay_up: staying up)" if self.params.values["stay_up"] else
                 f"; staying {linger:g} s for a late subscriber (linger; Ctrl-C ends it)" if linger > 0 else "")
        self.get_logger().info(f"finished at t={self.sim.t:.6g} s after {self.sim.steps} steps "
                               f"(timeouts {c['timeouts']}, rejected {c['rejected']}){stays}")
        self._publish_diagnostics()

    def done(self):
        """True once a finite run is finished, ``linger`` s have passed since and ``stay_up`` is
        false: the process may end."""
        values = self.params.values
        return (self.finished and not values["stay_up"]
                and time.monotonic() - self.finished_mono >= values["linger"])

    def close(self, interrupted=False):
        """Before the process ends: wait until every subscriber acknowledged what was published."""
        publishers = [self.state_pub, self.sample_pub, self.truth_pub, self.clock_pub, self.diag_pub]
        timeout = INTERRUPT_ACK_TIMEOUT if interrupted else topics.ACK_TIMEOUT
        pending = topics.wait_acknowledged([p for p in publishers if p is not None], timeout)
        if pending:
            self.get_logger().warning(f"exiting after {timeout:g} s with {', '.join(pending)} "
                                      f"not acknowledged by every subscriber")
        elif self.finished and not interrupted:
            self.get_logger().info(f"every subscriber acknowledged the {self.sim.steps + 1} states; exiting "
                                   f"(stay_up:=true keeps the plant up)")

    # start -----------------------------------------------------------------------------------
    def state_subscriptions(self):
        """Subscribers of pitch/state plus pitch/sample (a controller at control_period > 1); an
        observer of pitch/truth also subscribes pitch/state to be counted (the recorder, the
        collector of pitch-sim run), and gets the truth's first states from its writer's history.
        Only reliable subscribers of the loop count (``topics.loop_subscribers``): live_view is never
        waited for."""
        return sum(topics.loop_subscribers(self, p) for p in (self.state_pub, self.sample_pub) if p is not None)

    def _try_start(self):
        pubs = self.inputs.publisher_count()
        subs = self.state_subscriptions()
        ready = pubs >= self.params["command_publishers"] and subs >= self.params["state_subscribers"]
        now = time.monotonic()
        self._ready_since = (self._ready_since or now) if ready else None
        settled = ready and now - self._ready_since >= self.start_settle
        if not settled and now - self.start_mono < self.params["start_timeout"]:
            return
        self.destroy_timer(self._start_timer)
        if not ready:
            self.get_logger().warning(
                f"start_timeout {self.params['start_timeout']} s passed with {pubs} command publisher(s) "
                f"and {subs} state subscriber(s) matched; starting anyway")
        self.started = True
        self._run_mono = time.monotonic()
        self._check_graph()
        self.get_logger().info(f"starting: {pubs} command publisher(s), {subs} state subscriber(s)")
        self.timing.start()

    # services --------------------------------------------------------------------------------
    def _on_reset(self, request, response):
        self.sim.reset()
        self.gate.reset()
        self.gate.counts["resets"] += 1
        if self.finished:
            self.finished = False
            self._run_wall = None
            self._run_mono = time.monotonic()
        if self.started:
            self.timing.reset()
        response.success = True
        response.message = "reset to t = 0"
        self.get_logger().info(f"reset to θ={self.sim.theta} rad, q={self.sim.q} rad/s, t=0")
        return response

    def _on_pause(self, request, response):
        pause = bool(request.data)
        response.success = True
        if pause == self.timing.paused:
            response.message = "already paused" if pause else "already running"
            return response
        self.timing.pause(pause)
        response.message = f"{'paused' if pause else 'running'} at t = {self.sim.t:.6g} s"
        self.get_logger().info(response.message)
        return response

    # graph and diagnostics -------------------------------------------------------------------
    def _housekeeping(self):
        self._check_graph()
        self._housekeeping_n += 1
        if self._housekeeping_n % DIAGNOSTICS_EVERY == 0:
            self._publish_diagnostics()

    def _check_graph(self):
        """Per input: several publishers, publishers not in allowed_controllers."""
        self.inputs.check_graph([a for a in self.params.values["allowed_controllers"] if a])

    def diagnostics(self):
        """The plant's counters and mode as {key: value}."""
        p50, p99 = self.latency.percentiles()
        if not self.started:
            mode = "starting"
        elif self.finished:
            mode = "finished"
        elif self.timing.paused:
            mode = "paused"
        else:
            mode = self.timing.mode
        c, m = self.gate.counts, self.mux.counts
        return {
            "mode": mode, "t": self.sim.t, "steps": self.sim.steps,
            "overruns": c["overruns"], "late_steps": c["late_steps"],
            "commands_rejected": c["rejected"], "commands_over_limit": c["over_limit"],
            "commands_stale": c["stale"], "commands_unexpected": c["unexpected"],
            "commands_blocked": m["blocked"], "commands_overridden": m["overridden"],
            "commands_lost": c["commands_lost"], "commands_late": c["commands_late"],
            "steps_without_command": c["steps_without_command"],
            "command_timeouts": c["timeouts"], "states_resent": c["resent"],
            "command_publishers": self.inputs.publisher_count(),
            "command_input": self.timing.input_topic(),
            "state_subscribers": self.state_subscriptions(),
            "blocked_publishers": self.mux.blocked(), "resets": c["resets"],
            "control_period": self.sim.control_period,
            "wall_time": self._run_wall if self._run_wall is not None else time.monotonic() - self._run_mono,
            "sim_minus_wall": self.timing.diagnostics().get("sim_minus_wall", 0.0),
            "latency_p50": p50, "latency_p99": p99,
            "ack_waits": self.pacer.waits if self.pacer else 0,
            "ack_timeouts": self.pacer.timeouts if self.pacer else 0,
        }

    def _publish_diagnostics(self):
        values = self.diagnostics()
        problems = [f"{n} publishers on {topic}" for topic, n in self.inputs.several()]
        if values["blocked_publishers"]:
            problems.append(f"not allowed: {values['blocked_publishers']}")
        self.diag_pub.publish(diagnostic_array(status_name(self.get_fully_qualified_name()), values, problems,
                                               self.get_clock().now().to_msg()))


def main(args=None):
    """``ros2 run pitch_sim plant [--ros-args ...]``."""
    return spin_node(Plant, "plant", args, parameters.PLANT, __doc__.split("\n\n")[0])


if __name__ == "__main__":
    raise SystemExit(main())
