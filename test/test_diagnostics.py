"""/diagnostics over DDS: every running node reports one DiagnosticStatus a second, and the recorder records them."""

from __future__ import annotations

import time

import pytest

from graph_helpers import Graph, recorded
from uda_ros.graph import TOPIC_DIAGNOSTICS

NODES = ("mapping_node", "segmentation_node", "bag_recorder_node")
KEYS = {"frames in", "frames out", "dropped", "queue", "warnings", "errors", "last error", "last error age s"}


@pytest.mark.ros
def test_idle_nodes_report_ok_on_diagnostics_and_the_recorder_records_them(tmp_path, random_model, monkeypatch):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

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
        _, status = latest[name]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == DiagnosticStatus.OK, (name, status.message, values)
        assert set(values) == KEYS and values["frames in"] == values["frames out"] == values["errors"] == "0"
        assert status.hardware_id
        times = arrivals[name]
        assert 0.5 < (times[-1] - times[0]) / (len(times) - 1) < 2.0, (name, times)  # about once a second
    names = {s.name for m in recorded(rec)[TOPIC_DIAGNOSTICS] for s in m.status}
    assert set(NODES) <= names, names
