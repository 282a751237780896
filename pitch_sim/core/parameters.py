"""The parameter tables of the nodes: names, defaults, units, ranges.

One source of truth, ROS-free: the nodes declare their ROS parameters from these tables
(descriptors with ranges), ``--help`` prints them, and ``scenario`` reads the plant's and
controller's names from YAML files written in the ROS 2 ``--params-file`` layout, so one file
drives ``ros2 run`` and the offline engine.
"""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One node parameter. ``low``/``high`` bound numeric values; ``choices`` bound strings."""

    name: str
    default: object
    unit: str
    description: str
    low: float = -math.inf
    high: float = math.inf
    choices: tuple = ()
    live: bool = True

    def describe(self):
        """Human text for the ROS ParameterDescriptor: description, unit, rule."""
        rule = ""
        if self.choices:
            rule = f" One of: {', '.join(self.choices)}."
        elif self.low != -math.inf or self.high != math.inf:
            rule = f" Range [{self.low:g}, {self.high:g}]."
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}.{rule}"

    def range_text(self):
        """'[low, high]' for a refusal: whole-valued bounds exactly ([0, 9007199254740992], not
        9.0072e+15, which would not tell 2^53 from 2^53 + 1), others as %g."""
        def shown(x):
            return str(x) if isinstance(x, int) and not isinstance(x, bool) else f"{x:g}"
        return f"[{shown(self.low)}, {shown(self.high)}]"

    def help_line(self):
        """One line of ``--help``: name := default, description, unit, rule, live or start-up only."""
        default = self.default
        if isinstance(default, bool):
            default = str(default).lower()
        elif isinstance(default, float) and math.isinf(default):
            default = ".inf"
        elif isinstance(default, (list, str)):
            default = repr(default)
        when = "live" if self.live else "start-up only"
        return f"  {self.name}:={default}\n      {self.describe()} ({when})"


INPUT_TYPES = ("none", "step", "pulse", "doublet", "sine", "chirp")

PLANT = (
    Param("inertia", 1.0, "kg·m²", "Moment of inertia I_yy about the pitch axis", 1e-9, 1e9),
    Param("damping", 0.5, "N·m·s/rad", "Damping coefficient c (negative only with allow_unstable)", -1e9, 1e9),
    Param("stiffness", 2.0, "N·m/rad", "Aerodynamic stiffness k (negative only with allow_unstable)", -1e9, 1e9),
    Param("allow_unstable", False, "", "Accept c < 0 or k < 0 (unstable airframe), and a live change of the "
          "plant that makes the loop with the announced pd_controller unstable"),
    Param("dt", 0.001, "s", "RK4 integration step", 1e-7, 1.0),
    Param("theta0", 0.0, "rad", "Initial pitch angle θ(0)", -1e3, 1e3),
    Param("q0", 0.0, "rad/s", "Initial pitch rate q(0)", -1e3, 1e3),
    Param("input.type", "none", "", "Input moment profile added to the command", choices=INPUT_TYPES),
    Param("input.time", 2.0, "s", "Input start time", 0.0, 1e9),
    Param("input.magnitude", 1.0, "N·m", "Input magnitude U0", -1e9, 1e9),
    Param("input.width", 0.5, "s", "Pulse width / doublet half-width", 1e-9, 1e9),
    Param("input.frequency", 1.0, "Hz", "Sine frequency / chirp start frequency", 0.0, 1e6),
    Param("input.frequency_end", 2.0, "Hz", "Chirp end frequency", 0.0, 1e6),
    Param("input.duration", 10.0, "s", "Chirp duration", 1e-9, 1e9),
    Param("control_period", 1, "", "Plant steps per controller update; the command is held in between "
          "(at m > 1 the control instants' states also go to pitch/sample)", 1, 1000000, live=False),
    Param("duration", 0.0, "s", "Simulated time to run, 0 = until stopped", 0.0, 1e9),
    Param("mode", "lockstep", "", "lockstep: wait for each command; realtime: fixed wall-clock schedule",
          choices=("lockstep", "realtime"), live=False),
    Param("real_time_factor", 0.0, "", "Sim seconds per wall second; 0 = as fast as possible in lockstep, 1 in realtime", 0.0, 1e6),
    Param("command_timeout", 1.0, "s", "Wall time to wait for a command before applying the timeout policy", 1e-6, 1e6),
    Param("timeout_policy", "hold", "", "Moment used when no command arrives in time", choices=("hold", "zero")),
    Param("moment_limit", math.inf, "N·m", "Largest accepted |command|", 1e-12, math.inf),
    Param("limit_policy", "refuse", "", "What to do with a command over moment_limit", choices=("refuse", "clamp")),
    Param("seed", 0, "", "Seed of every random sequence (sensor noise, bias walk, gusts): each value is a "
          "function of (seed, step index) only", 0, 2 ** 53, live=False),
    Param("sensor.theta_noise", 0.0, "rad", "Standard deviation of the white noise on the published θ, per "
          "sample", 0.0, 1e3),
    Param("sensor.q_noise", 0.0, "rad/s", "Standard deviation of the white noise on the published q (gyro), per "
          "sample", 0.0, 1e3),
    Param("sensor.q_bias", 0.0, "rad/s", "Gyro bias added to the published q at t = 0", -1e3, 1e3, live=False),
    Param("sensor.q_bias_walk", 0.0, "rad/s/√s", "Random walk of the gyro bias: its standard deviation grows "
          "as this × √t", 0.0, 1e3, live=False),
    Param("sensor.quantization", 0.0, "rad, rad/s", "Resolution of the published θ and q (0 = none)", 0.0, 1e3),
    Param("sensor.delay_steps", 0, "steps", "The state published at step n is the measurement of step n − d",
          0, 100000, live=False),
    Param("actuator.delay_steps", 0, "steps", "The command answering the state of step n acts over "
          "[t_(n+d), t_(n+d+1))", 0, 100000, live=False),
    Param("actuator.time_constant", 0.0, "s", "First-order lag of the actuator (0 = none)", 0.0, 1e3),
    Param("actuator.rate_limit", math.inf, "N·m/s", "Largest rate of change of the applied moment", 1e-12, math.inf),
    Param("air.gust_intensity", 0.0, "m/s", "RMS vertical gust σ_w of the Dryden turbulence (0 = calm air)",
          0.0, 1e3, live=False),
    Param("air.gust_length", 533.4, "m", "Dryden scale length L_w (MIL-HDBK-1797: 533.4 m = 1750 ft above "
          "2000 ft; the height below)", 1e-3, 1e6, live=False),
    Param("air.airspeed", 20.0, "m/s", "True airspeed V of the Dryden spectrum", 1e-3, 1e4, live=False),
    Param("air.gust_moment", 0.1, "N·m/(m/s)", "Pitching moment per unit vertical gust M_w", -1e6, 1e6),
    Param("air.moment_noise", 0.0, "N·m", "Standard deviation of a white disturbance moment, per step", 0.0, 1e6),
    Param("command_publishers", 1, "", "Command publishers to wait for before stepping (0 = open loop)", 0, 100, live=False),
    Param("state_subscribers", 1, "", "pitch/state (and pitch/sample) subscribers to wait for before stepping", 0, 100, live=False),
    Param("start_timeout", 10.0, "s", "Wall time to wait for those before starting anyway (.inf: wait until they are there)",
          0.0, math.inf, live=False),
    Param("stay_up", False, "", "Keep running after a finite duration (pitch/reset starts the run again); "
          "false: exit once every subscriber acknowledged the last state and linger passed"),
    Param("linger", 5.0, "s", "After a finite run, stay this long for a late subscriber: a recorder started "
          "after the run still receives every message from the writers' history (launch and pitch-sim run "
          "set 0)", 0.0, 3600.0),
    Param("command_inputs", ["pitch/moment"], "", "Command input topics, highest priority first; "
          "TOPIC@TIMEOUT_S gives one its own timeout (else command_timeout)", live=False),
    Param("allowed_controllers", [""], "", "Node names whose commands are accepted on every input; [''] = any"),
    Param("publish_clock", True, "", "Publish /clock (the plant owns simulation time)", live=False),
    Param("qos_depth", 100000, "messages", "Keep-last depth of the reliable topics: the backlog a slow subscriber "
          "may fall behind; in lockstep the plant waits for acknowledgements rather than overwrite an "
          "unacknowledged state", 1, 1000000, live=False),
)

CONTROLLER = (
    Param("kp", 4.0, "N·m/rad", "Proportional gain Kp", -1e9, 1e9),
    Param("kd", 1.0, "N·m·s/rad", "Derivative gain Kd (on the measured rate q)", -1e9, 1e9),
    Param("theta_ref", 0.0, "rad", "Reference pitch angle θ_ref (initial; pitch/reference overrides)", -1e3, 1e3),
    Param("moment_limit", math.inf, "N·m", "Output saturation |u| ≤ limit", 1e-12, math.inf),
    Param("feedforward_stiffness", 0.0, "N·m/rad", "Feed-forward k_ff·θ_ref; set to k to remove the PD offset", -1e9, 1e9),
    Param("ki", 0.0, "N·m/(rad·s)", "Integral gain Ki (0 = plain PD)", 0.0, 1e9),
    Param("integral_limit", math.inf, "N·m", "Anti-windup bound on |Ki·∫e dt|", 1e-12, math.inf),
    Param("allow_unstable", False, "", "Accept a live gain change that makes the loop with the announced plant "
          "unstable (refused otherwise, with the spectral radius)"),
    Param("qos_depth", 100000, "messages", "Keep-last depth of the reliable topics: the backlog a slow subscriber "
          "may fall behind; the controller waits for acknowledgements rather than overwrite an "
          "unacknowledged command", 1, 1000000, live=False),
)

RECORDER_TOPICS = ["pitch/state", "pitch/truth", "pitch/moment", "pitch/reference", "pitch/parameters", "/clock", "/diagnostics"]
COMPRESSIONS = ("zstd", "lz4", "none")
#: Largest ``chunk_size`` of the recorder [bytes] (a log reader accepts chunks up to 4× this).
CHUNK_SIZE_MAX = 1 << 26
IF_EXISTS = ("error", "suffix")

RECORDER = (
    Param("topics", RECORDER_TOPICS, "", "Topics to record (relative names resolve in the node's namespace)",
          live=False),
    Param("output", "", "", "Output .mcap path; '' = pitch_sim_<UTC time>.mcap in the working folder", live=False),
    Param("if_exists", "error", "", "When the output exists: error (exit 2, file untouched), or suffix "
          "(write name_1.mcap, ...)", choices=IF_EXISTS, live=False),
    Param("flush_interval", 1.0, "s", "Write the open chunk and flush the file this often (a SIGKILL loses at "
          "most this)", 0.01, 3600.0, live=False),
    Param("compression", "zstd", "", "Chunk compression", choices=COMPRESSIONS, live=False),
    Param("chunk_size", 1 << 20, "bytes", "Uncompressed chunk size that closes a chunk", 1024, CHUNK_SIZE_MAX,
          live=False),
    Param("qos_depth", 100000, "messages", "Keep-last depth of the reliable subscriptions: the backlog the "
          "recorder may fall behind a fast (lockstep) loop without losing messages", 1, 10000000, live=False),
    Param("discovery_period", 0.2, "s", "How often to look for the topics in the ROS graph", 0.01, 60.0, live=False),
    Param("scenario", "", "", "Scenario parameters file stored in the log's 'pitch_sim' metadata record (used "
          "by pitch-sim analyze; its dt labels the states' steps); '' = none", live=False),
    Param("wait_for_publishers", [""], "", "Topics that must have a publisher before gate_topic is subscribed "
          "(a plant that waits for its state subscribers then starts only when these are recorded)", live=False),
    Param("gate_topic", "pitch/state", "", "Topic subscribed last, after wait_for_publishers", live=False),
    Param("gate_timeout", 10.0, "s", "Subscribe to gate_topic after this long anyway", 0.0, 3600.0, live=False),
    Param("drain_idle", 0.25, "s", "On SIGINT/SIGTERM keep recording until no message sent before the signal "
          "came for this long: 25 heartbeat periods of the shipped Fast DDS profile (10 ms), so a sample "
          "the transport dropped is repaired before the file closes (a publisher on Fast DDS's default 3 s "
          "heartbeat needs more)", 0.0, 600.0, live=False),
)

REPLAY = (
    Param("path", "", "", "MCAP log to replay", live=False),
    Param("rate", 1.0, "", "Playback rate factor (2 = twice as fast)", 1e-3, 1e3, live=False),
    Param("loop", False, "", "Start again at the end", live=False),
    Param("start_offset", 0.0, "s", "Skip this much of the log's start", 0.0, 1e9, live=False),
    Param("topics", [""], "", "Topics to replay; [''] = all", live=False),
    Param("remap", [""], "", "Topic remaps 'from:=to' applied when publishing", live=False),
    Param("publish_clock", True, "", "Replay the log's /clock (when recorded and selected)", live=False),
    Param("wait_for_subscribers", 0, "", "Wait until every replayed topic has this many subscribers (at most "
          "10 s)", 0, 1000, live=False),
)

LIVE_VIEW_TOPICS = ["pitch/state", "pitch/truth", "pitch/moment", "pitch/reference", "pitch/parameters",
                    "/diagnostics", "/clock"]

#: Rate [Hz, wall clock] of the plant's display copy (``nodes.display_copy``), which live_view serves
#: when it watches a lockstep loop (its default, ``pitch-sim run --live``, the launch's
#: ``live_rate:=auto``): an as-fast-as-possible run is shown to the eye, not read message by message,
#: so watching it does not slow it; at real time every message is served.
LOCKSTEP_VIEW_RATE = 60.0

LIVE_VIEW = (
    Param("topics", LIVE_VIEW_TOPICS, "", "Topics served (relative names resolve in the node's namespace)",
          live=False),
    Param("host", "127.0.0.1", "", "Address the WebSocket server listens on (0.0.0.0: every interface)",
          live=False),
    Param("port", 8765, "", "TCP port of the Foxglove WebSocket server (0: any free port, printed)", 0, 65535,
          live=False),
    Param("decimation", 1, "", "Serve every k-th message of pitch/state, pitch/truth, pitch/moment and /clock "
          "(the others all); the served rate is printed", 1, 100000, live=False),
    Param("reliability", "reliable", "", "reliable: lossless, as foxglove_bridge subscribes to reliable "
          "publishers (acknowledged by the DDS layer on receipt, so a busy viewer does not slow the loop); "
          "best_effort: never acknowledged, so even a stopped viewer process cannot pace a lockstep plant, "
          "but a starved one loses messages (counted)", choices=("reliable", "best_effort"), live=False),
    Param("qos_depth", 10000, "messages", "Keep-last depth of the subscriptions", 1, 1000000, live=False),
    Param("max_rate", -1.0, "Hz", "0: every message. Above 0: pitch/state, pitch/truth and pitch/moment served "
          f"from the plant's display copy (pitch/view/*, at most {LOCKSTEP_VIEW_RATE:g} Hz of wall time), at most "
          "this often, and "
          "/clock not, so watching an as-fast-as-possible lockstep loop costs it nothing measurable. -1 (auto): "
          "the display copy while the plant announces lockstep, every message in realtime", -1.0, 1000.0,
          live=False),
    Param("nodes", ["plant", "pd_controller"], "", "Nodes whose live parameters the viewer offers (relative "
          "names resolve in the namespace), set through their own validation", live=False),
)


def defaults(table):
    """{name: default} of a table."""
    return {p.name: p.default for p in table}


#: Longest wall time [s] of one paced step, Δt / real_time_factor (``check_pacing``).
MAX_STEP_WALL = 10.0


def check_pacing(dt, factor, name="real_time_factor"):
    """ParameterError naming ``name`` when a step of ``dt`` [s] paced at ``factor`` (sim seconds
    per wall second; 0: as fast as possible in lockstep, real time in realtime mode) would take
    more than MAX_STEP_WALL of wall time: its timer period would not fit (1e-14: 1e11 s, past
    rclpy's 64-bit nanoseconds) or the loop would look stalled (pitch-sim run gives up a loop
    without a new state for 30 s)."""
    from ..base.validation import ParameterError

    if factor > 0 and dt / factor > MAX_STEP_WALL:
        raise ParameterError(name, factor, f"with dt={dt:g} s makes a step take {dt / factor:.3g} s of wall time; "
                             f"a step's wall time dt / factor must be at most {MAX_STEP_WALL:g} s (a factor ≥ "
                             f"{dt / MAX_STEP_WALL:g}, or 0: as fast as possible)")
