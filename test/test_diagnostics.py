"""/diagnostics over DDS: every running node reports one DiagnosticStatus a second (OK idle, WARN after a bad
message), and the recorder records them."""

from __future__ import annotations

import time

import pytest

from graph_helpers import Graph, recorded
from uda_ros.constants import TOPIC_COLOR
from uda_ros.graph import TOPIC_DIAGNOSTICS

NODES = ("mapping_node", "segmentation_node", "bag_recorder_node")
KEYS = {"frames in", "frames out", "dropped", "queue", "warnings", "errors", "last error", "last error age s"}


@pytest.mark.ros
def test_nodes_report_ok_idle_and_warn_after_a_bad_message_and_the_recorder_records_it(tmp_path, random_model,
                                                                                       monkeypatch):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import Image

    run, rec = tmp_path / "run", tmp_path / "recorded"
    g = Graph(tmp_path)
    latest: dict[str, tuple[float, DiagnosticStatus]] = {}
    arrivals: dict[str, list[float]] = {}
    try:
        g.start("segmentation_node", f"model:={random_model}", f"run_dir:={run}")
        g.start("mapping_node", f"run_dir:={run}")
        g.start("bag_recorder_node", f"output:={rec}", f"topics:=[{TOPIC_DIAGNOSTICS}]")
        probe = g.probe_node(monkeypatch, "diagnostics_probe")
        try:
            def take(msg: DiagnosticArray) -> None:
                for status in msg.status:
                    latest[status.name] = (time.monotonic(), status)
                    arrivals.setdefault(status.name, []).append(time.monotonic())

            probe.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, take, 10)
            deadline = time.monotonic() + 45.0
            while time.monotonic() < deadline and not all(len(arrivals.get(n, [])) >= 3 for n in NODES):
                rclpy.spin_once(probe, timeout_sec=0.2)
            idle = dict(latest)
            # A colour image the segmentation node cannot use: skipped with a warning, and the node says WARN.
            bad = probe.create_publisher(Image, TOPIC_COLOR, 10)
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline and latest["segmentation_node"][1].level != DiagnosticStatus.WARN:
                bad.publish(Image(height=2, width=2, encoding="yuv422", step=4, data=bytes(8)))
                rclpy.spin_once(probe, timeout_sec=0.5)
            warned = latest["segmentation_node"][1]
        finally:
            probe.destroy_node()
            rclpy.try_shutdown()
        g.wait_log("bag_recorder_node", f"recording {TOPIC_DIAGNOSTICS}", 10)
        time.sleep(1.5)
    finally:
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}

    assert set(NODES) <= set(latest), (sorted(latest), {n: g.log(n)[-1500:] for n in NODES})
    for name in NODES:
        _, status = idle[name]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == DiagnosticStatus.OK, (name, status.message, values)
        assert set(values) == KEYS and values["frames in"] == values["frames out"] == values["errors"] == "0"
        assert status.hardware_id
        times = arrivals[name]
        assert 0.5 < (times[-1] - times[0]) / (len(times) - 1) < 2.0, (name, times)  # about once a second
    values = {kv.key: kv.value for kv in warned.values}
    assert warned.level == DiagnosticStatus.WARN and TOPIC_COLOR in warned.message, (warned.message, values)
    assert int(values["warnings"]) >= 1 and values["errors"] == "0"
    names = {s.name for m in recorded(rec)[TOPIC_DIAGNOSTICS] for s in m.status}
    assert set(NODES) <= names, names
