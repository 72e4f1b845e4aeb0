"""bag_play: `ros2 bag play` for users who have no rosbag2.

Replays any rosbag2 bag (sqlite3 or MCAP, metadata versions 1-9, a bag
directory or one storage file): every topic with its recorded type and timing,
publishing the recorded CDR bytes as they are (no deserialisation, so what
arrives is bit-identical to what was recorded). Options follow ros2 bag play:
--rate, --loop, --topics, --exclude-topics, --topics-regex, --exclude-regex,
--remap old:=new, --start-offset, --playback-duration, --start-paused,
--qos-profile-overrides-path, --clock (the bag's own /clock is then not
replayed), --delay (before every loop); plus --reliability/--durability as
simple QoS overrides, a discovery wait before the first message (on by
default, --no-wait-for-subscribers turns it off), --progress, and
--expect-stereo, which checks up front that the bag can feed the stereo
pipeline. At run time ~/pause, ~/resume, ~/toggle_paused, ~/play_next
(std_srvs/srv/Trigger) and ~/set_rate (grasp_fce_msgs/srv/SetRate) drive it.
Every option is also a ROS parameter (`--ros-args --params-file ...`); an
option given on the command line wins. The decisions themselves live in
bag_playback, bag_play_control, bag_play_discovery and bag_progress (pure).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import rclpy
from ament_index_python import get_resource
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from grasp_fce_robot_sim.bags.bag_errors import BagError
from grasp_fce_robot_sim.bags.bag_msgdefs import installed_type_hash
from grasp_fce_robot_sim.bags.bag_play_control import PlaybackControl
from grasp_fce_robot_sim.bags.bag_play_discovery import DiscoveryWait, GraphSnapshot
from grasp_fce_robot_sim.bags.bag_playback import (
    PlaybackClock,
    PlaybackError,
    TopicPlan,
    cdr_problem,
    compile_topic_regex,
    describe_topics,
    end_time_ns,
    missing_stereo_topics,
    parse_remaps,
    plan_topics,
    start_time_ns,
)
from grasp_fce_robot_sim.bags.bag_progress import playback_progress_line
from grasp_fce_robot_sim.bags.bag_qos import QosError, QosProfile, load_qos_overrides
from grasp_fce_robot_sim.bags.bag_reader import BagReader, open_bag

NODE_NAME = "bag_play"
#: Default discovery wait (s): at most this long before the first message, ended early once discovery settled.
DEFAULT_DISCOVERY_TIMEOUT = 2.0
RELIABILITIES = ("", "reliable", "best_effort")
DURABILITIES = ("", "volatile", "transient_local")


class PlayerSetupError(RuntimeError):
    """The bag or the options make playback impossible; the message says why (no traceback)."""


def build_arg_parser() -> argparse.ArgumentParser:
    """Command line of bag_play (options as in `ros2 bag play`)."""
    p = argparse.ArgumentParser(
        prog="bag_play",
        description="Replay a rosbag2 bag (sqlite3 or mcap) without rosbag2. "
        "ROS arguments go after --ros-args (e.g. --ros-args --params-file config/x.yaml).",
    )
    p.add_argument("bag", nargs="?", help="bag directory, its metadata.yaml, or one .mcap/.db3 file")
    p.add_argument("-r", "--rate", type=float, help="rate factor (2 = twice as fast), default 1")
    p.add_argument("-l", "--loop", action="store_const", const=True, help="play the bag again and again")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    p.add_argument("--exclude-topics", nargs="+", metavar="TOPIC", help="do not play these topics")
    p.add_argument(
        "-e", "--topics-regex", "--regex", dest="topics_regex", metavar="REGEX",
        help="also play the topics whose whole name matches REGEX (with --topics: either)",
    )
    p.add_argument(
        "-x", "--exclude-regex", metavar="REGEX", help="do not play the topics whose whole name matches REGEX"
    )
    p.add_argument("-m", "--remap", nargs="+", metavar="OLD:=NEW", help="publish topic OLD as NEW")
    p.add_argument("--start-offset", type=float, metavar="SEC", help="skip the first SEC seconds of the bag")
    p.add_argument(
        "--playback-duration", type=float, metavar="SEC",
        help="play at most SEC seconds of bag time from the start (offset), each loop",
    )
    p.add_argument(
        "-p", "--start-paused", action="store_const", const=True,
        help="start paused; ~/resume, ~/toggle_paused or ~/play_next go on",
    )
    p.add_argument(
        "--qos-profile-overrides-path", metavar="YAML", help="per-topic QoS, {topic: {reliability: ..., ...}}"
    )
    p.add_argument("--reliability", choices=RELIABILITIES[1:], help="replay every topic with this reliability")
    p.add_argument("--durability", choices=DURABILITIES[1:], help="replay every topic with this durability")
    p.add_argument(
        "--clock", nargs="?", type=float, const=40.0, metavar="HZ",
        help="publish /clock at HZ (default 40) from the playback time; the bag's own /clock is not replayed",
    )
    p.add_argument("-d", "--delay", type=float, metavar="SEC", help="wait SEC seconds before playing (every loop)")
    p.add_argument(
        "--wait-for-subscribers",
        type=float,
        metavar="SEC",
        help="discovery wait before the first message: at most SEC s (default "
        f"{DEFAULT_DISCOVERY_TIMEOUT:g}), ended once subscribers were found and discovery settled",
    )
    p.add_argument(
        "--no-wait-for-subscribers", action="store_true",
        help="send the first message at once (messages sent before a subscriber is matched are lost)",
    )
    p.add_argument(
        "--progress", action="store_const", const=True,
        help="print the playback position every second (default: only when stdout is a terminal)",
    )
    p.add_argument(
        "--expect-stereo",
        action="store_const",
        const=True,
        help="refuse to play (exit 1) unless the bag holds the stereo image and camera_info topics",
    )
    p.add_argument(
        "--allow-type-mismatch",
        action="store_const",
        const=True,
        help="publish topics whose recorded type hash differs from the installed definition (skipped otherwise)",
    )
    p.add_argument("--info", action="store_true", help="print what the bag holds and exit")
    return p


def to_rclpy_qos(profile: QosProfile) -> QoSProfile:
    """Our QosProfile as an rclpy QoSProfile (None durations stay at the rmw default)."""
    kwargs: dict[str, Any] = {
        "history": HistoryPolicy.KEEP_ALL if profile.history == "keep_all" else HistoryPolicy.KEEP_LAST,
        "depth": max(1, profile.depth),
        "reliability": ReliabilityPolicy.BEST_EFFORT
        if profile.reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        "durability": DurabilityPolicy.TRANSIENT_LOCAL
        if profile.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
        "liveliness": LivelinessPolicy.MANUAL_BY_TOPIC
        if profile.liveliness == "manual_by_topic"
        else LivelinessPolicy.AUTOMATIC,
    }
    if profile.deadline_ns is not None:
        kwargs["deadline"] = Duration(nanoseconds=profile.deadline_ns)
    if profile.lifespan_ns is not None:
        kwargs["lifespan"] = Duration(nanoseconds=profile.lifespan_ns)
    if profile.liveliness_lease_ns is not None:
        kwargs["liveliness_lease_duration"] = Duration(nanoseconds=profile.liveliness_lease_ns)
    return QoSProfile(**kwargs)


def import_message_class(msgtype: str) -> type:
    """'pkg/msg/Type' -> the installed Python class; ImportError if it is not installed.

    The name comes from a file (the bag), so nothing is imported before the
    ament resource index says `pkg` is an installed interface package that
    declares msg/Type: importing whatever module a bag names would run that
    module's import side effects (`this/msg/Foo` printed the Zen of Python).
    """
    package, name = installed_interface(msgtype)
    module = importlib.import_module(f"{package}.msg")
    try:
        return getattr(module, name)
    except AttributeError:
        raise ImportError(f"package {package} has no message {name}") from None


_PACKAGE_NAME = re.compile(r"[a-z][a-z0-9_]*")
_TYPE_NAME = re.compile(r"[A-Z][A-Za-z0-9]*")


def installed_interface(msgtype: str) -> tuple[str, str]:
    """(package, Type) of 'pkg/msg/Type' if the ament index lists it as an installed message; else ImportError."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise ImportError(f"{msgtype!r} is not a pkg/msg/Type name")
    package, _, name = parts
    if not _PACKAGE_NAME.fullmatch(package) or not _TYPE_NAME.fullmatch(name):
        raise ImportError(f"{msgtype!r} is not a valid ROS message type name")
    try:
        content, _prefix = get_resource("rosidl_interfaces", package)
    except LookupError:
        raise ImportError(f"no installed interface package {package!r} in the ament index") from None
    if f"msg/{name}.msg" not in content.splitlines() and f"msg/{name}.idl" not in content.splitlines():
        raise ImportError(f"package {package} has no message {name}") from None
    return package, name


