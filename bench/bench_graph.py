"""Node-graph benchmark: sustained input rate, camera-to-prediction latency, hot-swap gap, CPU and memory per node.

Starts the per-frame part of the graph (segmentation, mapping, render, refine, trainer), each its
own process on loopback DDS in a private domain, and plays the camera itself: simulated frames
at a fixed rate, one rate after another. Prints, per rate, how many frames got a prediction and
were integrated, the latency from publishing to the prediction (and to the map's acknowledgement)
and the nodes' CPU; then the highest rate the graph sustains (>= 95 % of the frames predicted and
integrated and the latency not growing over the run, i.e. no queue building up), the prediction
gap while the segmentation node swaps in new weights, and CPU and memory per node.

--foxglove runs it all twice, side by side: without and with the Foxglove bridge node serving the
graph to a viewer (a WebSocket client here, subscribed to every channel the bridge offers), and
prints both runs' figures next to each other.

    .venv/bin/python bench/bench_graph.py [--size 320x240] [--frames 40] [--rates 2,4,8,12,16] [--model CKPT] [--foxglove]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = ["segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node"]


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", default="320x240", help="image WIDTHxHEIGHT (default 320x240)")
    p.add_argument("--frames", type=int, default=40, help="frames per rate (default 40)")
    p.add_argument("--rates", default="2,4,8,12,16", help="input rates in Hz to try, ascending (default 2,4,8,12,16)")
    p.add_argument("--model", type=Path, help="checkpoint (default: the committed model, else a random one)")
    p.add_argument("--foxglove", action="store_true", help="also run with the Foxglove bridge and a viewer; side by side")
    return p.parse_args()


class Camera:
    """In-process rclpy node that publishes frames and times the graph's answers."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from uda_ros.nodes import messages

        self.messages = messages
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("bench_camera", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.pubs: dict = {}
        self.sent: dict[int, float] = {}
        self.predicted: dict[int, float] = {}
        self.integrated: dict[int, float] = {}
        self._lock = threading.Lock()
        self._listen("/uda/labels/prediction", "sensor_msgs/msg/Image", self.predicted)
        self._listen("/uda/map/integrated", "std_msgs/msg/Header", self.integrated)

    def _listen(self, topic: str, msgtype: str, into: dict) -> None:
        from uda_ros.io import image_codec as codec

        def take(raw: bytes) -> None:
            stamp = self.messages.stamp_of(codec.deserialize(raw, msgtype))
            with self._lock:
                into[stamp] = time.monotonic()

        self.node.create_subscription(self.messages.ros_type(msgtype), topic, take, self.messages.stream_qos(100), raw=True)

    def publisher(self, topic: str, msgtype: str):
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(self.messages.ros_type(msgtype), topic, self.messages.stream_qos(10))
        return self.pubs[topic]

    def spin(self, seconds: float, until=None) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (until and until()):
            self.executor.spin_once(timeout_sec=0.02)

    def play(self, frames: list[list[tuple[str, str, bytes]]], stamps: list[int], rate: float) -> None:
        """Publish each frame's messages at `rate` Hz from a thread while this thread spins."""
        def run() -> None:
            t0 = time.monotonic()
            for i, (messages, stamp) in enumerate(zip(frames, stamps, strict=True)):
                time.sleep(max(0.0, t0 + i / rate - time.monotonic()))
                with self._lock:
                    self.sent[stamp] = time.monotonic()
                for topic, msgtype, raw in messages:
                    self.publisher(topic, msgtype).publish(raw)

        thread = threading.Thread(target=run)
        thread.start()
        while thread.is_alive():
            self.spin(0.1)

    def drain(self, stamps: list[int], timeout: float = 10.0) -> None:
        """Let the graph finish the frames still in flight (frames it dropped never arrive)."""
        self.spin(timeout, until=lambda: all(s in self.integrated for s in stamps))

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.shutdown()


class Viewer:
    """A Foxglove client, as the app is: subscribes to every channel the bridge advertises, counts the messages."""

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None)
        self.counts: collections.Counter[str] = collections.Counter()
        self._topics: dict[int, str] = {}
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for data in self.ws:
                if isinstance(data, str):
                    msg = json.loads(data)
                    if msg["op"] == "advertise":
                        new = {c["id"]: c["topic"] for c in msg["channels"]}
                        self._topics.update(new)
                        # Subscription id = channel id, so message data names its channel.
                        self.ws.send(json.dumps({"op": "subscribe",
                                                 "subscriptions": [{"id": i, "channelId": i} for i in new]}))
                elif data[0] == 0x01:  # message data: opcode, subscription id, log time, payload
                    self.counts[self._topics.get(struct.unpack_from("<I", data, 1)[0], "?")] += 1
        except ConnectionClosed:
            pass

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5.0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sim_frames(width: int, height: int, n: int):
    """n simulated target-domain frames (restamped for each use)."""
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import iter_frames

    return list(iter_frames(SimConfig(domain="target", seed=100, frames=n, width=width, height=height)))


