"""Plant node: the pitch axis I·θ'' + c·θ' + k·θ = u integrated by the core's ``Stepper.step``.

Total moment on step n: u_n = command_n + input(t_n), t_n = n·Δt (simulation time).

- lockstep: publish state n, wait for the command that answers it, integrate step n with it
  held, publish /clock and state n+1. If no command comes within ``command_timeout`` (wall
  time) the timeout policy gives the moment (hold the last accepted command, or zero).
  With ``command_publishers: 0`` (open loop) it steps without waiting.
- realtime: step on the wall-clock schedule t_k = t_0 + k·Δt/real_time_factor; a late wakeup
  integrates every missed step (counted as an overrun) instead of stretching time. The latest
  accepted command is held (zero-order hold).

State n carries effort = u_{n-1} (0 for n = 0). Stepping starts once ``command_publishers``
publishers on ``pitch/moment`` and ``state_subscribers`` subscribers on ``pitch/state`` are
matched, or after ``start_timeout``.
"""

import collections
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from .. import parameters
from ..integrator import Stepper, check_dt
from ..model import PitchPlant
from ..scenario import input_from_params
from ..validation import ParameterError
from . import topics
from .ros_params import ParameterSet
from .spin import spin_node

PHYSICS = ("inertia", "damping", "stiffness", "allow_unstable", "dt")
#: Longest time [s] the lockstep fast path keeps the executor waiting (services stay responsive).
FAST_TURN = 0.02
#: Steps of input(t) evaluated at once on the time grid.
INPUT_BLOCK = 4096
#: Time [s] the start condition must hold before the first state goes out. The plant sees only
#: its own side of each match; the subscriber's side (its reader matching our writer) may lag,
#: and a state sent before it would only be repaired at the next DDS heartbeat (3 s).
START_SETTLE = 0.3
#: Period [s] of the graph checks; diagnostics go out every DIAGNOSTICS_EVERY of them (1 Hz).
HOUSEKEEPING = 0.25
DIAGNOSTICS_EVERY = 4