def _descriptor(
    text: str, read_only: bool = True, lo: float | None = None, hi: float | None = None
) -> ParameterDescriptor:
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


# name -> (default or type, description, read_only, range)
PARAMETERS: dict[str, tuple[Any, str, bool, tuple[float, float] | None]] = {
    "bag": ("", "bag directory, metadata.yaml or .mcap/.db3 file to play", True, None),
    "rate": (1.0, "playback rate factor (> 0); may be changed while playing (also ~/set_rate)", False,
             (0.001, 1000.0)),
    "loop": (False, "play the bag again and again", True, None),
    "topics": (Parameter.Type.STRING_ARRAY, "play only these bag topics (unset: all)", True, None),
    "exclude_topics": (Parameter.Type.STRING_ARRAY, "bag topics not to play", True, None),
    "topics_regex": ("", "also play bag topics whose whole name matches this regular expression ('' = none)",
                     True, None),
    "exclude_regex": ("", "do not play bag topics whose whole name matches this regular expression", True, None),
    "start_paused": (False, "start paused (~/resume, ~/toggle_paused, ~/play_next go on)", True, None),
    "playback_duration": (0.0, "seconds of bag time to play from the start offset, each loop; 0 = all", True,
                          (0.0, 1.0e9)),
    "remap": (Parameter.Type.STRING_ARRAY, "old:=new topic remappings", True, None),
    "start_offset": (0.0, "seconds of the bag to skip at the start", True, (0.0, 1.0e9)),
    "qos_profile_overrides_path": ("", "YAML file of per-topic QoS overrides (as ros2 bag play)", True, None),
    "reliability_override": ("", "'' (recorded), 'reliable' or 'best_effort' for every topic", True, None),
    "durability_override": ("", "'' (recorded), 'volatile' or 'transient_local' for every topic", True, None),
    "clock_hz": (0.0, "publish /clock with the bag time at this rate; 0 = off", True, (0.0, 10000.0)),
    "delay": (0.0, "seconds to wait before playing, before every loop", True, (0.0, 3600.0)),
    "wait_for_subscribers": (
        DEFAULT_DISCOVERY_TIMEOUT,
        "discovery wait before the first message, at most this many seconds (ends once a subscriber was "
        "matched and the graph stood still for discovery_settle s); 0 = no wait",
        True,
        (0.0, 3600.0),
    ),
    "discovery_settle": (0.5, "seconds without graph changes that end the discovery wait", True, (0.0, 60.0)),
    "progress": (False, "print the playback position every second (on by default on a terminal)", True, None),
    "expect_stereo": (False, "refuse to play a bag without the stereo image/camera_info topics", True, None),
    "allow_type_mismatch": (
        False,
        "publish topics whose recorded type hash differs from the installed type's (normally skipped)",
        True,
        None,
    ),
    "diagnostics_period": (1.0, "seconds between /diagnostics reports; 0 = none", True, (0.0, 3600.0)),
}

