"""Files over DDS in chunks, as the trainer sends a checkpoint to a segmentation node: time to a verified file.

    .venv/bin/python bench/bench_transfer.py [--payloads default,resnet101,map5cm,map3cm] [--paths host,veth]
                                             [--chunk-kb 1024]

Payloads: the committed default checkpoint (13 MB), a DeepLabV3-ResNet101 checkpoint (about 240 MB,
random weights, saved with uda_ros.models.checkpoint), and random bytes of the size of a 300-frame
room's map snapshot at 5 cm (19.2 MiB) and 3 cm (50.9 MiB). Paths: `host`, sender and receiver on
this host with the graph's default DDS settings (LOCALHOST discovery; Fast DDS may use shared
memory); `veth`, each in its own network namespace joined by a veth pair, with SUBNET discovery,
so every byte goes over UDP as between two hosts (no bandwidth limit: a real link adds
size / bandwidth). `veth` needs root. The sender is nodes/messages.FilePublisher (what the trainer
uses), the receiver graph.transfer.Assembler + save + the safe loader (what the segmentation node
uses). Printed per case: publishing time, first publish to verified bytes, writing them (atomic), and
reading the checkpoint with torch.load(weights_only=True).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

TOPIC = "/bench/transfer/chunks"
MAP_MIB = {"map5cm": 19.2, "map3cm": 50.9}


def payload(name: str, tmp: Path) -> Path:
    if name == "default":
        from uda_ros.models.checkpoint import default_checkpoint_path

        return default_checkpoint_path()
    if name == "resnet101":
        from uda_ros.models.checkpoint import save_checkpoint
        from uda_ros.models.registry import REFERENCE_MODEL, build_model

        path = tmp / "resnet101.pt"
        save_checkpoint(build_model(REFERENCE_MODEL, pretrained_backbone=False, num_classes=40), path,
                        model_name=REFERENCE_MODEL, meta={})
        return path
    path = tmp / f"{name}.bin"
    path.write_bytes(os.urandom(int(MAP_MIB[name] * 2**20)))
    return path


def send(path: Path, chunk_kb: int) -> None:
    """Publishes `path` once a receiver is there, prints when it started, then stays until killed (latched)."""
    import rclpy

    from uda_ros.nodes.messages import FilePublisher

    rclpy.init()
    node = rclpy.create_node("bench_transfer_sender")
    while node.count_subscribers(TOPIC) == 0:
        time.sleep(0.05)
    time.sleep(0.5)  # discovery finishes both ways
    sender = FilePublisher(node, TOPIC, chunk_kb * 1024)
    t0 = time.time()
    header = sender.publish(path)
    print(json.dumps({"start": t0, "published": time.time(), "chunks": header.chunks}), flush=True)
    while True:
        time.sleep(1.0)


def receive(out: Path, checkpoint: bool) -> None:
    """Assembles one file, writes it atomically, reads it with the safe loader; prints the times and exits."""
    from uda_ros.nodes.messages import CHUNK, chunk_qos, ros_type
    import rclpy

    from uda_ros.graph.transfer import Assembler, save
    from uda_ros.models.checkpoint import read_checkpoint  # imports torch: not in the load time

    rclpy.init()
    node = rclpy.create_node("bench_transfer_receiver")
    assembler = Assembler(2**31, 60.0)
    done: dict = {}

    def take(raw: bytes) -> None:
        from uda_ros.nodes.messages import decode_chunk
        header, data = decode_chunk(raw, TOPIC)
        if (received := assembler.add(header, data)) is not None:
            done.update(verified=time.time(), data=received.data, sha256=header.sha256)

    node.create_subscription(ros_type(CHUNK), TOPIC, take, chunk_qos(), raw=True)
    deadline = time.monotonic() + 600
    while "verified" not in done and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if "verified" not in done:
        sys.exit("no complete transfer within 600 s")
    save(done.pop("data"), out)
    done["written"] = time.time()
    if checkpoint:
        read_checkpoint(out)
        done["loaded"] = time.time()
    print(json.dumps(done), flush=True)


def run_case(path: Path, name: str, where: str, chunk_kb: int, tmp: Path, pair) -> dict:
    env = {**os.environ, "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
           "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "71"),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST" if where == "host" else "SUBNET"}
    me = [sys.executable, str(Path(__file__).resolve())]
    out = tmp / f"received_{name}_{where}"
    prefix = (lambda side: []) if where == "host" else pair.exec
    checkpoint = ["--checkpoint"] if name in ("default", "resnet101") else []
    receiver = subprocess.Popen([*prefix(1), *me, "--receive", str(out), *checkpoint], env=env, stdout=subprocess.PIPE,
                                text=True)
    sender = subprocess.Popen([*prefix(0), *me, "--send", str(path), "--chunk-kb", str(chunk_kb)], env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        got = json.loads(receiver.communicate(timeout=900)[0].strip().splitlines()[-1])
        sent = json.loads(sender.stdout.readline())
    finally:
        sender.kill()
        sender.wait()
    from uda_ros.graph.transfer import file_sha256

    assert got["sha256"] == file_sha256(path) == file_sha256(out), "the received file differs"
    out.unlink()
    row = {"payload": name, "MiB": path.stat().st_size / 2**20, "path": where, "chunks": sent["chunks"],
           "publish_s": sent["published"] - sent["start"], "transfer_s": got["verified"] - sent["start"],
           "write_s": got["written"] - got["verified"]}
    if "loaded" in got:
        row["load_s"] = got["loaded"] - got["written"]
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--payloads", default="default,resnet101,map5cm,map3cm")
    ap.add_argument("--paths", default="host,veth")
    ap.add_argument("--chunk-kb", type=int, default=1024)
    ap.add_argument("--send", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--receive", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--checkpoint", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.send:
        send(args.send, args.chunk_kb)
        return 0
    if args.receive:
        receive(args.receive, args.checkpoint)
        return 0

    from graph_helpers import NetnsPair

    paths = args.paths.split(",")
    if "veth" in paths and (why := NetnsPair.unavailable()):
        print(f"veth path left out: {why}")
        paths.remove("veth")
    rows = []
    with (tempfile.TemporaryDirectory() as tmp_name,
          NetnsPair() if "veth" in paths else contextlib.nullcontext() as pair):
        tmp = Path(tmp_name)
        for name in args.payloads.split(","):
            path = payload(name, tmp)
            for where in paths:
                rows.append(r := run_case(path, name, where, args.chunk_kb, tmp, pair))
                print(f"{r['payload']:>10} {r['MiB']:7.1f} MiB  {r['path']:>4}  {r['chunks']:4d} chunks  "
                      f"publish {r['publish_s']:6.2f} s  transfer {r['transfer_s']:6.2f} s  write {r['write_s']:5.2f} s"
                      + (f"  load {r['load_s']:5.2f} s" if "load_s" in r else ""), flush=True)
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
