"""bag_play over real DDS: every recorded message arrives, byte for byte.

A test subscriber (raw=True, so it sees the CDR bytes) listens on every topic
the player publishes; what it receives is compared with what the bag holds,
read independently through bag_io. Sample bags were recorded by ROS 2 itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from reference_data import ROSBAG2_SAMPLES  # noqa: E402

from grasp_fce_robot_sim.bags.bag_io import BagWriter, open_bag  # noqa: E402
from grasp_fce_robot_sim.bags.bag_play import BagPlayer, PlayerSetupError, import_message_class  # noqa: E402

pytestmark = pytest.mark.ros

SAMPLES = ROSBAG2_SAMPLES
needs_samples = pytest.mark.skipif(not SAMPLES.is_dir(), reason=f"{SAMPLES} not present")
REPO = Path(__file__).resolve().parents[1]


def _recorded(bag: Path, topics: list[str] | None = None, start_ns: int | None = None) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    with open_bag(bag) as reader:
        for topic, _type, _stamp, data in reader.messages(topics=topics, start_ns=start_ns):
            out[topic].append(data)
    return dict(out)


class Harness:
    """A player and a raw subscriber for each of its output topics, in one executor."""

    def __init__(self, ctx, spin, **params):
        self.spin = spin
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.player = BagPlayer(overrides, context=ctx, enable_rosout=False)
        self.node = rclpy.create_node("bag_play_test_sub", context=ctx, enable_rosout=False)
        self.received: dict[str, list[bytes]] = defaultdict(list)
        self.subs = []
        for plan in self.player._plans:
            if plan.bag_topic not in self.player._topic_pubs:
                continue
            qos = QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.RELIABLE
                if plan.qos.reliability == "reliable"
                else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.VOLATILE,
            )
            cls = import_message_class(plan.msgtype)
            self.subs.append(
                self.node.create_subscription(
                    cls, plan.out_topic, lambda data, t=plan.out_topic: self.received[t].append(data), qos, raw=True
                )
            )
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.player)
        self.executor.add_node(self.node)

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.player._topic_pubs.values()) and all(
            s.get_publisher_count() > 0 for s in self.subs
        )

    def play(self, until=None, timeout: float = 20.0) -> None:
        assert self.spin(self.executor, self.matched, timeout=10.0), "discovery did not complete"
        self.player.start()
        done = until or (lambda: self.player.finished)
        assert self.spin(self.executor, done, timeout=timeout), f"playback incomplete: {self.player.summary()}"
        self.spin(self.executor, lambda: False, timeout=0.2)  # let late callbacks run

    def close(self) -> None:
        self.player.stop()
        self.executor.shutdown()
        self.player.destroy_node()
        self.node.destroy_node()


def _matching(received: list[bytes], recorded: list[bytes]) -> list[bytes]:
    """Received messages that are recorded ones (nodes of the test also log to /rosout)."""
    wanted = set(recorded)
    return [d for d in received if d in wanted]


@needs_samples
@pytest.mark.parametrize("name", ["mcap_talker", "sqlite3_talker"])
def test_talker_samples_replay_every_recorded_message(ros_context, spin, name):
    h = Harness(ros_context, spin, bag=str(SAMPLES / name), rate=20.0)
    try:
        h.play()
        recorded = _recorded(SAMPLES / name)
        assert {t: len(v) for t, v in recorded.items()} == {"/topic": 10, "/rosout": 10}
        assert bytes(h.received["/topic"][0]) == recorded["/topic"][0]
        assert [bytes(d) for d in h.received["/topic"]] == recorded["/topic"]  # all, in order
        assert sorted(_matching([bytes(d) for d in h.received["/rosout"]], recorded["/rosout"])) == sorted(
            recorded["/rosout"]
        )
        assert dict(h.player.published) == {"/topic": 10, "/rosout": 10}
        assert "published 20 messages (/topic 10, /rosout 10, /parameter_events 0)" in h.player.summary()
    finally:
        h.close()


@needs_samples
@pytest.mark.parametrize("name", ["mcap_cdr_test", "sqlite3_cdr_test"])
def test_uninstalled_types_are_skipped_with_their_names(ros_context, spin, name):
    with pytest.raises(ImportError):
        import_message_class("test_msgs/msg/Arrays")
    player = BagPlayer([Parameter("bag", value=str(SAMPLES / name))], context=ros_context, enable_rosout=False)
    try:
        assert player.skipped == {"/array_topic": "test_msgs/msg/Arrays", "/test_topic": "test_msgs/msg/BasicTypes"}
        player.start()
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(player)
        assert spin(executor, lambda: player.finished, timeout=5.0)
        assert sum(player.published.values()) == 0 and player.error is None
        assert "skipped /array_topic (test_msgs/msg/Arrays not installed)" in player.summary()
    finally:
        player.stop()
        player.destroy_node()


def _project_bag(path: Path, storage: str) -> None:
    from sensor_msgs.msg import CameraInfo, Image

    from grasp_fce_msgs.msg import SceneTruth

    rng = np.random.default_rng(7)
    with BagWriter(path, storage) as bag:
        for side in ("left", "right"):
            bag.add_topic(f"/stereo/{side}/image_raw", "sensor_msgs/msg/Image", qos="sensor_data")
            bag.add_topic(f"/stereo/{side}/camera_info", "sensor_msgs/msg/CameraInfo", qos="sensor_data")
        bag.add_topic("/sim/ground_truth", "grasp_fce_msgs/msg/SceneTruth", qos="transient_local")
        for i in range(2):
            stamp = 1_700_000_000_000_000_000 + i * 50_000_000
            for side in ("left", "right"):
                img = Image(height=600, width=800, encoding="rgb8", step=2400)
                img.data = rng.integers(0, 256, 600 * 800 * 3, dtype=np.uint8).tobytes()
                bag.write(f"/stereo/{side}/image_raw", stamp, serialize_message(img))
                bag.write(f"/stereo/{side}/camera_info", stamp, serialize_message(CameraInfo(width=800, height=600)))
            bag.write("/sim/ground_truth", stamp, serialize_message(SceneTruth(batch_id=i + 1, family="f")))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_project_bag_replays_images_bit_exact(ros_context, spin, tmp_path, storage):
    _project_bag(tmp_path / "bag", storage)
    recorded = _recorded(tmp_path / "bag")
    # reliable for the test, so the check is about bytes, not about best-effort loss
    h = Harness(
        ros_context, spin, bag=str(tmp_path / "bag"), rate=5.0, reliability_override="reliable", expect_stereo=True
    )
    try:
        h.play(until=lambda: h.player.finished and sum(map(len, h.received.values())) >= 10)
        assert {t: [bytes(d) for d in v] for t, v in h.received.items()} == recorded
        assert len(recorded["/stereo/left/image_raw"][0]) > 1_000_000
    finally:
        h.close()


def test_recorded_qos_is_offered_unless_overridden(ros_context, tmp_path):
    _project_bag(tmp_path / "bag", "mcap")
    player = BagPlayer([Parameter("bag", value=str(tmp_path / "bag"))], context=ros_context, enable_rosout=False)
    try:
        pubs = player._topic_pubs
        assert pubs["/stereo/left/image_raw"].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert pubs["/sim/ground_truth"].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert pubs["/sim/ground_truth"].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    finally:
        player.destroy_node()
    overrides = tmp_path / "qos.yaml"
    overrides.write_text("/sim/ground_truth:\n  reliability: best_effort\n  durability: volatile\n  depth: 3\n")
    player = BagPlayer(
        [
            Parameter("bag", value=str(tmp_path / "bag")),
            Parameter("qos_profile_overrides_path", value=str(overrides)),
            Parameter("reliability_override", value="reliable"),
        ],
        context=ros_context,
    )
    try:
        pubs = player._topic_pubs
        assert pubs["/sim/ground_truth"].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert pubs["/sim/ground_truth"].qos_profile.depth == 3
        assert pubs["/stereo/left/image_raw"].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    finally:
        player.destroy_node()


@needs_samples
def test_talker_rosout_keeps_its_recorded_qos(ros_context):
    player = BagPlayer([Parameter("bag", value=str(SAMPLES / "sqlite3_talker"))], context=ros_context)
    try:
        rosout = player._topic_pubs["/rosout"].qos_profile
        assert rosout.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert rosout.lifespan.nanoseconds == 10_000_000_000
    finally:
        player.destroy_node()


@needs_samples
def test_topic_selection_remap_and_start_offset(ros_context, spin):
    bag = SAMPLES / "mcap_talker"
    with open_bag(bag) as reader:
        start = reader.start_ns + 2_000_000_000
    expected = _recorded(bag, topics=["/topic"], start_ns=start)["/topic"]
    h = Harness(
        ros_context, spin, bag=str(bag), rate=20.0, topics=["/topic"], remap=["/topic:=/chatter"], start_offset=2.0
    )
    try:
        assert [p.out_topic for p in h.player._plans] == ["/chatter"]
        h.play()
        assert len(expected) == 6
        assert [bytes(d) for d in h.received["/chatter"]] == expected
        assert set(h.received) == {"/chatter"}
    finally:
        h.close()


@needs_samples
def test_loop_replays_the_bag_again(ros_context, spin):
    bag = SAMPLES / "sqlite3_talker"
    expected = _recorded(bag, topics=["/topic"])["/topic"]
    h = Harness(ros_context, spin, bag=str(bag), rate=50.0, loop=True, topics=["/topic"])
    try:
        h.play(until=lambda: len(h.received["/topic"]) >= 25)
        got = [bytes(d) for d in h.received["/topic"]]
        assert got[:10] == expected and got[10:20] == expected
        assert not h.player.finished and h.player.loops_done >= 2
    finally:
        h.close()


@needs_samples
def test_clock_carries_bag_time(ros_context, spin):
    from rosgraph_msgs.msg import Clock

    bag = SAMPLES / "mcap_talker"
    with open_bag(bag) as reader:
        start, end = reader.start_ns, reader.end_ns
    h = Harness(ros_context, spin, bag=str(bag), rate=5.0, clock_hz=50.0)
    clocks: list[int] = []
    h.node.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), QoSProfile(depth=100)
    )
    try:
        h.play(until=lambda: h.player.finished and len(clocks) >= 3)
        assert all(start <= c <= end for c in clocks)
        assert clocks == sorted(clocks) and clocks[-1] > clocks[0]
    finally:
        h.close()


@needs_samples
def test_expect_stereo_says_what_the_bag_lacks_and_holds(ros_context):
    with pytest.raises(PlayerSetupError) as err:
        BagPlayer(
            [Parameter("bag", value=str(SAMPLES / "mcap_talker")), Parameter("expect_stereo", value=True)],
            context=ros_context,
        )
    text = str(err.value)
    assert "cannot feed the stereo pipeline" in text and "/stereo/left/image_raw (sensor_msgs/msg/Image)" in text
    assert "/stereo/right/camera_info" in text
    assert "/topic (std_msgs/msg/String, 10 messages)" in text and "/rosout (rcl_interfaces/msg/Log" in text


@needs_samples
def test_rate_parameter_is_validated_and_applied(ros_context):
    player = BagPlayer([Parameter("bag", value=str(SAMPLES / "mcap_talker"))], context=ros_context)
    try:
        result = player.set_parameters([Parameter("rate", value=-1.0)])[0]
        assert not result.successful and "rate" in result.reason and "-1.0" in result.reason
        assert player.set_parameters([Parameter("rate", value=2.5)])[0].successful
        assert player._play_clock.rate == 2.5
        assert not player.set_parameters([Parameter("loop", value=True)])[0].successful  # read-only
    finally:
        player.destroy_node()
    with pytest.raises(PlayerSetupError, match="does not exist"):
        BagPlayer([Parameter("bag", value="/nonexistent/bag")], context=ros_context)
    with pytest.raises(PlayerSetupError, match="beyond the end"):
        BagPlayer(
            [Parameter("bag", value=str(SAMPLES / "mcap_talker")), Parameter("start_offset", value=60.0)],
            context=ros_context,
        )


# ------------------------------------------------------------------ the command
INSTALLED = REPO / "install" / "grasp_fce_robot_sim" / "lib" / "grasp_fce_robot_sim" / "bag_play"


def _run_cli(args: list[str], env_extra: dict[str, str] | None = None, **kw) -> subprocess.Popen:
    """The colcon-installed entry point (what `ros2 run` starts), else the module."""
    command = [str(INSTALLED)] if INSTALLED.is_file() else [sys.executable, "-m", "grasp_fce_robot_sim.bags.bag_play"]
    return subprocess.Popen(
        [*command, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env_extra or {})},
        cwd=REPO,
        **kw,
    )


@needs_samples
@pytest.mark.slow
def test_cli_plays_to_the_end_with_params_file_and_exits_0(ros_context, spin, tmp_path):
    from std_msgs.msg import String

    params = tmp_path / "bag_play.yaml"
    params.write_text("/bag_play:\n  ros__parameters:\n    topics: ['/topic']\n    rate: 1000.0\n")
    node = rclpy.create_node("cli_sub", context=ros_context)
    got: list[bytes] = []
    node.create_subscription(String, "/topic", got.append, QoSProfile(depth=100), raw=True)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    proc = _run_cli(
        [
            str(SAMPLES / "mcap_talker" / "talker.mcap"),
            "--rate",
            "20",
            "--wait-for-subscribers",
            "20",
            "--ros-args",
            "--params-file",
            str(params),
        ]
    )
    try:
        assert spin(executor, lambda: proc.poll() is not None and len(got) >= 10, timeout=30.0)
        out, errtext = proc.communicate(timeout=10)
        assert proc.returncode == 0, errtext
        assert "bag_play: published 10 messages (/topic 10)" in out  # topics from the params file
        assert [bytes(d) for d in got] == _recorded(SAMPLES / "mcap_talker", topics=["/topic"])["/topic"]
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        node.destroy_node()


@needs_samples
@pytest.mark.slow
def test_cli_exits_0_on_sigint_with_a_summary(ros_context, spin):
    from std_msgs.msg import String

    node = rclpy.create_node("sigint_sub", context=ros_context)
    got: list[object] = []
    node.create_subscription(String, "/topic", got.append, QoSProfile(depth=100))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    proc = _run_cli(
        [
            str(SAMPLES / "sqlite3_talker"),
            "--loop",
            "--rate",
            "10",
            "--topics",
            "/topic",
            "--wait-for-subscribers",
            "20",
        ]
    )
    try:
        assert spin(executor, lambda: len(got) >= 3, timeout=30.0), "nothing arrived from the player"
        proc.send_signal(signal.SIGINT)
        out, errtext = proc.communicate(timeout=15)
        assert proc.returncode == 0, errtext
        assert "Traceback" not in errtext
        assert "bag_play: published" in out and "/topic" in out
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        node.destroy_node()


@needs_samples
@pytest.mark.slow
def test_cli_errors_are_one_clear_line(tmp_path):
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "metadata.yaml").write_text((SAMPLES / "mcap_talker" / "metadata.yaml").read_text())
    data = (SAMPLES / "mcap_talker" / "talker.mcap").read_bytes()
    (damaged / "talker.mcap").write_bytes(data[: len(data) // 2])
    not_yaml = tmp_path / "not_yaml"
    not_yaml.mkdir()
    (not_yaml / "metadata.yaml").write_text(": : [\n")
    (not_yaml / "talker.mcap").write_bytes(data)
    cases = [
        ([str(tmp_path / "missing")], "does not exist"),
        ([str(damaged)], "truncated or damaged"),
        ([str(SAMPLES / "sqlite3_talker"), "--expect-stereo"], "cannot feed the stereo pipeline"),
        ([str(SAMPLES / "sqlite3_talker"), "--remap", "/topic"], "expected old_topic:=new_topic"),
        ([str(not_yaml)], "metadata.yaml: not valid YAML"),
    ]
    procs = [(_run_cli(args), text) for args, text in cases]
    for proc, text in procs:
        out, errtext = proc.communicate(timeout=30)
        assert proc.returncode == 1, (text, out, errtext)
        assert "bag_play: error: " in errtext and text in errtext
        assert "Traceback" not in errtext
        errors = [line for line in errtext.splitlines() if line.strip() and not line.startswith("[")]
        assert len(errors) == 1, (text, errtext)  # one line (ROS log lines aside)


def test_topic_recorded_with_another_definition_is_skipped(ros_context, tmp_path):
    """A bag recorded before a .msg changed: its bytes would not decode with today's type."""
    import yaml

    _project_bag(tmp_path / "bag", "mcap")
    meta_path = tmp_path / "bag" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == "/sim/ground_truth":
            entry["topic_metadata"]["type_description_hash"] = "RIHS01_" + "0" * 64
    meta_path.write_text(yaml.safe_dump(meta))
    player = BagPlayer([Parameter("bag", value=str(tmp_path / "bag"))], context=ros_context, enable_rosout=False)
    try:
        assert player.skipped == {"/sim/ground_truth": "grasp_fce_msgs/msg/SceneTruth"}
        assert "/stereo/left/image_raw" in player._topic_pubs
        assert "skipped /sim/ground_truth (grasp_fce_msgs/msg/SceneTruth changed)" in player.summary()
    finally:
        player.destroy_node()
    player = BagPlayer(
        [Parameter("bag", value=str(tmp_path / "bag")), Parameter("allow_type_mismatch", value=True)],
        context=ros_context,
        enable_rosout=False,
    )
    try:
        assert player.skipped == {} and "/sim/ground_truth" in player._topic_pubs
    finally:
        player.destroy_node()