def messages(frame, stamp: int) -> list[tuple[str, str, bytes]]:
    from uda_ros.io import image_codec as codec
    from uda_ros.nodes.messages import encode

    out = [("/camera/color/camera_info", codec.CAMERA_INFO, encode(codec.encode_camera_info(frame.intrinsics, stamp))),
           ("/camera/depth/image_raw", codec.IMAGE, encode(codec.encode_depth(frame.depth, stamp, "32FC1")))]
    if frame.pose is not None:
        out.append(("/camera/pose", codec.POSE_STAMPED, encode(codec.encode_pose(frame.pose, stamp))))
    out.append(("/camera/color/image_raw", codec.IMAGE, encode(codec.encode_color(frame.rgb, stamp))))
    return out


def model_path(arg: Path | None, tmp: Path) -> Path:
    from uda_ros.models.checkpoint import default_checkpoint_path, save_checkpoint
    from uda_ros.models.registry import DEFAULT_MODEL, build_model

    if arg is not None:
        return arg
    if default_checkpoint_path().is_file():
        return default_checkpoint_path()
    path = tmp / "random.pt"
    save_checkpoint(build_model(DEFAULT_MODEL, pretrained_backbone=False), path, model_name=DEFAULT_MODEL, meta={})
    print(f"(no committed model: using a randomly initialised {DEFAULT_MODEL})")
    return path


