"""The launch file starts what scripts/run_pipeline.py starts (one description), and the RViz and
Foxglove views name topics the nodes really publish. `launch` is not in the wheel set here, so the
launch file runs against recording stand-ins for launch/launch_ros."""

from __future__ import annotations

import importlib.util
import json
import sys
import tempfile
import types
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "grasp_fce_robot_sim"
LAUNCH = PKG / "launch" / "sorting_line.launch.py"
sys.path.insert(0, str(ROOT / "scripts"))


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch(monkeypatch):
    launch = types.ModuleType("launch")
    launch.LaunchDescription = _Recorded
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = _Recorded
    actions.OpaqueFunction = _Recorded
    subs = types.ModuleType("launch.substitutions")

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    subs.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = _Recorded
    for name, module in {"launch": launch, "launch.actions": actions, "launch.substitutions": subs,
                         "launch_ros": launch_ros, "launch_ros.actions": ros_actions}.items():
        monkeypatch.setitem(sys.modules, name, module)


def _load_launch(monkeypatch, tmp_path):
    _stub_launch(monkeypatch)
    # the launch file writes each node's overrides to a temporary parameter file (for ros2 launch, whose
    # nodes read it after the launch file returns): in the test's own directory, not left in /tmp
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    spec = importlib.util.spec_from_file_location("sorting_line_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launch_file_starts_the_runners_nodes_with_the_same_files(monkeypatch, tmp_path):
    import run_pipeline

    launch = _load_launch(monkeypatch, tmp_path)
    description = launch.generate_launch_description()
    declared = {a.args[0]: a.kwargs["default_value"] for a in description.args[0] if a.args}
    assert set(declared) == {"namespace", "method", "evaluator_config", "family", "seed", "batches", "clusters",
                             "time_scale", "closed_loop"}
    context = dict(declared, namespace="/line2", method="existing_fce", family="position_constraints", seed="4",
                   time_scale="0.0")
    opaque = description.args[0][-1]
    nodes = opaque.kwargs["function"](context)
    launched = {n.kwargs["name"]: n.kwargs for n in nodes}

    args = run_pipeline.parse_args(["--family", "position_constraints", "--seed", "4", "--batches", "3"])
    monkeypatch.setattr(run_pipeline, "start_process", lambda cmd, log: cmd)
    runner = run_pipeline.start_evaluation_nodes("existing_fce", tmp_path)
    runner["robot_sim_node"] = run_pipeline.start_robot("existing_fce", args, tmp_path)
    assert set(launched) == set(runner) == {"evaluator_node", "perception_node", "robot_sim_node"}
    for name, cmd in runner.items():
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
        kw = launched[name]
        assert Path(cmd[0]).name == kw["executable"] and kw["package"] in cmd[0]
        assert kw["namespace"] == "/line2"
        # the shipped files in the same order, then the run's overrides with the same content
        shipped = [Path(f).name for f in files if Path(f).parent.name == "config"]
        assert [Path(f).name for f in kw["parameters"]][:len(shipped)] == shipped
        if name != "perception_node":
            runner_over = yaml.safe_load(Path(files[-1]).read_text())
            launch_over = yaml.safe_load(Path(kw["parameters"][-1]).read_text())
            assert runner_over == launch_over and list(launch_over) == [f"/**/{name}"]
    assert yaml.safe_load(Path(launched["evaluator_node"]["parameters"][-1]).read_text())[
        "/**/evaluator_node"]["ros__parameters"] == {"method": "existing_fce"}


def _view_topics() -> set[str]:
    rviz = yaml.safe_load((PKG / "rviz" / "sorting_line.rviz").read_text())
    topics = {d["Topic"]["Value"] for d in rviz["Visualization Manager"]["Displays"] if "Topic" in d}
    layout = json.loads((PKG / "rviz" / "sorting_line.foxglove.json").read_text())
    for panel in layout["configById"].values():
        topics |= set(panel.get("topics", {}))
        for key in ("topicPath", "topicToRender"):
            if key in panel:
                topics.add(panel[key])
        if "imageMode" in panel:
            topics.add(panel["imageMode"]["imageTopic"])
        for path in panel.get("paths", []):
            topics.add(path["value"].split(".")[0])
    return topics


@pytest.mark.ros
def test_the_views_name_topics_the_nodes_publish(ros_context, spin):
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from grasp_fce_evaluator.evaluator_node import EvaluatorNode
    from grasp_fce_perception.perception_node import PerceptionNode
    from grasp_fce_robot_sim.robot_sim_node import RobotSimNode

    sim = RobotSimNode(context=ros_context, parameter_overrides=[Parameter("cycle.batches", value=1),
                                                                   Parameter("render.enabled", value=False)])
    nodes = [EvaluatorNode(context=ros_context), PerceptionNode(context=ros_context), sim]
    try:
        published = set()
        for node in nodes:
            published |= {name for name, _ in node.get_publisher_names_and_types_by_node(
                node.get_name(), node.get_namespace())}
        topics = _view_topics()
        assert {"/fce/markers", "/perception/grasp_order_image", "/perception/debug_image", "/robot/markers"} <= topics
        assert topics <= published, f"views name topics nobody publishes: {sorted(topics - published)}"
    finally:
        for node in nodes:
            node.destroy_node()


@pytest.mark.ros
@pytest.mark.slow
def test_the_described_pipeline_runs_in_a_namespace(ros_context, spin, tmp_path):
    """The three nodes started from line_description under /line_t rank on /line_t/fce/grasp_targets."""
    import subprocess

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from grasp_fce_msgs.msg import GraspTargetArray
    from grasp_fce_robot_sim.line_description import command, cycle_overrides, line_nodes, override_document

    procs = []
    got: list[GraspTargetArray] = []
    root_got: list[GraspTargetArray] = []
    probe = rclpy.create_node("namespace_pipeline_probe", context=ros_context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    probe.create_subscription(GraspTargetArray, "/line_t/fce/grasp_targets", got.append, qos)
    probe.create_subscription(GraspTargetArray, "/fce/grasp_targets", root_got.append, qos)
    try:
        for node in line_nodes("improved_fce", cycle_overrides(1, "robot_pose", 2, time_scale=0.0)):
            override = None
            if node.overrides:
                override = tmp_path / f"{node.name}.yaml"
                override.write_text(yaml.safe_dump(override_document(node)))
            cmd = command(node, ROOT / "install", ROOT / "config", override, namespace="/line_t")
            procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        probe_executor = _executor(ros_context, probe)
        found = spin(probe_executor, lambda: bool(got), timeout=120.0)
        probe_executor.shutdown()
        assert found, "no targets on /line_t/fce/grasp_targets"
        assert got[0].targets and root_got == []
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        probe.destroy_node()


def _executor(context, node):
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return executor


def test_the_runner_and_the_launch_file_take_the_calibrated_evaluator_file(monkeypatch, tmp_path):
    import run_pipeline

    args = run_pipeline.parse_args(["--evaluator-config", "evaluator_calibrated.yaml"])
    monkeypatch.setattr(run_pipeline, "start_process", lambda cmd, log: cmd)
    cmd = run_pipeline.start_evaluation_nodes("improved_fce", tmp_path, args.evaluator_config)["evaluator_node"]
    files = [Path(cmd[i + 1]).name for i, a in enumerate(cmd) if a == "--params-file"]
    assert files[0] == "evaluator_calibrated.yaml"
    launch = _load_launch(monkeypatch, tmp_path)
    context = {k: v.kwargs["default_value"] for k, v in
               ((a.args[0], a) for a in launch.generate_launch_description().args[0] if a.args)}
    context["evaluator_config"] = "evaluator_calibrated.yaml"
    evaluator = next(n for n in launch.nodes_for(context) if n["name"] == "evaluator_node")
    assert Path(evaluator["parameters"][0]).name == "evaluator_calibrated.yaml"
    with pytest.raises(SystemExit):
        run_pipeline.parse_args(["--evaluator-config", str(tmp_path / "missing.yaml")])