@needs_samples
def test_diagnostics_report_progress_and_skipped_topics(ros_context, spin):
    """/diagnostics: OK and the published count for a bag that plays whole; WARN naming the skipped
    topics for a bag whose types are not installed."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    h = Harness(ros_context, spin, bag=str(SAMPLES / "mcap_talker"), rate=20.0, diagnostics_period=0.05)
    skipping = BagPlayer([Parameter("bag", value=str(SAMPLES / "mcap_cdr_test")),
                          Parameter("diagnostics_period", value=0.05)], context=ros_context, enable_rosout=False)
    reports: list = []
    h.node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 10)
    h.executor.add_node(skipping)
    try:
        h.play()

        def status(name_part, pred):
            return [st for d in reports for st in d.status if name_part in st.name and pred(st)]

        def values(st):
            return {kv.key: kv.value for kv in st.values}
        assert spin(h.executor, lambda: status("mcap_talker", lambda st: st.message == "finished")
                    and status("mcap_cdr_test", lambda st: True), timeout=5.0)
        done = status("mcap_talker", lambda st: st.message == "finished")[-1]
        assert done.level == DiagnosticStatus.OK
        assert values(done)["published"] == "20" and values(done)["messages_per_pass"] == "20"
        assert values(done)["paused"] == "false"
        warn = status("mcap_cdr_test", lambda st: True)[-1]
        assert warn.level == DiagnosticStatus.WARN and "skipped 2 topic(s)" in warn.message
        assert values(warn)["skipped /array_topic"].startswith("test_msgs/msg/Arrays")
    finally:
        skipping.stop()
        skipping.destroy_node()
        h.close()


def test_damaged_chunk_is_skipped_the_rest_arrives_and_diagnostics_warn(ros_context, spin, tmp_path):
    """A chunk with a wrong CRC: its messages are not published, every other message arrives byte for
    byte, the summary counts the loss and /diagnostics says WARN (issue 12)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from std_msgs.msg import String

    bag = tmp_path / "dented"
    sent = [serialize_message(String(data=f"message {i} " + "x" * 500)) for i in range(8)]
    with BagWriter(bag, "mcap", flush_messages=2) as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        for i, data in enumerate(sent):
            writer.write("/chatter", 1_000_000 * (i + 1), data)
    with open_bag(bag) as reader:
        third = reader._storages[0].chunks._indexes[2]
    raw = bytearray((bag / "dented.mcap").read_bytes())
    raw[third.chunk_start_offset + third.chunk_length - 10] ^= 0xFF  # inside the chunk's last message
    (bag / "dented.mcap").write_bytes(bytes(raw))

    h = Harness(ros_context, spin, bag=str(bag), rate=10.0, diagnostics_period=0.05)
    reports: list = []
    h.node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 10)
    try:
        h.play()
        assert [bytes(d) for d in h.received["/chatter"]] == sent[:4] + sent[6:]
        summary = h.player.summary()
        assert summary.startswith("bag_play: published 6 messages (/chatter 6)")
        assert summary.endswith("; skipped 1 damaged chunk(s) (2 messages)")

        def warned():
            return [st for d in reports for st in d.status
                    if st.level == DiagnosticStatus.WARN and "1 damaged chunk(s) skipped" in st.message]
        assert spin(h.executor, warned, timeout=5.0)
    finally:
        h.close()


