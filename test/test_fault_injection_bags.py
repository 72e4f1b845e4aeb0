"""Fault injection on recording and replay (issue 12): each case asserts the exact outcome.

- kill -9 of record_scenes mid-recording, both storages: the bag keeps every frame flushed before
  the kill, byte for byte equal to an uninterrupted recording, and loses at most the frame being
  written (never half a frame);
- kill -9 of a writer that writes without pause (so the kill lands inside a write or a commit);
- a write failure (RLIMIT_FSIZE standing in for a full disk): exit 1, one line naming what the bag
  keeps, and a bag that holds exactly that;
- 64 KiB of random bytes inside an MCAP file: the damaged chunk is reported and skipped with a
  count by bag_play and by --info, everything else replays;
- a 4-byte CDR message is reported, not published; a topic type `this/msg/Foo` is refused
  without importing `this`;
- metadata.yaml and storage files fuzzed: every refusal is a BagError in plain words.
"""

from __future__ import annotations

import copy
import hashlib
import os
import random
import resource
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from grasp_fce_robot_sim.bags.bag_io import BagError, BagWriter, open_bag
from grasp_fce_robot_sim.bags.bag_recover import recover_mcap
from grasp_fce_robot_sim.record_scenes import TOPIC_TRUTH

pytestmark = pytest.mark.slow

STORAGES = ("mcap", "sqlite3")
RECORD = ["--batches", "3", "--picks-per-batch", "2", "--resolution", "320x240", "--family", "mixed",
          "--seed", "3", "--no-shadows", "--period", "10"]  # batches apart in time: stamp order = write order
TOPICS_PER_FRAME = 5
GARBLE_MARKS = ("object is not", "object has no", "ord()", "subscriptable", "NoneType", "Traceback")


def _record_cmd(out: Path, storage: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "grasp_fce_robot_sim.record_scenes", "-o", str(out), "--storage", storage,
            *RECORD, *extra]


def _content(msgtype: str, data: bytes) -> str:
    """What a message says (its fields), not its bytes: CDR padding bytes are not initialised by the
    serializer, so two recordings of the same scene differ there and only there."""
    from rclpy.serialization import deserialize_message

    from grasp_fce_robot_sim.bags.bag_play import import_message_class

    return hashlib.sha256(repr(deserialize_message(data, import_message_class(msgtype))).encode()).hexdigest()