CLI_TO_PARAM = {
    "bag": "bag",
    "rate": "rate",
    "loop": "loop",
    "topics": "topics",
    "exclude_topics": "exclude_topics",
    "remap": "remap",
    "start_offset": "start_offset",
    "qos_profile_overrides_path": "qos_profile_overrides_path",
    "reliability": "reliability_override",
    "durability": "durability_override",
    "clock": "clock_hz",
    "delay": "delay",
    "wait_for_subscribers": "wait_for_subscribers",
    "topics_regex": "topics_regex",
    "exclude_regex": "exclude_regex",
    "start_paused": "start_paused",
    "playback_duration": "playback_duration",
    "progress": "progress",
    "expect_stereo": "expect_stereo",
    "allow_type_mismatch": "allow_type_mismatch",
}


def overrides_from_cli(options: argparse.Namespace) -> list[Parameter]:
    """Command-line options given explicitly, as parameter overrides (they beat a params file)."""
    out = []
    for attr, name in CLI_TO_PARAM.items():
        value = getattr(options, attr, None)
        if value is None:
            continue
        if isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        out.append(Parameter(name, value=list(value) if isinstance(value, list) else value))
    return out


class BagPlayer(Node):
    """Publishes the messages of one bag; playback runs in its own thread, timers in the executor."""

    def __init__(self, parameter_overrides: list[Parameter] | None = None, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, parameter_overrides=parameter_overrides or [], **node_kwargs)
        self._started = False
        self.published: Counter[str] = Counter()
        self.skipped: dict[str, str] = {}  # bag topic -> type
        self.skip_reasons: dict[str, str] = {}  # bag topic -> why, in a few words
        self.malformed: Counter[str] = Counter()  # bag topic -> messages not published (not CDR)
        self.damaged_chunks: list = []  # DamagedChunk of the reader, kept after it closes
        self.loops_done = 0
        self.finished = False
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._topic_pubs: dict[str, Any] = {}
        self._plans: list[TopicPlan] = []
        self._reader: BagReader | None = None
        try:
            self.add_on_set_parameters_callback(self._on_set_parameters)
            for name, (default, text, read_only, rng) in PARAMETERS.items():
                lo, hi = rng if rng else (None, None)
                self.declare_parameter(name, default, _descriptor(text, read_only, lo, hi))
            self._setup()
        except BaseException:
            self._close_reader()
            self.destroy_node()
            raise
        self._started = True

    # ------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            v = p.value
            if p.name == "rate" and not (isinstance(v, float) and v > 0):
                return SetParametersResult(successful=False, reason=f"rate must be a number > 0, got {v!r}")
            if p.name in ("start_offset", "clock_hz", "delay", "wait_for_subscribers", "diagnostics_period",
                          "discovery_settle", "playback_duration") and (not isinstance(v, float) or v < 0):
                return SetParametersResult(successful=False, reason=f"{p.name} must be a number >= 0, got {v!r}")
            if p.name == "reliability_override" and v not in RELIABILITIES:
                return SetParametersResult(
                    successful=False, reason=f"reliability_override must be one of {RELIABILITIES}"
                )
            if p.name == "durability_override" and v not in DURABILITIES:
                return SetParametersResult(
                    successful=False, reason=f"durability_override must be one of {DURABILITIES}"
                )
            if p.name in ("topics_regex", "exclude_regex"):
                try:
                    compile_topic_regex(v, p.name)
                except PlaybackError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            if p.name == "remap" and v:
                try:
                    parse_remaps(v)
                except PlaybackError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        for p in params:
            if p.name == "rate" and self._started:
                self._control.set_rate(p.value)
                self.get_logger().info(f"rate now {p.value}")
        return SetParametersResult(successful=True)

    def _param(self, name: str) -> Any:
        try:
            return self.get_parameter(name).value
        except rclpy.exceptions.ParameterUninitializedException:  # string arrays left unset
            return None

    # ----------------------------------------------------------------- set-up
    def _setup(self) -> None:
        log = self.get_logger()
        bag_path = self._param("bag")
        if not bag_path:
            raise PlayerSetupError("no bag given: pass the bag path (or set the 'bag' parameter)")
        try:
            self._reader = open_bag(bag_path, on_warning=lambda text: self.get_logger().warning(f"{bag_path}: {text}"))
        except BagError as exc:
            inside = exc.path.name if exc.path.resolve() != Path(bag_path).resolve() else ""
            raise PlayerSetupError(f"cannot play {bag_path}: {inside + ': ' if inside else ''}{exc.problem}") from None
        reader = self._reader
        overrides: dict[str, QosProfile] = {}
        if path := self._param("qos_profile_overrides_path"):
            try:
                overrides = load_qos_overrides(path)
            except QosError as exc:
                raise PlayerSetupError(str(exc)) from None
        try:
            remaps = parse_remaps(self._param("remap") or [])
            self._plans, warnings = plan_topics(
                reader.topics,
                selected=self._param("topics"),
                exclude=self._param("exclude_topics") or [],
                remaps=remaps,
                qos_overrides=overrides,
                reliability=self._param("reliability_override") or None,
                durability=self._param("durability_override") or None,
                topics_regex=self._param("topics_regex") or None,
                exclude_regex=self._param("exclude_regex") or None,
                publish_clock=self._param("clock_hz") > 0,
            )
            self._first_ns = start_time_ns(reader.start_ns, self._param("start_offset"), reader.duration_ns)
            self._last_ns = end_time_ns(self._first_ns, reader.end_ns, self._param("playback_duration"))
        except PlaybackError as exc:
            raise PlayerSetupError(str(exc)) from None
        for w in warnings:
            log.warning(w)

        for plan in self._plans:
            serialization = reader.topics[plan.bag_topic].serialization_format
            if serialization != "cdr":
                self._skip(plan, f"serialization format {serialization!r} cannot be published (cdr can)", serialization)
                continue
            try:
                cls = import_message_class(plan.msgtype)
            except ImportError as exc:
                self._skip(plan, f"type {plan.msgtype} is not installed ({exc})", f"{plan.msgtype} not installed")
                continue
            recorded_hash = reader.topics[plan.bag_topic].type_hash
            installed_hash = installed_type_hash(plan.msgtype)
            if recorded_hash and installed_hash and recorded_hash != installed_hash:
                why = (
                    f"the bag recorded {plan.msgtype} with type hash {recorded_hash}, the installed definition "
                    f"has {installed_hash}: the message changed since recording, and subscribers could not "
                    "decode the recorded bytes"
                )
                if not self._param("allow_type_mismatch"):
                    self._skip(plan, why + " (allow_type_mismatch publishes anyway)", f"{plan.msgtype} changed")
                    continue
                log.warning(f"{plan.bag_topic}: {why}; publishing anyway (allow_type_mismatch)")
            self._topic_pubs[plan.bag_topic] = self.create_publisher(cls, plan.out_topic, to_rclpy_qos(plan.qos))
            log.info(
                f"{plan.bag_topic}{' -> ' + plan.out_topic if plan.out_topic != plan.bag_topic else ''}: "
                f"{plan.msgtype}, {plan.count} messages, {plan.qos.reliability}/{plan.qos.durability}"
            )
        if self._param("expect_stereo"):
            self._check_stereo(bag_path, reader)
        if not self._topic_pubs:
            log.warning(f"nothing to play: no topic of {bag_path} can be published")

        self._play_clock = PlaybackClock(self._first_ns, self._param("rate"))
        self._control = PlaybackControl(self._play_clock, start_paused=self._param("start_paused"))
        self._end_ns = self._last_ns
        self._state = "waiting"  # waiting (discovery), delay, playing, finished
        self._create_control_services()
        if self._param("start_paused"):
            log.info(f"paused at the start; resume with: ros2 service call {self._service_name('resume')} "
                     "std_srvs/srv/Trigger")
        self._progress_dirty = False
        if self._param("progress"):
            self._progress_tty = sys.stdout.isatty()
            self.create_timer(0.5 if self._progress_tty else 1.0, self._print_progress)
        self._clock_pub = None
        if (hz := self._param("clock_hz")) > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_msg_type = Clock
            self._clock_pub = self.create_publisher(Clock, "/clock", QoSProfile(depth=1))
            self.create_timer(1.0 / hz, self._publish_clock)
        self._diag_pub = None
        if (period := self._param("diagnostics_period")) > 0:
            from diagnostic_msgs.msg import DiagnosticArray

            self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self.create_timer(period, self._publish_diagnostics)

    # --------------------------------------------------------------- services
    def _service_name(self, name: str) -> str:
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{self.get_name()}/{name}"

    def _create_control_services(self) -> None:
        """~/pause, ~/resume, ~/toggle_paused, ~/play_next (Trigger), ~/set_rate (SetRate), as rosbag2's player."""
        from std_srvs.srv import Trigger

        from grasp_fce_msgs.srv import SetRate

        self.create_service(Trigger, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/resume", self._on_resume)
        self.create_service(Trigger, "~/toggle_paused", self._on_toggle_paused)
        self.create_service(Trigger, "~/play_next", self._on_play_next)
        self.create_service(SetRate, "~/set_rate", self._on_set_rate)

    def _where(self) -> str:
        return f"bag time {self._control.bag_now_ns()} ns"

    def _on_pause(self, _request: Any, response: Any) -> Any:
        changed = self._control.pause()
        response.success = True
        response.message = f"paused at {self._where()}" if changed else f"already paused at {self._where()}"
        self.get_logger().info(response.message)
        return response

    def _on_resume(self, _request: Any, response: Any) -> Any:
        changed = self._control.resume()
        response.success = True
        response.message = f"playing from {self._where()}" if changed else "already playing"
        self.get_logger().info(response.message)
        return response

    def _on_toggle_paused(self, _request: Any, response: Any) -> Any:
        paused = self._control.toggle_paused()
        response.success = True
        response.message = f"paused at {self._where()}" if paused else f"playing from {self._where()}"
        self.get_logger().info(response.message)
        return response

    def _on_play_next(self, _request: Any, response: Any) -> Any:
        response.success, response.message = self._control.play_next()
        return response

    def _on_set_rate(self, request: Any, response: Any) -> Any:
        result = self.set_parameters([Parameter("rate", value=float(request.rate))])[0]
        response.success = result.successful
        response.message = f"rate now {request.rate:g}" if result.successful else result.reason
        return response

    def _check_stereo(self, bag_path: str, reader: BagReader) -> None:
        """Refuse a bag that will not publish the stereo topics (resolved names, so rcl remaps count)."""
        by_bag_topic = {p.bag_topic: p for p in self._plans}
        out_types = {pub.topic_name: by_bag_topic[t].msgtype for t, pub in self._topic_pubs.items()}
        if missing := missing_stereo_topics(out_types):
            skipped = (
                f" (skipped: {', '.join(f'{t} ({w})' for t, w in self.skip_reasons.items())})" if self.skipped else ""
            )
            raise PlayerSetupError(
                f"{bag_path} cannot feed the stereo pipeline: it will not publish "
                + ", ".join(missing)
                + f". The bag holds: {describe_topics(reader.topics)}{skipped}."
                + (" (Remap with --remap old:=new if the stereo topics have other names.)" if reader.topics else "")
            )

    def _skip(self, plan: TopicPlan, why: str, short: str) -> None:
        self.skipped[plan.bag_topic] = plan.msgtype
        self.skip_reasons[plan.bag_topic] = short
        self.get_logger().warning(f"skipping topic {plan.bag_topic}: {why}")

    # --------------------------------------------------------------- playback
    def start(self) -> None:
        """Start the playback thread (returns at once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="bag_play", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop playback and wait for the thread."""
        self._stop.set()
        if self._started:
            self._control.stop()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close_reader()

    def _run(self) -> None:
        try:
            self._wait_for_discovery()
            delay = self._param("delay")
            while not self._stop.is_set():
                if delay > 0:  # before every loop, as ros2 bag play --delay
                    self._state = "delay"
                    if self._control.sleep(delay):
                        break
                self._state = "playing"
                self._play_once()
                if self._stop.is_set():
                    break
                self.loops_done += 1
                if not self._param("loop") or not self._topic_pubs:
                    break
            self._flush()
        except BagError as exc:
            self.error = str(exc)
            self.get_logger().error(f"playback stopped: {exc}")
        except Exception as exc:  # e.g. the context was shut down under us (SIGINT)
            if not self._stop.is_set() and rclpy.ok(context=self.context):
                self.error = f"{type(exc).__name__}: {exc}"
                self.get_logger().error(f"playback stopped: {self.error}")
        finally:
            self._state = "finished"
            self._control.finish()
            self.finished = True

    def _graph_snapshot(self, pubs: list) -> GraphSnapshot:
        nodes = frozenset(f"{ns.rstrip('/')}/{name}" for name, ns in self.get_node_names_and_namespaces())
        return GraphSnapshot(
            nodes=nodes,
            known=tuple(self.count_subscribers(p.topic_name) for p in pubs),
            matched=tuple(p.get_subscription_count() for p in pubs),
        )

    def _wait_for_discovery(self) -> None:
        """Before the first message: until the subscribers already running are matched (bag_play_discovery)."""
        timeout = self._param("wait_for_subscribers")
        counts = {p.bag_topic: p.count for p in self._plans}
        pubs = [p for t, p in self._topic_pubs.items() if counts.get(t, 0) > 0]
        if timeout <= 0 or not pubs:
            return
        start = time.monotonic()
        waiter = DiscoveryWait(start, timeout, self._param("discovery_settle"))
        while not self._stop.is_set():
            snapshot = self._graph_snapshot(pubs)
            verdict = waiter.update(time.monotonic(), snapshot)
            if verdict is not None:
                break
            self._stop.wait(0.05)
        else:
            return
        with_subs = [p.topic_name for p, n in zip(pubs, snapshot.matched, strict=True) if n]
        lonely = [p.topic_name for p, n in zip(pubs, snapshot.matched, strict=True) if not n]
        took = time.monotonic() - start
        if verdict == "settled":
            self.get_logger().info(f"discovery settled after {took:.2f} s; subscribers on {with_subs}")
        elif with_subs:
            self.get_logger().info(f"discovery wait ended after {timeout} s; subscribers on {with_subs}")
        else:
            self.get_logger().warning(f"no subscriber after {timeout} s on {lonely}; playing anyway")

    def _play_once(self) -> None:
        assert self._reader is not None
        topics = list(self._topic_pubs)
        if not topics:
            return
        control = self._control
        control.restart(self._first_ns)
        for topic, _msgtype, stamp, data in self._reader.messages(topics=topics, start_ns=self._first_ns):
            if stamp > self._last_ns:  # --playback-duration
                break
            how = control.wait_until_due(stamp)
            if how == "stopped":
                return
            published = self._publish(topic, stamp, data)
            if how == "next":
                control.served(self._topic_pubs[topic].topic_name, stamp, published)

    def _publish(self, topic: str, stamp: int, data: bytes) -> bool:
        """Publish one recorded message unless its CDR framing is broken; True if published."""
        if problem := cdr_problem(data):
            self.malformed[topic] += 1
            if self.malformed[topic] <= 3:
                self.get_logger().warning(f"{topic}: message at {stamp} ns not published: {problem}")
            return False
        self._topic_pubs[topic].publish(data)
        self.published[topic] += 1
        return True

    def _flush(self) -> None:
        """Give reliable subscribers the last messages before the process goes away."""
        for topic, pub in self._topic_pubs.items():
            reliable = pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
            if reliable and not self._stop.is_set() and not pub.wait_for_all_acked(Duration(seconds=2.0)):
                self.get_logger().warning(f"{topic}: not every subscriber acknowledged within 2 s")

    # ------------------------------------------------------------------ timers
    def _publish_clock(self) -> None:
        """Bag time: the start before playing, never past the bag's end (nor after it ended)."""
        if self.finished:
            return
        msg = self._clock_msg_type()
        ns = self._control.bag_now_ns() if self._state == "playing" else self._first_ns
        ns = min(ns, self._end_ns)
        msg.clock.sec, msg.clock.nanosec = divmod(int(ns), 1_000_000_000)
        self._clock_pub.publish(msg)

    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        status = DiagnosticStatus(name=f"{NODE_NAME}: {self._param('bag')}", hardware_id="rosbag2")
        total = sum(p.count for p in self._plans if p.bag_topic in self._topic_pubs)
        done = sum(self.published.values())
        damaged = self._damaged()
        if self.error:
            status.level, status.message = DiagnosticStatus.ERROR, f"stopped: {self.error}"
        elif damaged or self.malformed:
            status.level = DiagnosticStatus.WARN
            status.message = (f"{'finished' if self.finished else 'playing'}; {len(damaged)} damaged chunk(s) skipped, "
                              f"{sum(self.malformed.values())} malformed message(s) not published")
        elif self.skipped:
            status.level = DiagnosticStatus.WARN
            status.message = f"{'finished' if self.finished else 'playing'}; skipped {len(self.skipped)} topic(s)"
        else:
            status.level, status.message = DiagnosticStatus.OK, "finished" if self.finished else "playing"
        status.values = [
            KeyValue(key="published", value=str(done)),
            KeyValue(key="messages_per_pass", value=str(total)),
            KeyValue(key="loops_done", value=str(self.loops_done)),
            KeyValue(key="rate", value=str(self._play_clock.rate)),
            KeyValue(key="paused", value=str(self._control.paused).lower()),
        ] + [KeyValue(key=f"skipped {t}", value=why) for t, why in self.skip_reasons.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def _print_progress(self) -> None:
        """The playback position on stdout: one rewritten line on a terminal, a line per second otherwise."""
        if self.finished:
            return
        state = "paused" if self._control.paused and self._state == "playing" else self._state
        bag_s = max(0, min(self._control.bag_now_ns(), self._end_ns) - self._first_ns) / 1e9
        if state in ("waiting", "delay"):
            bag_s = 0.0
        line = playback_progress_line(
            state, bag_s, (self._end_ns - self._first_ns) / 1e9, sum(self.published.values()),
            None, self._control.rate, self.loops_done + 1,
        )
        if self._progress_tty:
            sys.stdout.write("\r" + line.ljust(78))
            self._progress_dirty = True
        else:
            sys.stdout.write(line + "\n")
        sys.stdout.flush()

    def end_progress_line(self) -> None:
        """Finish a rewritten terminal line, so the summary starts on a line of its own."""
        if self._progress_dirty:
            sys.stdout.write("\n")
            self._progress_dirty = False

    # ------------------------------------------------------------------ report
    def summary(self) -> str:
        """One line: messages published per topic, skipped topics, errors."""
        parts = [  # resolved names: `--ros-args -r` remappings show too
            f"{pub.topic_name} {self.published[topic]}" for topic, pub in self._topic_pubs.items()
        ]
        text = f"bag_play: published {sum(self.published.values())} messages ({', '.join(parts) or 'no topics'})"
        if self.loops_done > 1:
            text += f" in {self.loops_done} loops"
        if self.skipped:
            text += "; skipped " + ", ".join(f"{t} ({why})" for t, why in self.skip_reasons.items())
        if self.malformed:
            text += f"; not published: {sum(self.malformed.values())} malformed messages (" + ", ".join(
                f"{t} {n}" for t, n in sorted(self.malformed.items())) + ")"
        damaged = self._damaged()
        if damaged:
            lost = sum(d.messages or 0 for d in damaged)
            unknown = " and more" if any(d.messages is None for d in damaged) else ""
            text += f"; skipped {len(damaged)} damaged chunk(s) ({lost}{unknown} messages)"
        if self.error:
            text += f"; stopped by error: {self.error}"
        return text

    def _damaged(self) -> list:
        return list(self._reader.damaged_chunks) if self._reader is not None else self.damaged_chunks

    def _close_reader(self) -> None:
        if self._reader is not None:
            self.damaged_chunks = list(self._reader.damaged_chunks)
            self._reader.close()
            self._reader = None


def _print_info(path: str) -> int:
    try:
        with open_bag(path, on_warning=lambda text: None) as bag:
            damaged = bag.check_chunks()
            print(bag.summary())
            if damaged:
                lost = sum(d.messages or 0 for d in damaged)
                print(f"Damaged chunks:    {len(damaged)} ({lost} messages would be skipped)")
            for w in bag.warnings:
                print(f"warning: {w}")
    except BagError as exc:
        print(f"bag_play: error: {exc}", file=sys.stderr)
        return 1
    return 0


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our arguments, ROS arguments) of argv[1:].

    ROS arguments are the `--ros-args ... [--]` sections. Splitting by hand
    (not rclpy's remove_ros_args) keeps `--remap old:=new` ours: rcl would
    take a bare `old:=new` for a deprecated global remapping rule.
    """
    ours: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv[1:]:
        if arg == "--ros-args":
            inside = True
            ros.append(arg)
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            ours.append(arg)
    return ours, ros


def main(args: list[str] | None = None) -> int:
    """Entry point; returns the exit code (0 at the end of the bag and on Ctrl-C)."""
    argv = list(sys.argv if args is None else args)
    cli, ros_args = split_ros_args(argv)
    parser = build_arg_parser()
    options = parser.parse_args(cli)
    if options.no_wait_for_subscribers:
        if options.wait_for_subscribers is not None:
            parser.error("--wait-for-subscribers and --no-wait-for-subscribers exclude each other")
        options.wait_for_subscribers = 0.0
    if options.playback_duration is not None and not options.playback_duration > 0:
        parser.error(f"--playback-duration must be > 0 s, got {options.playback_duration}")
    if options.progress is None and sys.stdout.isatty():
        options.progress = True
    try:
        rclpy.init(args=argv[:1] + ros_args)
    except RuntimeError as error:  # rclpy's RCLError, e.g. a --params-file that is not valid YAML
        print(f"bag_play: error: cannot start: {error}", file=sys.stderr, flush=True)
        return 2
    if options.info:
        rclpy.try_shutdown()
        return _print_info(options.bag or "")
    node: BagPlayer | None = None
    code = 0
    try:
        node = BagPlayer(overrides_from_cli(options))
        node.start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
        code = 1 if node.error else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PlayerSetupError as exc:
        print(f"bag_play: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    except rclpy.exceptions.ParameterException as exc:  # a params-file value refused by the callback
        print(f"bag_play: error: parameter: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            node.stop()
            node.end_progress_line()
            print(node.summary(), flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