# ------------------------------------------------------------------ issue 13: what users drive ros2 bag play with
def _call(h: Harness, srv_type, name: str, request=None, timeout: float = 10.0):
    """Call one of the player's services from the test node (through DDS) and return the response."""
    client = h.node.create_client(srv_type, name)
    assert h.spin(h.executor, client.service_is_ready, timeout=10.0), f"{name} not available"
    future = client.call_async(request if request is not None else srv_type.Request())
    assert h.spin(h.executor, future.done, timeout=timeout), f"{name} did not answer"
    h.node.destroy_client(client)
    return future.result()


@needs_samples
def test_services_pause_resume_play_next_and_set_rate(ros_context, spin):
    """Started paused nothing arrives; ~/play_next sends exactly the next message each time; ~/set_rate
    refuses 0 and changes the rate; ~/resume plays on; ~/pause stops it mid-bag, ~/toggle_paused goes on."""
    from std_srvs.srv import Trigger

    from grasp_fce_msgs.srv import SetRate

    bag = SAMPLES / "mcap_talker"
    expected = _recorded(bag, topics=["/topic"])["/topic"]
    h = Harness(ros_context, spin, bag=str(bag), topics=["/topic"], start_paused=True, rate=1.0)
    got = h.received["/topic"]
    try:
        assert spin(h.executor, h.matched, timeout=10.0)
        h.player.start()
        spin(h.executor, lambda: False, timeout=1.5)
        assert got == []  # paused from the start
        for i in range(2):
            answer = _call(h, Trigger, "/bag_play/play_next")
            assert answer.success, answer.message
            assert "published /topic" in answer.message
            assert spin(h.executor, lambda i=i: len(got) == i + 1, timeout=5.0)
            spin(h.executor, lambda: False, timeout=0.3)
            assert [bytes(d) for d in got] == expected[: i + 1]  # exactly one more, the next one
        bad = _call(h, SetRate, "/bag_play/set_rate", SetRate.Request(rate=0.0))
        assert not bad.success and "rate" in bad.message
        good = _call(h, SetRate, "/bag_play/set_rate", SetRate.Request(rate=4.0))
        assert good.success and h.player.get_parameter("rate").value == 4.0
        answer = _call(h, Trigger, "/bag_play/resume")
        assert answer.success and "playing from" in answer.message
        assert spin(h.executor, lambda: len(got) >= 5, timeout=10.0)
        answer = _call(h, Trigger, "/bag_play/pause")
        assert answer.success and "paused at" in answer.message
        spin(h.executor, lambda: False, timeout=0.3)  # one in flight may still land
        held = len(got)
        spin(h.executor, lambda: False, timeout=1.0)  # 1 s at rate 4 = 8 messages if it were playing
        assert len(got) == held < 10
        refused = _call(h, Trigger, "/bag_play/resume")
        assert refused.success
        answer = _call(h, Trigger, "/bag_play/toggle_paused")
        assert answer.success and "paused at" in answer.message
        answer = _call(h, Trigger, "/bag_play/toggle_paused")
        assert answer.success and "playing from" in answer.message
        assert spin(h.executor, lambda: h.player.finished and len(got) >= 10, timeout=10.0), h.player.summary()
        spin(h.executor, lambda: False, timeout=0.2)
        assert [bytes(d) for d in got] == expected  # every message once, in order
        answer = _call(h, Trigger, "/bag_play/play_next")
        assert not answer.success and "ended" in answer.message
    finally:
        h.close()