def bench(args: argparse.Namespace, frames: list, model: Path, tmp: Path, *, foxglove: bool) -> dict:
    """One run of the graph over every rate; prints as it goes and returns the summary figures."""
    import psutil

    rates = [float(r) for r in args.rates.split(",")]
    domain = random.Random(f"{os.getpid()}-{foxglove}").randint(101, 230)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "PYTHONUNBUFFERED": "1"}
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION")})
    tmp = tmp / ("foxglove" if foxglove else "plain")
    tmp.mkdir()
    print(f"\n== {'with' if foxglove else 'without'} the Foxglove bridge (ROS_DOMAIN_ID={domain}, logs in {tmp})")
    port = free_port()
    # The mesh is built only for subscribers: without a viewer the mapper never makes one.
    params = {"segmentation_node": [f"model:={model}", "log_period_s:=2.0"],
              "mapping_node": [f"mesh_period_s:={5.0 if foxglove else 0.0}", "snapshot_every:=0"],
              "trainer_node": [f"model:={model}"], "foxglove_bridge_node": [f"port:={port}"]}
    procs = {}
    for node in NODES + (["foxglove_bridge_node"] if foxglove else []):
        cmd = [sys.executable, "-m", f"uda_ros.nodes.{node}", "--ros-args", "-p", f"run_dir:={tmp / 'run'}"]
        for p in params.get(node, []):
            cmd += ["-p", p]
        procs[node] = subprocess.Popen(cmd, env=env, stdout=open(tmp / f"{node}.log", "w"), stderr=subprocess.STDOUT)
    cam = Camera(domain)
    viewer = None
    stamp = 1_000_000_000
    result: dict = {}
    try:
        if foxglove:
            deadline = time.monotonic() + 120
            while "Foxglove WebSocket server" not in (tmp / "foxglove_bridge_node.log").read_text():
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the bridge did not start: {tmp / 'foxglove_bridge_node.log'}")
                time.sleep(0.5)
            viewer = Viewer(port)
        warm = [messages(frames[0], stamp)]
        color = cam.publisher("/camera/color/image_raw", "sensor_msgs/msg/Image")
        depth = cam.publisher("/camera/depth/image_raw", "sensor_msgs/msg/Image")
        # Segmentation, refine and trainer take colour (and the bridge, once the viewer watches it).
        cam.spin(300.0, until=lambda: color.get_subscription_count() >= 3 + foxglove and depth.get_subscription_count() >= 2)
        cam.spin(3.0)
        cam.play(warm, [stamp], 1.0)  # first inference and first integration are slow
        cam.drain([stamp], 60.0)
        ps = {n: psutil.Process(p.pid) for n, p in procs.items()}
        usage: dict[float, dict[str, float]] = {}
        sustained = None
        latency: dict[float, tuple[float, float]] = {}
        print(f"\n{'rate Hz':>8} {'predicted':>10} {'integrated':>11} {'latency ms p50/p95':>20} "
              f"{'to map ms p50':>14} {'latency trend':>14}  CPU % per node")
        for rate in rates:
            stamps = [stamp + int((i + 1) * 1e9 / rate) for i in range(len(frames))]
            stamp = stamps[-1] + 10**9
            for p in ps.values():
                p.cpu_percent(None)
            cam.play([messages(f, s) for f, s in zip(frames, stamps, strict=True)], stamps, rate)
            usage[rate] = {n: p.cpu_percent(None) for n, p in ps.items()}  # over the time frames came in
            cam.drain(stamps)
            lat = [cam.predicted[s] - cam.sent[s] for s in stamps if s in cam.predicted]
            to_map = [cam.integrated[s] - cam.sent[s] for s in stamps if s in cam.integrated]
            pred_frac = len(lat) / len(stamps)
            map_frac = len(to_map) / len(stamps)
            k = max(1, len(lat) // 4)
            trend = statistics.mean(lat[-k:]) / statistics.mean(lat[:k]) if lat else float("nan")
            ok = pred_frac >= 0.95 and map_frac >= 0.95 and trend < 2.0
            sustained = rate if ok else sustained
            q = statistics.quantiles(lat, n=20) if len(lat) >= 2 else [float("nan")] * 19
            latency[rate] = (1000 * statistics.median(lat) if lat else float("nan"), 1000 * q[18])
            print(f"{rate:8.1f} {100 * pred_frac:9.0f}% {100 * map_frac:10.0f}% "
                  f"{1000 * statistics.median(lat) if lat else float('nan'):10.0f} / {1000 * q[18]:5.0f} "
                  f"{1000 * statistics.median(to_map) if to_map else float('nan'):14.0f} {trend:13.2f}x  "
                  + " ".join(f"{n.split('_')[0]} {v:.0f}" for n, v in usage[rate].items()))
            if not ok:
                break

        # Hot swap: predictions keep coming while the node loads and swaps in a checkpoint.
        rate = sustained or rates[0]
        stamps = [stamp + int((i + 1) * 1e9 / rate) for i in range(len(frames))]
        stamp = stamps[-1] + 10**9
        swap_at = {}
        copy = tmp / "swap.pt"  # another path, so the node really loads and swaps
        copy.write_bytes(model.read_bytes())
        update = cam.node.create_publisher(cam.messages.ros_type("std_msgs/msg/String"), "/uda/model/update",
                                           cam.messages.latched_qos())

        def swap() -> None:
            time.sleep(len(frames) / rate / 3)
            swap_at["t"] = time.monotonic()
            update.publish(cam.messages.string(str(copy)))

        threading.Thread(target=swap, daemon=True).start()
        cam.play([messages(f, s) for f, s in zip(frames, stamps, strict=True)], stamps, rate)
        cam.drain(stamps)
        times = sorted(cam.predicted[s] for s in stamps if s in cam.predicted)
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        swapped = "swapped in" in (tmp / "segmentation_node.log").read_text()
        near = [g for a, g in zip(times, gaps, strict=False) if swap_at and abs(a - swap_at["t"]) < 3.0]
        print(f"\nhighest sustained input rate: {sustained if sustained else '< ' + str(rates[0])} Hz "
              f"(tried {', '.join(f'{r:g}' for r in rates)})")
        print(f"hot swap at {rate:g} Hz: {'swapped' if swapped else 'NOT swapped'}; largest prediction gap within 3 s "
              f"of the swap {1000 * max(near) if near else float('nan'):.0f} ms vs median gap "
              f"{1000 * statistics.median(gaps) if gaps else float('nan'):.0f} ms (nominal {1000 / rate:.0f} ms)")
        print("\nper node: CPU % at the highest sustained rate, memory (RSS)")
        for n, p in ps.items():
            cpu = usage.get(sustained or rates[0], {}).get(n, float("nan"))
            print(f"  {n:20s} CPU {cpu:5.0f} %   RSS {p.memory_info().rss / 2**20:6.0f} MB")
        result = {"sustained": sustained, "latency": latency, "rss": {n: p.memory_info().rss / 2**20 for n, p in ps.items()},
                  "cpu": usage.get(sustained or rates[0], {}),
                  "swap_gap_ms": 1000 * max(near) if near else float("nan")}
        if viewer is not None:
            result["viewer"] = dict(viewer.counts)
            print("viewer received: " + ", ".join(f"{t} {n}" for t, n in sorted(viewer.counts.items())))
    finally:
        if viewer is not None:
            viewer.close()
        cam.close()
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
    return result


def main() -> None:
    import psutil

    args = parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    tmp = Path(tempfile.mkdtemp(prefix="bench_graph_"))
    model = model_path(args.model, tmp)
    print(f"graph benchmark: {width}x{height}, {args.frames} frames per rate, model {model.name}, "
          f"{psutil.cpu_count()} CPUs")
    frames = sim_frames(width, height, args.frames)
    runs = {"without": bench(args, frames, model, tmp, foxglove=False)}
    if args.foxglove:
        runs["with Foxglove"] = bench(args, frames, model, tmp, foxglove=True)
        print_side_by_side(runs)
    print(f"(node logs in {tmp})")


def print_side_by_side(runs: dict[str, dict]) -> None:
    names = list(runs)
    rows = [("highest sustained rate (Hz)", [f"{r.get('sustained') or 0:g}" for r in runs.values()])]
    for rate in sorted({rate for r in runs.values() for rate in r.get("latency", {})}):
        rows.append((f"latency p50 / p95 at {rate:g} Hz (ms)",
                     [("%.0f / %.0f" % r["latency"][rate]) if rate in r.get("latency", {}) else "-" for r in runs.values()]))
    rows.append(("hot-swap gap (ms)", [f"{r.get('swap_gap_ms', float('nan')):.0f}" for r in runs.values()]))
    for node in dict.fromkeys(n for r in runs.values() for n in r.get("cpu", {})):
        rows.append((f"CPU % {node}", [f"{r['cpu'][node]:.0f}" if node in r.get("cpu", {}) else "-" for r in runs.values()]))
    print("\n| | " + " | ".join(names) + " |\n|---|" + "---:|" * len(names))
    for label, values in rows:
        print(f"| {label} | " + " | ".join(values) + " |")


if __name__ == "__main__":
    main()