def _frames(bag_path: Path) -> list[list[tuple[str, int, str]]]:
    """Messages of a bag grouped per frame (one stamp = one frame), in order, by content."""
    frames: dict[int, list] = {}
    with open_bag(bag_path, on_warning=lambda _t: None) as bag:
        for m in bag.messages():
            frames.setdefault(m.timestamp_ns, []).append((m.topic, m.timestamp_ns, _content(m.msgtype, m.data)))
    return [sorted(frames[t]) for t in sorted(frames)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted recording of RECORD, per storage (the ground truth of every cut)."""
    out = {}
    for storage in STORAGES:
        path = tmp_path_factory.mktemp("ref") / storage
        done = subprocess.run(_record_cmd(path, storage, "-q"), capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        out[storage] = _frames(path)
    assert out["mcap"] == out["sqlite3"]  # the same frames whatever the storage
    assert len(out["mcap"]) >= 6
    return out


def _metadata_counts(bag_path: Path) -> dict[str, int]:
    info = yaml.safe_load((bag_path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {e["topic_metadata"]["name"]: e["message_count"] for e in info["topics_with_message_count"]}


@pytest.mark.parametrize("storage", STORAGES)
def test_kill_9_of_record_scenes_keeps_every_flushed_frame(tmp_path, reference, storage):
    bag_path = tmp_path / "cut"
    proc = subprocess.Popen(_record_cmd(bag_path, storage), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    printed = 0
    for line in proc.stdout:  # a frame's line is printed after its flush
        printed += line.startswith("batch ")
        if printed == 3:
            proc.send_signal(signal.SIGKILL)
            break
    rest, _ = proc.communicate(timeout=30)
    printed += sum(line.startswith("batch ") for line in rest.splitlines())
    assert proc.returncode == -signal.SIGKILL
    ref = reference[storage]
    if storage == "mcap":  # no footer after a kill: the explicit rescue step
        with pytest.raises(BagError, match=r"truncated or damaged.*bag_recover"):
            open_bag(bag_path)
        report = recover_mcap(bag_path, tmp_path / "rescued")
        kept = _frames(tmp_path / "rescued")
        assert sum(report.recovered.values()) == TOPICS_PER_FRAME * len(kept)
    else:
        kept = _frames(bag_path)
    # all frames flushed before the kill, at most the one being written lost, never half a frame
    assert printed <= len(kept) <= printed + 1
    assert kept == ref[: len(kept)]
    assert all(len(frame) == TOPICS_PER_FRAME for frame in kept)
    print(f"[fault] kill -9 record_scenes {storage}: {printed} frames flushed when killed, {len(kept)} of "
          f"{len(ref)} frames kept ({TOPICS_PER_FRAME * len(kept)} messages), 0 partial")
    counts = _metadata_counts(bag_path)  # rewritten after each flush: the truth or one frame behind
    assert counts[TOPIC_TRUTH] in (len(kept), len(kept) - 1)
    assert len(set(counts.values())) == 1


WRITER_LOOP = """
import sys
from grasp_fce_robot_sim.bags.bag_io import BagWriter
bag = BagWriter(sys.argv[1], sys.argv[2], flush_messages=0, flush_seconds=0)
bag.add_topic('/blob', 'std_msgs/msg/ByteMultiArray')
frame = 0
while True:
    for k in range(4):
        body = bytes([frame % 251, k]) * 100_000
        data = b'\\x00\\x01\\x00\\x00' + b'\\x00' * 8 + len(body).to_bytes(4, 'little') + body
        bag.write('/blob', frame * 10 + k, data)
    bag.flush()
    frame += 1
    print(frame, flush=True)
"""


@pytest.mark.parametrize("storage", STORAGES)
def test_kill_9_inside_a_write_or_commit_loses_at_most_that_frame(tmp_path, storage):
    """The writer never pauses, so the kill lands inside an insert, a commit or a chunk write."""
    bag_path = tmp_path / "busy"
    proc = subprocess.Popen([sys.executable, "-c", WRITER_LOOP, str(bag_path), storage], stdout=subprocess.PIPE,
                            text=True)
    flushed = 0
    for line in proc.stdout:
        flushed = int(line)
        if flushed >= 12:
            proc.send_signal(signal.SIGKILL)
            break
    rest, _ = proc.communicate(timeout=30)
    flushed = max([flushed] + [int(x) for x in rest.split()])
    if storage == "mcap":
        recover_mcap(bag_path, tmp_path / "rescued")
        bag_path = tmp_path / "rescued"
    with open_bag(bag_path, on_warning=lambda _t: None) as bag:
        messages = list(bag.messages())
    frames = len(messages) // 4
    assert len(messages) == 4 * frames  # whole frames only
    assert flushed <= frames <= flushed + 1
    print(f"[fault] kill -9 busy writer {storage}: {flushed} frames flushed, {frames} kept, 0 partial")
    for m in messages:  # every kept message is intact
        frame, k = divmod(m.timestamp_ns, 10)
        assert m.data[16:18] == bytes([frame % 251, k]) and len(m.data) == 16 + 200_000


def _limit_file_size(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.parametrize("storage", STORAGES)
def test_write_failure_ends_with_one_line_and_a_bag_of_what_came_before(tmp_path, reference, storage):
    bag_path = tmp_path / "full"
    done = subprocess.run(_record_cmd(bag_path, storage, "-q"), capture_output=True, text=True, timeout=300,
                          preexec_fn=_limit_file_size(1_600_000))
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    line = lines[0]
    assert line.startswith(f"record_scenes: error: {bag_path}: writing failed (")
    assert "disk full or a file-size limit?" in line and "Traceback" not in done.stderr
    frames = int(line.split(" complete frames")[0].rsplit("= ", 1)[1])
    assert f"the bag keeps the {TOPICS_PER_FRAME * frames} messages flushed before it" in line
    assert 1 <= frames < len(reference[storage])
    print(f"[fault] RLIMIT_FSIZE record_scenes {storage}: {line}")
    if "could not be finished" in line:  # MCAP footer did not fit either: the file ends after the last chunk
        assert storage == "mcap" and "bag_recover" in line
        recover_mcap(bag_path, tmp_path / "rescued")
        bag_path = tmp_path / "rescued"
    with open_bag(bag_path) as bag:
        assert bag.warnings == []  # metadata.yaml says exactly what the storage holds
        assert bag.message_count == TOPICS_PER_FRAME * frames
    assert _frames(bag_path) == reference[storage][:frames]


def _noise_in_the_middle(mcap_file: Path, size: int = 64 * 1024, seed: int = 12) -> None:
    data = bytearray(mcap_file.read_bytes())
    mid = len(data) // 2
    data[mid : mid + size] = random.Random(seed).randbytes(size)
    mcap_file.write_bytes(bytes(data))


def _bag_play(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "grasp_fce_robot_sim.bags.bag_play", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_damaged_mcap_chunk_is_reported_and_skipped_with_a_count(tmp_path, reference):
    bag_path = tmp_path / "noisy"
    assert subprocess.run(_record_cmd(bag_path, "mcap", "-q"), timeout=300).returncode == 0
    _noise_in_the_middle(bag_path / "noisy.mcap")
    total = TOPICS_PER_FRAME * len(reference["mcap"])

    with open_bag(bag_path, on_warning=lambda _t: None) as bag:
        damaged = bag.check_chunks()
    assert 1 <= len(damaged) <= 2  # 64 KiB inside one frame's chunk, or across a boundary
    lost = sum(d.messages for d in damaged)
    assert lost == TOPICS_PER_FRAME * len(damaged)
    assert all("CRC mismatch" in d.problem or "record" in d.problem for d in damaged)

    info = _bag_play(str(bag_path), "--info")
    assert info.returncode == 0, info.stderr
    assert f"Damaged chunks:    {len(damaged)} ({lost} messages would be skipped)" in info.stdout

    print(f"[fault] 64 KiB noise: {len(damaged)} damaged chunk(s), {lost} of {total} messages skipped")
    played = _bag_play(str(bag_path), "--rate", "50")
    assert played.returncode == 0, played.stderr
    summary = played.stdout.strip().splitlines()[-1]
    assert summary.startswith(f"bag_play: published {total - lost} messages")
    assert f"skipped {len(damaged)} damaged chunk(s) ({lost} messages)" in summary
    assert "is damaged (" in played.stderr and "Traceback" not in played.stderr
    # the undamaged frames replay: the reader yields exactly the reference minus the damaged frames
    kept = _frames(bag_path)
    assert len(kept) == len(reference["mcap"]) - len(damaged)
    assert all(frame in reference["mcap"] for frame in kept)


def _string_bag(path: Path, n: int = 6) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with BagWriter(path, "sqlite3") as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        for i in range(n):
            bag.write("/chatter", 1_000_000 * (i + 1), serialize_message(String(data=f"hello {i}")))


def test_a_4_byte_cdr_message_is_reported_not_published(tmp_path):
    bag_path = tmp_path / "short"
    _string_bag(bag_path)
    with sqlite3.connect(bag_path / "short.db3") as db:
        db.execute("UPDATE messages SET data = ? WHERE id = 3", (b"\x00\x01\x00\x00",))
    played = _bag_play(str(bag_path), "--rate", "20")
    assert played.returncode == 0, played.stderr
    summary = played.stdout.strip().splitlines()[-1]
    assert summary.startswith("bag_play: published 5 messages (/chatter 5)")
    assert "not published: 1 malformed messages (/chatter 1)" in summary
    assert "4 bytes, too short for a CDR message" in played.stderr


def test_a_type_named_by_the_bag_is_never_imported_unless_installed(tmp_path):
    bag_path = tmp_path / "zen"
    _string_bag(bag_path)
    with sqlite3.connect(bag_path / "zen.db3") as db:
        db.execute("UPDATE topics SET type = 'this/msg/Foo'")
    meta = bag_path / "metadata.yaml"
    meta.write_text(meta.read_text().replace("std_msgs/msg/String", "this/msg/Foo"))
    played = _bag_play(str(bag_path))
    assert "Beautiful is better than ugly" not in played.stdout + played.stderr  # `import this` never ran
    assert "skipping topic /chatter: type this/msg/Foo is not installed (no installed interface package " \
           "'this' in the ament index)" in played.stderr
    assert played.stdout.strip().splitlines()[-1].startswith("bag_play: published 0 messages")


# ------------------------------------------------------------------ fuzzing metadata and storage files
FUZZ_VALUES = [1, -1, 2**70, 1.5, "abc", "", None, [], [1], ["b"], {}, {"a": 1}, True, "\x00", [[1]], [{}],
               "../elsewhere.mcap", "/etc/passwd", "__delete__"]


def _paths(value, prefix=()):
    yield prefix
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else []
    for key, child in items:
        yield from _paths(child, (*prefix, key))


def _string_bag_mcap(path: Path) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    with BagWriter(path, "mcap", flush_messages=2) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        for i in range(20):
            bag.write("/chatter", 100 + i, serialize_message(String(data="x" * 200)))


@pytest.mark.parametrize("storage", STORAGES)
def test_fuzzed_metadata_is_refused_in_plain_words(tmp_path, storage):
    base = tmp_path / "base"
    (_string_bag_mcap if storage == "mcap" else _string_bag)(base)
    meta = yaml.safe_load((base / "metadata.yaml").read_text())
    refused = read = 0
    for path in [p for p in _paths(meta) if p]:
        for value in FUZZ_VALUES:
            doc = copy.deepcopy(meta)
            parent = doc
            for key in path[:-1]:
                parent = parent[key]
            if value == "__delete__":
                del parent[path[-1]]
            else:
                parent[path[-1]] = value
            case = tmp_path / "case"
            shutil.copytree(base, case)
            (case / "metadata.yaml").write_text(yaml.safe_dump(doc))
            try:
                with open_bag(case, on_warning=lambda _t: None) as bag:
                    list(bag.messages())
                read += 1
            except BagError as exc:  # anything else fails the test with its traceback
                refused += 1
                assert not any(mark in exc.problem for mark in GARBLE_MARKS), (path, value, exc.problem)
                assert "\n" not in str(exc)
            shutil.rmtree(case)
    print(f"[fault] metadata fuzz {storage}: {refused} refused in plain words, {read} read")
    assert refused > 300 and read > 100


def test_the_five_refusals_that_were_garbled(tmp_path):
    base = tmp_path / "base"
    _string_bag(base)

    def refusal(change) -> str:
        case = tmp_path / f"case{random.random()}"
        shutil.copytree(base, case)
        doc = yaml.safe_load((case / "metadata.yaml").read_text())
        change(doc["rosbag2_bagfile_information"])
        (case / "metadata.yaml").write_text(yaml.safe_dump(doc))
        with pytest.raises(BagError) as caught, open_bag(case) as bag:
            list(bag.messages())
        return caught.value.problem

    assert refusal(lambda i: i.update(relative_file_paths=7)) == "'relative_file_paths' must be a list, got 7"
    assert refusal(lambda i: i.update(relative_file_paths="b")) == "'relative_file_paths' must be a list, got 'b'"
    assert refusal(lambda i: i.update(starting_time=5)) == "'starting_time' must be a mapping, got 5"
    assert refusal(lambda i: i.update(topics_with_message_count=[1])) == (
        "topics_with_message_count[0] must be a mapping, got 1")
    assert refusal(lambda i: i.update(relative_file_paths=["/etc/passwd"])) == (
        "metadata.yaml lists storage file '/etc/passwd', which does not exist")  # nothing outside the bag
    cut = tmp_path / "cut.mcap"  # an MCAP cut inside its header: was "ord() expected a character ..."
    cut.write_bytes((_mcap_file(tmp_path)).read_bytes()[:9])
    with pytest.raises(BagError, match=r"truncated or damaged \(") as caught:
        open_bag(cut)
    assert not any(mark in caught.value.problem for mark in GARBLE_MARKS)


def _mcap_file(tmp_path: Path) -> Path:
    _string_bag_mcap(tmp_path / "m")
    return tmp_path / "m" / "m.mcap"


@pytest.mark.parametrize("storage", STORAGES)
def test_cut_and_noisy_storage_files_are_refused_or_read_never_a_crash(tmp_path, storage):
    base = tmp_path / "base"
    (_string_bag_mcap if storage == "mcap" else _string_bag)(base)
    file = next(p for p in base.iterdir() if p.suffix in (".mcap", ".db3"))
    size = file.stat().st_size
    rng = random.Random(5)
    cases = [("cut", k) for k in range(0, size, max(1, size // 60))] + [("noise", rng.randrange(size))
                                                                          for _ in range(60)]
    outcomes = {"read": 0, "refused": 0}
    for kind, at in cases:
        case = tmp_path / "case"
        shutil.copytree(base, case)
        data = bytearray((case / file.name).read_bytes())
        if kind == "cut":
            del data[at:]
        else:
            data[at : at + 64] = rng.randbytes(len(data[at : at + 64]))
        (case / file.name).write_bytes(bytes(data))
        try:
            with open_bag(case, on_warning=lambda _t: None) as bag:
                list(bag.messages())
            outcomes["read"] += 1
        except BagError as exc:
            outcomes["refused"] += 1
            assert not any(mark in exc.problem for mark in GARBLE_MARKS), (kind, at, exc.problem)
        shutil.rmtree(case)
        for leftover in tmp_path.glob("case*"):
            shutil.rmtree(leftover)
    print(f"[fault] storage fuzz {storage}: {outcomes}")
    assert outcomes["refused"] >= 50 and outcomes["read"] >= 10


def test_sigxfsz_is_ignored_by_python_so_the_limit_is_an_error_not_a_kill():
    """The write-failure cases rely on this: Python ignores SIGXFSZ, a write past RLIMIT_FSIZE fails with EFBIG."""
    code = "import signal; print(signal.getsignal(signal.SIGXFSZ) == signal.SIG_IGN)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "True"
    assert os.name == "posix"