@needs_samples
def test_play_next_while_playing_is_refused(ros_context, spin):
    from std_srvs.srv import Trigger

    h = Harness(ros_context, spin, bag=str(SAMPLES / "sqlite3_talker"), topics=["/topic"], rate=0.2)
    try:
        assert spin(h.executor, h.matched, timeout=10.0)
        h.player.start()
        answer = _call(h, Trigger, "/bag_play/play_next")
        assert not answer.success and "only while paused" in answer.message
    finally:
        h.close()


@needs_samples
def test_regex_filters_and_playback_duration(ros_context, spin):
    bag = SAMPLES / "mcap_talker"
    with open_bag(bag) as reader:
        start = reader.start_ns
        stamps = [s for t, _m, s, _d in reader.messages(topics=["/topic"])]
    expected_all = _recorded(bag, topics=["/topic"])["/topic"]
    keep = [d for d, s in zip(expected_all, stamps, strict=True) if s <= start + 2_100_000_000]
    assert 3 <= len(keep) < 10
    h = Harness(ros_context, spin, bag=str(bag), rate=10.0, topics_regex="/(topic|rosout)", exclude_regex="/ros.*",
                playback_duration=2.1)
    try:
        assert [p.bag_topic for p in h.player._plans] == ["/topic"]
        h.play()
        assert [bytes(d) for d in h.received["/topic"]] == keep
        assert dict(h.player.published) == {"/topic": len(keep)}
    finally:
        h.close()
    with pytest.raises(rclpy.exceptions.InvalidParameterValueException, match="not a valid regular expression"):
        BagPlayer([Parameter("bag", value=str(bag)), Parameter("topics_regex", value="(")], context=ros_context)