class Plant(Node):
    """The simulated pitch axis and owner of simulation time."""

    def __init__(self, **kwargs):
        super().__init__("plant", **kwargs)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.stepper = None
        self.inputs = None
        self._tick = None
        self._pace = None
        self._input_block = None
        self._end = None
        self.n = 0
        self._n_base = 0
        self._t_base = 0.0
        self.params = ParameterSet(self, parameters.PLANT, self._apply)
        self._realtime = self.params["mode"] == "realtime"
        depth = self.params["qos_depth"]
        qos = topics.qos(depth)

        self.theta = self.params["theta0"]
        self.q = self.params["q0"]
        self.last_command = 0.0
        self.last_moment = 0.0
        self.counts = collections.Counter()
        self.steps = 0
        self._clock_subscribers = 0
        self._housekeeping_n = 0
        self.started = False
        self.paused = False
        self.finished = False
        self.waiting = False
        self._pending = None
        self._check_stale = False
        self._published_ns = 0
        self._published_mono = 0.0
        self._last_command_mono = None
        self._timed_out = False
        self._rt_wall0 = 0
        self._rt_k = 0
        self._rt_n0 = 0
        self.sim_minus_wall = 0.0
        self._sent = collections.deque(maxlen=64)
        self._latency = np.empty(1 << 20)
        self._latency_n = 0
        self._blocked = ""
        self._publishers_seen = 0
        self._start_mono = time.monotonic()
        self._ready_since = None
        self._run_mono = self._start_mono
        self._run_wall = None

        self._state = topics.state_message()
        self._clock_msg = ClockMsg()
        self.state_pub = self.create_publisher(type(self._state), topics.STATE, qos)
        self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos) if self.params["publish_clock"] else None
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.command_sub = self.create_subscription(Float64, topics.MOMENT, self._on_command, qos)
        self.create_service(Trigger, topics.RESET, self._on_reset)
        self.create_service(SetBool, topics.PAUSE, self._on_pause)
        self._fast = topics.FastWait(self, [self.command_sub])
        self.create_timer(HOUSEKEEPING, self._housekeeping, clock=self._steady)
        self._start_timer = self.create_timer(0.01, self._try_start, clock=self._steady)
        self._watchdog = self.create_timer(self.params["command_timeout"], self._on_timeout,
                                           clock=self._steady, autostart=False)
        self._open_loop = self.create_guard_condition(self._run_open_loop)
        self.get_logger().info(
            f"plant ready: mode={self.params['mode']}, dt={self.params['dt']} s, "
            f"waiting for {self.params['command_publishers']} command publisher(s) and "
            f"{self.params['state_subscribers']} state subscriber(s)")

    # Parameters ----------------------------------------------------------------------------

    def _apply(self, values, changed):
        """Validate a full candidate set of values, then switch to it (all or nothing)."""
        stepper, inputs = self.stepper, self.inputs
        if self.stepper is None or changed & set(PHYSICS):
            plant = PitchPlant(values["inertia"], values["damping"], values["stiffness"],
                               values["allow_unstable"])
            check_dt(plant, values["dt"])
            stepper = Stepper(plant, values["dt"])
        if self.inputs is None or any(name.startswith("input.") for name in changed):
            inputs = input_from_params(values)
        if values["moment_limit"] <= 0:
            raise ParameterError("moment_limit", values["moment_limit"], "must be > 0")
        if self.stepper is not None:
            if "dt" in changed:
                self._t_base = self.sim_time()
                self._n_base = self.n
                self._rt_rebase()
            if "command_timeout" in changed:
                self._set_watchdog_period(values["command_timeout"])
            if "real_time_factor" in changed:
                self._rt_rebase()
        if self.stepper is not None and (inputs is not self.inputs or stepper is not self.stepper):
            self._input_block = None
        self.stepper, self.inputs = stepper, inputs
        self._end = self._end_step(values)
        if changed & {"dt", "real_time_factor"}:
            self._tick = self._retime(self._tick, self._on_tick)
            self._pace = self._retime(self._pace, self._on_pace)
            if getattr(self, "started", False) and not self._realtime:
                self._set_pacing(values["real_time_factor"] > 0)

    def _set_pacing(self, paced):
        """Lockstep pacing timer on (real_time_factor > 0) or off."""
        if paced and self._pace is None:
            self._pace = self.create_timer(self._rt_period(), self._on_pace, clock=self._steady)
        elif not paced and self._pace is not None:
            self.destroy_timer(self._pace)
            self._pace = None
            if self._pending is not None and not self.paused:
                command, self._pending = self._pending, None
                self._run_lockstep(command)

    def _retime(self, timer, callback):
        """Recreate a schedule timer after Δt or the real-time factor changed."""
        if timer is None:
            return None
        running = not timer.is_canceled()
        self.destroy_timer(timer)
        return self.create_timer(self._rt_period(), callback, clock=self._steady, autostart=running)

    def _set_watchdog_period(self, period):
        running = not self._watchdog.is_canceled()
        self.destroy_timer(self._watchdog)
        self._watchdog = self.create_timer(period, self._on_timeout, clock=self._steady,
                                           autostart=running)

    # Time and stepping ----------------------------------------------------------------------

    def sim_time(self):
        """Simulation time of the current state t_n [s]."""
        return self._t_base + (self.n - self._n_base) * self.stepper.dt

    def _input(self):
        """input(t_n), evaluated in blocks on the engine's time grid t = t_base + k·Δt."""
        k = self.n - self._n_base
        block = self._input_block
        if block is None or not block[0] <= k < block[0] + len(block[1]):
            ks = np.arange(k, k + INPUT_BLOCK)
            values = np.asarray(self.inputs(self._t_base + ks * self.stepper.dt), dtype=float)
            block = self._input_block = (k, values.tolist())
        return block[1][k - block[0]]

    def _end_step(self, values=None):
        """Index n of the last state of the run (None: run until stopped)."""
        duration = (values or self.params.values)["duration"]
        if duration <= 0:
            return None
        return self._n_base + int(round((duration - self._t_base) / self.stepper.dt))

    def _publish_state(self):
        t_ns = topics.to_nanoseconds(self.sim_time())
        if self._clock_subscribers:
            topics.set_stamp(self._clock_msg.clock, t_ns)
            self.clock_pub.publish(self._clock_msg)
        topics.fill_state(self._state, t_ns, self.theta, self.q, self.last_moment)
        self._published_ns = time.time_ns()
        self._published_mono = time.monotonic()
        self.state_pub.publish(self._state)

    def _step(self, command):
        """Integrate one step with u = command + input(t_n) held, then publish the new state.

        Returns False when the run's duration is reached.
        """
        u = command + self._input()
        self.theta, self.q = self.stepper.step(self.theta, self.q, u)
        self.n += 1
        self.last_moment = u
        self.steps += 1
        self._publish_state()
        if self._end is not None and self.n >= self._end:
            self._finish()
            return False
        return True

    def _finish(self):
        self._run_wall = time.monotonic() - self._run_mono
        self.finished = True
        self.waiting = False
        self._watchdog.cancel()
        if self._tick is not None:
            self._tick.cancel()
        self.get_logger().info(
            f"finished at t={self.sim_time():.6g} s after {self.steps} steps "
            f"(timeouts {self.counts['timeouts']}, rejected {self.counts['rejected']})")
        self._publish_diagnostics()

    def _policy_moment(self):
        return self.last_command if self.params.values["timeout_policy"] == "hold" else 0.0

    # Start ---------------------------------------------------------------------------------

    def _try_start(self):
        pubs = self.command_sub.get_publisher_count()
        subs = self.state_pub.get_subscription_count()
        ready = pubs >= self.params["command_publishers"] and subs >= self.params["state_subscribers"]
        now = time.monotonic()
        self._ready_since = (self._ready_since or now) if ready else None
        settled = ready and now - self._ready_since >= START_SETTLE
        if not settled and now - self._start_mono < self.params["start_timeout"]:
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
        if self._realtime:
            self._last_command_mono = time.monotonic()
            self._rt_rebase()
            self._publish_state()
            self._sent.append(self._published_ns)
            self._tick = self.create_timer(self._rt_period(), self._on_tick, clock=self._steady)
        else:
            self._rt_rebase()
            self._set_pacing(self.params["real_time_factor"] > 0)
            self._begin_state()

    def _begin_state(self):
        """Publish the current state and (closed loop) wait for its command."""
        self._publish_state()
        if self.params["command_publishers"] == 0:
            self._open_loop.trigger()
        else:
            self.waiting = True
            self._watchdog.reset()

    # Lockstep ------------------------------------------------------------------------------

    def _rt_factor(self):
        rtf = self.params.values["real_time_factor"]
        return rtf if rtf > 0 else 1.0

    def _rt_period(self):
        return self.stepper.dt / self._rt_factor()

    def _rt_rebase(self):
        self._rt_wall0 = time.monotonic_ns()
        self._rt_k = 0
        self._rt_n0 = self.n

    def _behind_schedule(self):
        """Lockstep pacing: True when the wall clock allows the next step."""
        if self.params.values["real_time_factor"] <= 0:
            return True
        target = (self.n - self._rt_n0 + 1) * self._rt_period()
        return (time.monotonic_ns() - self._rt_wall0) * 1e-9 >= target

    def _run_lockstep(self, command):
        """Step with ``command``; then keep answering commands on the fast path for one turn.

        The fast path waits on a wait set holding only the command subscription (no executor
        overhead per step) for at most FAST_TURN s, then returns to the executor so services,
        parameters and timers run; the watchdog takes over the command timeout from there.
        """
        turn_end = time.monotonic() + FAST_TURN
        while True:
            if not self._step(command) or self.params.values["command_publishers"] == 0:
                return
            self.waiting = True
            command = self._fast_wait(turn_end)
            if command is None:
                if self.waiting:
                    self._watchdog.reset()
                return

    def _fast_wait(self, turn_end):
        """The next command to step with, or None to hand back to the executor."""
        if self.params.values["real_time_factor"] > 0:
            return None
        timeout = self.params.values["command_timeout"]
        while True:
            now = time.monotonic()
            if now >= self._published_mono + timeout:
                return self._timed_out_moment()
            taken = self._fast.take(min(turn_end, self._published_mono + timeout))
            if taken is None:
                if time.monotonic() >= self._published_mono + timeout and self.context.ok():
                    continue
                return None
            value = self._accept(taken[1].data, taken[2])
            if value is not None:
                return value
            if not self.waiting:
                return None

    def _run_open_loop(self):
        """Open-loop lockstep: a burst of steps per executor turn, so services stay responsive.

        The moment is the input profile plus the latest command, if anyone sends one (ZOH).
        """
        if not self.started or self.paused or self.finished:
            return
        for _ in range(200):
            if not self._behind_schedule():
                return
            if not self._step(self.last_command):
                return
        self._open_loop.trigger()

    def _on_pace(self):
        if self.paused or self.finished:
            return
        if self.params.values["command_publishers"] == 0:
            self._run_open_loop()
        elif self._pending is not None and self._behind_schedule():
            command, self._pending = self._pending, None
            self._run_lockstep(command)

    def _timed_out_moment(self):
        self.waiting = False
        self.counts["timeouts"] += 1
        self._check_stale = True
        self.get_logger().warning(
            f"no command within {self.params['command_timeout']} s at t={self.sim_time():.6g} s; "
            f"applying policy '{self.params['timeout_policy']}'", throttle_duration_sec=5.0)
        return self._policy_moment()

    def _on_timeout(self):
        if not self.waiting or self.paused:
            self._watchdog.cancel()
            return
        self._watchdog.cancel()
        self._run_lockstep(self._timed_out_moment())

    # Commands ------------------------------------------------------------------------------

    def _on_command(self, msg, info):
        value = self._accept(msg.data, info)
        if value is not None:
            self._watchdog.cancel()
            self._run_lockstep(value)

    def _accept(self, value, info):
        """Check one command; return the moment to step with now, or None.

        Refused commands (not finite, over the limit with limit_policy refuse) answer the
        state with the timeout policy's moment. In realtime mode the command is stored
        (zero-order hold) and None returned.
        """
        if self._blocked:
            self.counts["rejected"] += 1
            return None
        if self._check_stale:
            if info["source_timestamp"] < self._published_ns:
                self.counts["stale"] += 1
                return None
            self._check_stale = False
        limit = self.params.values["moment_limit"]
        if not math.isfinite(value):
            self.counts["rejected"] += 1
            self.get_logger().warning(f"command {value} N·m refused: not finite", throttle_duration_sec=5.0)
            value = self._policy_moment()
        elif abs(value) > limit:
            self.counts["over_limit"] += 1
            if self.params.values["limit_policy"] == "clamp":
                value = math.copysign(limit, value)
                self.last_command = value
            else:
                self.counts["rejected"] += 1
                self.get_logger().warning(f"command {value} N·m refused: |u| > moment_limit {limit}",
                                          throttle_duration_sec=5.0)
                value = self._policy_moment()
        else:
            self.last_command = value
        now = time.monotonic()
        self._last_command_mono = now
        if self._realtime:
            self._record_realtime_latency(info["source_timestamp"])
            self._timed_out = False
            return None
        if not self.waiting:
            return None
        self.waiting = False
        self._record_latency(now - self._published_mono)
        if self.paused or not self._behind_schedule():
            self._pending = value
            return None
        return value

    def _record_realtime_latency(self, sent_ns):
        """Receipt time minus the publish time of the newest state published before the
        command was sent (system clock): exact while the controller keeps up, a lower bound
        when it answers a backlog (commands carry no stamp)."""
        sent = self._sent
        for i in range(len(sent) - 1, -1, -1):
            if sent[i] <= sent_ns:
                self._record_latency((time.time_ns() - sent[i]) * 1e-9)
                return

    def _record_latency(self, seconds):
        if self._latency_n < self._latency.size:
            self._latency[self._latency_n] = seconds
            self._latency_n += 1

    # Real time -----------------------------------------------------------------------------

    def _on_tick(self):
        """Real time: integrate every step that is due, then wait for commands until the next.

        Runs for at most FAST_TURN s per executor turn; step k is due at
        t_0 + k·Δt/real_time_factor on the monotonic clock, so lateness never stretches time.
        """
        turn_end = time.monotonic() + FAST_TURN
        period_ns = self.stepper.dt / self._rt_factor() * 1e9
        while not (self.paused or self.finished):
            if not self._due_steps(period_ns):
                return
            next_due = (self._rt_wall0 + (self._rt_k + 1) * period_ns) * 1e-9
            if next_due > turn_end:
                return
            while True:
                taken = self._fast.take(next_due)
                if taken is None:
                    break
                self._accept(taken[1].data, taken[2])

    def _due_steps(self, period_ns):
        """Integrate the steps due by now (ZOH of the latest command); False when finished."""
        k_target = int((time.monotonic_ns() - self._rt_wall0) / period_ns)
        missed = k_target - self._rt_k
        if missed <= 0:
            return True
        if missed > 1:
            self.counts["overruns"] += 1
            self.counts["late_steps"] += missed - 1
        if (self._last_command_mono is not None and not self._timed_out
                and self.params.values["command_publishers"] > 0
                and time.monotonic() - self._last_command_mono > self.params.values["command_timeout"]):
            self._timed_out = True
            self.counts["timeouts"] += 1
            self._sent.clear()
            self.get_logger().warning(f"no command for {self.params['command_timeout']} s; "
                                      f"applying policy '{self.params['timeout_policy']}'")
        command = self._policy_moment() if self._timed_out else self.last_command
        for _ in range(missed):
            self._rt_k += 1
            if not self._step(command):
                return False
            self._sent.append(self._published_ns)
        self.sim_minus_wall = (self._rt_k * period_ns - (time.monotonic_ns() - self._rt_wall0)) * 1e-9 * self._rt_factor()
        return True

    # Services ------------------------------------------------------------------------------

    def _on_reset(self, request, response):
        self.theta = self.params["theta0"]
        self.q = self.params["q0"]
        self.n = self._n_base = 0
        self._t_base = 0.0
        self.last_command = self.last_moment = 0.0
        self._pending = None
        self._input_block = None
        self._sent.clear()
        self.counts["resets"] += 1
        self._end = self._end_step()
        if self.finished:
            self.finished = False
            self._run_wall = None
            self._run_mono = time.monotonic()
            if self._tick is not None:
                self._tick.reset()
        self._rt_rebase()
        if self.started:
            self._check_stale = True
            if self._realtime:
                self._publish_state()
            else:
                self.waiting = False
                self._begin_state()
        response.success = True
        response.message = "reset to t = 0"
        self.get_logger().info(f"reset to θ={self.theta} rad, q={self.q} rad/s, t=0")
        return response

    def _on_pause(self, request, response):
        pause = bool(request.data)
        if pause == self.paused:
            response.success = True
            response.message = "already paused" if pause else "already running"
            return response
        self.paused = pause
        if pause:
            self._watchdog.cancel()
        else:
            self._rt_rebase()
            if not self._realtime and self.started and not self.finished:
                if self._pending is not None:
                    command, self._pending = self._pending, None
                    self._run_lockstep(command)
                elif self.params["command_publishers"] == 0:
                    self._open_loop.trigger()
                elif self.waiting:
                    self._watchdog.reset()
            self._last_command_mono = time.monotonic()
        response.success = True
        response.message = f"{'paused' if pause else 'running'} at t = {self.sim_time():.6g} s"
        self.get_logger().info(response.message)
        return response

    # Graph and diagnostics -----------------------------------------------------------------

    def _housekeeping(self):
        self._check_graph()
        self._housekeeping_n += 1
        if self._housekeeping_n % DIAGNOSTICS_EVERY == 0:
            self._publish_diagnostics()

    def _check_graph(self):
        """Clock subscribers, several command publishers, publishers not in allowed_controllers."""
        self._clock_subscribers = self.clock_pub.get_subscription_count() if self.clock_pub else 0
        count = self.command_sub.get_publisher_count()
        allowed = [a for a in self.params.values["allowed_controllers"] if a]
        if count > 1 and count != self._publishers_seen:
            names = [i.node_name for i in self.get_publishers_info_by_topic(self.command_sub.topic_name)]
            self.get_logger().warning(f"{count} publishers on {self.command_sub.topic_name}: {', '.join(names)}")
        self._publishers_seen = count
        blocked = ""
        if allowed and count:
            names = [i.node_name for i in self.get_publishers_info_by_topic(self.command_sub.topic_name)]
            intruders = sorted(set(names) - set(allowed))
            if intruders:
                blocked = ", ".join(intruders)
        if blocked != self._blocked:
            if blocked:
                self.get_logger().error(
                    f"publisher(s) not in allowed_controllers on {self.command_sub.topic_name}: "
                    f"{blocked}; refusing all commands while they are present")
            else:
                self.get_logger().info("only allowed controllers publish commands again")
        self._blocked = blocked

    def latency_percentiles(self):
        """(p50, p99) of state→command latency [s] so far, NaN without samples."""
        if not self._latency_n:
            return math.nan, math.nan
        p50, p99 = np.percentile(self._latency[:self._latency_n], (50, 99))
        return float(p50), float(p99)

    def diagnostics(self):
        """The plant's counters and mode as {key: value}."""
        p50, p99 = self.latency_percentiles()
        if not self.started:
            mode = "starting"
        elif self.finished:
            mode = "finished"
        elif self.paused:
            mode = "paused"
        else:
            mode = self.params["mode"]
        return {
            "mode": mode, "t": self.sim_time(), "steps": self.steps,
            "overruns": self.counts["overruns"], "late_steps": self.counts["late_steps"],
            "commands_rejected": self.counts["rejected"], "commands_over_limit": self.counts["over_limit"],
            "commands_stale": self.counts["stale"], "command_timeouts": self.counts["timeouts"],
            "command_publishers": self.command_sub.get_publisher_count(),
            "state_subscribers": self.state_pub.get_subscription_count(),
            "blocked_publishers": self._blocked, "resets": self.counts["resets"],
            "wall_time": self._run_wall if self._run_wall is not None else time.monotonic() - self._run_mono,
            "sim_minus_wall": self.sim_minus_wall, "latency_p50": p50, "latency_p99": p99,
        }

    def _publish_diagnostics(self):
        values = self.diagnostics()
        status = DiagnosticStatus(name=f"{self.get_name()}: pitch plant", hardware_id="pitch_sim")
        problems = []
        if values["command_publishers"] > 1:
            problems.append(f"{values['command_publishers']} publishers on {topics.MOMENT}")
        if self._blocked:
            problems.append(f"not allowed: {self._blocked}")
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = "; ".join(problems) or values["mode"]
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(args=None):
    """``ros2 run pitch_sim plant [--ros-args ...]``."""
    return spin_node(Plant, "plant", args)


if __name__ == "__main__":
    raise SystemExit(main())