def _bag_with_its_own_clock(path: Path) -> tuple[int, int]:
    """/chatter and a recorded /clock whose values (42 s) are far from the bag's time line."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    t0 = 1_700_000_000_000_000_000
    with BagWriter(path, "mcap") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        for i in range(6):
            stamp = t0 + i * 100_000_000
            bag.write("/chatter", stamp, serialize_message(String(data=f"m{i}")))
            clock = Clock()
            clock.clock.sec = 42
            bag.write("/clock", stamp, serialize_message(clock))
    return t0, t0 + 500_000_000


@pytest.mark.parametrize("clock_hz", [50.0, 0.0])
def test_clock_publishes_playback_time_and_not_the_bags_clock(ros_context, spin, tmp_path, clock_hz):
    from rosgraph_msgs.msg import Clock

    start, end = _bag_with_its_own_clock(tmp_path / "bag")
    h = Harness(ros_context, spin, bag=str(tmp_path / "bag"), rate=1.0, clock_hz=clock_hz)
    clocks: list[int] = []
    h.node.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), QoSProfile(depth=100)
    )
    try:
        if clock_hz:
            assert "/clock" not in [p.bag_topic for p in h.player._plans]
            h.play(until=lambda: h.player.finished and len(clocks) >= 10)
            assert dict(h.player.published) == {"/chatter": 6}
            assert all(start <= c <= end for c in clocks), clocks  # never the bag's 42 s
            assert clocks[-1] > clocks[0]
        else:  # without --clock the bag's /clock is a topic like any other
            h.play(until=lambda: h.player.finished and len(clocks) >= 6)
            assert clocks == [42 * 10**9] * 6
    finally:
        h.close()


@needs_samples
def test_delay_applies_before_every_loop(ros_context, spin):
    import itertools
    import time

    bag = SAMPLES / "sqlite3_talker"
    h = Harness(ros_context, spin, bag=str(bag), rate=50.0, loop=True, topics=["/topic"], delay=0.8)
    arrivals: list[float] = []
    h.node.create_subscription(
        import_message_class("std_msgs/msg/String"), "/topic", lambda _m: arrivals.append(time.monotonic()),
        QoSProfile(depth=100),
    )
    try:
        assert spin(h.executor, h.matched, timeout=10.0)
        t0 = time.monotonic()
        h.player.start()
        assert spin(h.executor, lambda: len(arrivals) >= 21, timeout=20.0)
        assert arrivals[0] - t0 >= 0.8  # before the first loop (after the discovery wait)
        within = [b - a for a, b in itertools.pairwise(arrivals[:10])]
        assert max(within) < 0.3  # 0.5 s of bag time / 50 = 0.01 s (plus scheduling)
        assert arrivals[10] - arrivals[9] >= 0.75  # and again before the second loop
        assert arrivals[20] - arrivals[19] >= 0.75  # and the third
    finally:
        h.close()


@needs_samples
@pytest.mark.slow
def test_cli_progress_lines_and_option_errors(ros_context, spin):
    proc = _run_cli([str(SAMPLES / "mcap_talker"), "--rate", "1.5", "--progress", "--no-wait-for-subscribers",
                     "--topics", "/topic"])
    out, errtext = proc.communicate(timeout=60)
    assert proc.returncode == 0, errtext
    lines = [line for line in out.splitlines() if line.startswith("[")]
    assert lines and all("bag time" in line and "/4.5 s" in line for line in lines), out
    assert lines[0].startswith("[playing]") or lines[0].startswith("[waiting]")
    assert out.splitlines()[-1] == "bag_play: published 10 messages (/topic 10)"
    quiet = _run_cli([str(SAMPLES / "mcap_talker"), "--rate", "20", "--topics", "/topic"])
    out, errtext = quiet.communicate(timeout=60)
    assert quiet.returncode == 0 and not any(line.startswith("[") for line in out.splitlines())  # a pipe
    cases = [
        (["--playback-duration", "0"], 2, "--playback-duration must be > 0"),
        (["--no-wait-for-subscribers", "--wait-for-subscribers", "3"], 2, "exclude each other"),
        (["--topics-regex", "("], 1, "is not a valid regular expression"),
    ]
    procs = [(_run_cli([str(SAMPLES / "mcap_talker"), *args]), code, text) for args, code, text in cases]
    for proc, code, text in procs:
        out, errtext = proc.communicate(timeout=60)
        assert proc.returncode == code, (text, out, errtext)
        assert text in errtext and "Traceback" not in errtext


def _spare_domains(n: int) -> list[int]:
    """n ROS domain ids of their own for parallel runs: 101..232, away from conftest's 1..100, derived
    from this run's domain so that two test runs on one machine pick different ones."""
    base = int(os.environ["ROS_DOMAIN_ID"])
    return [101 + (base * 10 + k) % 132 for k in range(n)]


@needs_samples
@pytest.mark.slow
@pytest.mark.parametrize("name", ["mcap_talker", "sqlite3_talker"])
def test_talker_sample_reaches_a_running_subscriber_10_of_10_in_10_of_10_runs_with_no_options(name):
    """Issue 13: `bag_play <talker sample>` with no options, a subscriber already running: all 10 messages
    on /topic arrive, in order and byte for byte, in every one of 10 runs (the default discovery wait;
    without it 2 of 10 were lost in one of three runs). The 10 runs go in parallel, each in a domain of
    its own, which also loads the machine the way a busy host would."""
    import time

    from std_msgs.msg import String

    expected = _recorded(SAMPLES / name, topics=["/topic"])["/topic"]
    assert len(expected) == 10
    domains = _spare_domains(10)
    contexts, nodes, executors = [], [], []
    received: list[list[bytes]] = [[] for _ in domains]
    matched_at: list[float | None] = [None] * len(domains)   # wall time of each reader's match with its player
    try:
        for k, domain in enumerate(domains):
            ctx = rclpy.context.Context()
            rclpy.init(context=ctx, domain_id=domain)
            contexts.append(ctx)
            node = rclpy.create_node(f"talker_listener_{k}", context=ctx, enable_rosout=False)

            def on_matched(status, k=k) -> None:
                if matched_at[k] is None and status.current_count > 0:
                    matched_at[k] = time.time()

            node.create_subscription(String, "/topic", received[k].append, QoSProfile(depth=100), raw=True,
                                     event_callbacks=SubscriptionEventCallbacks(matched=on_matched))
            nodes.append(node)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            executors.append(executor)

        def spin_all(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                for ex in executors:
                    ex.spin_once(timeout_sec=0.005)

        spin_all(0.5)  # the subscribers are up and running before any player starts
        procs = [_run_cli([str(SAMPLES / name)], env_extra={"ROS_DOMAIN_ID": str(d)}) for d in domains]
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and any(p.poll() is None for p in procs):
            spin_all(0.1)
        spin_all(0.5)  # deliveries still in the subscribers' queues
        outputs = []
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            out, err = proc.communicate(timeout=10)
            outputs.append((proc.returncode, out, err))
        counts = [len(r) for r in received]
        assert all(code == 0 for code, _o, _e in outputs), outputs
        # a short run says which messages it got, when its reader matched the player (the matched event as
        # the executor saw it, wall time, to compare with the player's log stamps) and what the player
        # logged: the first message lost to a late match and the last unacknowledged at exit differ
        short = {k: ([expected.index(bytes(d)) + 1 if bytes(d) in expected else "?" for d in received[k]],
                     f"reader matched at {matched_at[k]}", outputs[k][2])
                 for k, n in enumerate(counts) if n != 10}
        assert not short, "\n".join(f"run {k}: got {got}; {when}; player log:\n{log}"
                                     for k, (got, when, log) in short.items())
        assert all([bytes(d) for d in r] == expected for r in received)  # in order, byte for byte
        assert all("published 20 messages (/topic 10, /rosout 10" in o for _c, o, _e in outputs)
    finally:
        for ex, node, ctx in zip(executors, nodes, contexts, strict=False):
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
        for ctx in contexts[len(nodes):]:
            rclpy.try_shutdown(context=ctx)


@needs_samples
@pytest.mark.slow
def test_cli_progress_is_on_by_default_on_a_terminal():
    """stdout a terminal (a pty): one rewritten progress line (carriage returns), the summary on its own line."""
    import pty
    import time

    leader, follower = pty.openpty()
    command = [str(INSTALLED)] if INSTALLED.is_file() else [sys.executable, "-m", "grasp_fce_robot_sim.bags.bag_play"]
    proc = subprocess.Popen([*command, str(SAMPLES / "sqlite3_talker"), "--rate", "2", "--topics", "/topic",
                             "--no-wait-for-subscribers"], stdout=follower, stderr=subprocess.DEVNULL, cwd=REPO)
    os.close(follower)
    chunks: list[bytes] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            data = os.read(leader, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=30)
    os.close(leader)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0
    assert text.count("\r[") >= 2 and "bag time" in text  # rewritten in place, at least twice
    assert "\nbag_play: published 10 messages (/topic 10)" in text.replace("\r\n", "\n")


@needs_samples
def test_control_services_live_under_the_nodes_namespace(ros_context):
    """~/pause etc. are private names: under a namespace they move with the node (two players, one graph)."""
    player = BagPlayer([Parameter("bag", value=str(SAMPLES / "mcap_talker"))], context=ros_context,
                       namespace="/line2", enable_rosout=False)
    try:
        services = dict(player.get_service_names_and_types_by_node("bag_play", "/line2"))
        assert services["/line2/bag_play/pause"] == ["std_srvs/srv/Trigger"]
        assert services["/line2/bag_play/resume"] == ["std_srvs/srv/Trigger"]
        assert services["/line2/bag_play/toggle_paused"] == ["std_srvs/srv/Trigger"]
        assert services["/line2/bag_play/play_next"] == ["std_srvs/srv/Trigger"]
        assert services["/line2/bag_play/set_rate"] == ["grasp_fce_msgs/srv/SetRate"]
        assert "/bag_play/pause" not in services
    finally:
        player.destroy_node()
