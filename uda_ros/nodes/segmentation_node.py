"""Segmentation node: colour -> Y* on /uda/labels/prediction, with hot-swapped weights.

The network runs in a worker thread on the newest frame (KeepLatest: a slow network drops frames
instead of queueing them). A new checkpoint is loaded in a background thread and swapped in under
the predictor's lock, so the stream never waits for a load. It comes two ways, both latched (a
restarted node comes back with the newest model): its path on /uda/model/update, used when the file
is on this host, and its bytes in chunks on /uda/model/update/chunks (graph/transfer.py), for a
trainer on another host. The chunks name the trainer's path and the file's SHA-256: a file at that
path (or one received before) with that hash is loaded as it is; otherwise the chunks are assembled,
verified, written atomically to RUN_DIR/segmentation/models/<sha256>.pt and loaded from there. A
transfer that is corrupt or stops halfway is logged and dropped, and the current model stays.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.graph.keep_latest import KeepLatest
from uda_ros.graph.params.segmentation import SegmentationParams
from uda_ros.graph.transfer import Assembler, ChunkHeader, file_sha256, local_copy, save
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import CHUNK, LabelPublisher, chunk_qos, decode, decode_chunk, state_qos
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.parameters import set_torch_threads
from uda_ros.nodes.runtime import guarded, report_progress, run


@dataclass
class _Update:
    """A checkpoint to swap in: a file here (sha256 None: from a path message, so unchecked), or received bytes."""

    path: Path
    sha256: str | None = None
    data: bytearray | None = None


class SegmentationNode(UdaNode[SegmentationParams]):
    def __init__(self) -> None:
        super().__init__("segmentation_node", SegmentationParams)
        p = self.params
        from uda_ros.models.checkpoint import load_source_model
        from uda_ros.models.predictor import Predictor

        set_torch_threads(p.torch_threads)
        self.model_path, net, _ = load_source_model(p.model, p.device)
        self.model_sha256 = file_sha256(self.model_path)
        self.predictor = Predictor(net, device=p.device)
        self.get_logger().info(f"model {self.model_path} on {p.device}")

        self._frames: KeepLatest[tuple[str, codec.Msg, np.ndarray | None, float]] = KeepLatest()
        self._updates: KeepLatest[_Update] = KeepLatest()
        self._models_dir = Path(p.run_dir) / "segmentation" / "models"
        self._assembler = Assembler(int(p.model_transfer_max_mb * 2**20), p.model_transfer_timeout_s,
                                    log=self.get_logger().info)
        self._offered: set[str] = set()  # transfers whose local copy was looked for
        self.processed = 0
        self.latency_s = 0.0  # summed receive-to-publish time of processed frames
        self.segment_s = 0.0  # summed network time, as `uda-ros adapt` times its segment stage
        self.swaps = 0
        self._pub = LabelPublisher(self, p.prediction_topic, self.stream_qos, color=p.color_labels)
        self.start_worker(self._segment_loop, "segment")
        self.start_worker(self._swap_loop, "swap")
        topic, msgtype = p.color_input
        self.subscribe(msgtype, topic, self._on_color(topic, msgtype))
        self.subscribe(codec.STRING, p.model_update_topic, self._on_update, state_qos())
        self.subscribe(CHUNK, p.model_chunks_topic, self._on_chunk, chunk_qos())
        self.create_timer(1.0, guarded(self, self.warn, p.model_chunks_topic, self._expire))
        self.create_timer(p.log_period_s, self._report)
        report_progress(self, Path(p.run_dir), lambda: {"segmented": self.processed, "swaps": self.swaps,
                                                     "received": self._frames.received,
                                                     "dropped": self._frames.dropped,
                                                     "segment_s": round(self.segment_s, 2),
                                                     "model_sha256": self.model_sha256})

    def _on_color(self, topic: str, msgtype: str):
        def take(raw: bytes) -> None:
            # Checked here, not in the worker: a malformed frame must not displace a good one from KeepLatest. A raw
            # image decodes to a view of the message (cheap); a compressed one's pixels are decoded in the worker.
            msg = decode(raw, msgtype, topic)
            if msgtype == codec.IMAGE:
                rgb = codec.decode_color(msg, topic)
            elif codec.compressed_kind(msg.format) is None:
                raise InputError(f"{topic}: compressed image format {msg.format!r} is not supported (jpeg or png)")
            else:
                rgb = None
            self._frames.put((topic, msg, rgb, time.monotonic()))
        return take

    def _on_update(self, raw: bytes) -> None:
        topic = self.params.model_update_topic
        path = decode(raw, codec.STRING, topic).data
        try:
            if not path or Path(path) == self.model_path:
                return
            here = Path(path).is_file()
        except (OSError, ValueError) as exc:  # e.g. a name too long for the file system, or a NUL byte in it
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise InputError(f"{topic}: {path[:60]!r}{'...' if len(path) > 60 else ''} ({len(path)} characters) is "
                             f"not a usable path ({type(exc).__name__}: {why}); the current model stays") from None
        if here:
            self._updates.put(_Update(Path(path)))
        else:
            self.get_logger().info(f"{path} is not on this host; its bytes come on {self.params.model_chunks_topic}")

    def _received_path(self, header: ChunkHeader) -> Path:
        return self._models_dir / f"{header.sha256[:16]}.pt"

    def _on_chunk(self, raw: bytes) -> None:
        header, data = decode_chunk(raw, self.params.model_chunks_topic)
        if header.sha256 == self.model_sha256:
            return
        if header.sha256 not in self._offered:
            self._offered.add(header.sha256)
            # The trainer's own file (same host) or one received before (a restart): the swap loop checks its
            # hash while the chunks keep coming, and stops their assembly if it matches.
            local = local_copy(header, Path(header.path), self._received_path(header))
            if local is not None:
                self._updates.put(_Update(local, header.sha256))
        received = self._assembler.add(header, data)
        if received is not None:
            self.get_logger().info(f"received {header.describe()} on {self.params.model_chunks_topic} in "
                                   f"{received.seconds:.1f} s")
            self._updates.put(_Update(self._received_path(header), header.sha256, received.data))

    def _expire(self) -> None:
        if (text := self._assembler.expire()) is not None:
            self.warn(self.params.model_chunks_topic, f"{text}; keeping {self.model_path}")

    def _segment_loop(self) -> None:
        while not self.stopping.is_set():
            item = self._frames.get(timeout=0.5)
            if item is None:
                continue
            topic, msg, rgb, received = item
            try:
                rgb = codec.decode_color(msg, topic) if rgb is None else rgb
                t0 = time.perf_counter()
                labels = self.predictor.predict(rgb)
                self.segment_s += time.perf_counter() - t0
                self._pub.publish(labels, codec.stamp_ns(msg), msg.header.frame_id)
            except (InputError, ValueError) as exc:
                self.warn(topic, str(exc))
                continue
            self.processed += 1
            self.latency_s += time.monotonic() - received

    def _swap_loop(self) -> None:
        from uda_ros.models.checkpoint import read_checkpoint

        while not self.stopping.is_set():
            update = self._updates.get(timeout=0.5)
            if update is None or (update.sha256 is not None and update.sha256 == self.model_sha256):
                continue
            path, t0 = update.path, time.perf_counter()
            try:
                if update.data is not None:
                    save(update.data, path)
                elif update.sha256 is not None and (found := file_sha256(path)) != update.sha256:
                    self.get_logger().info(f"{path} here is not the trainer's file (sha256 {found[:12]}, not "
                                           f"{update.sha256[:12]}); waiting for its bytes on "
                                           f"{self.params.model_chunks_topic}")
                    continue
                sha256 = update.sha256 or file_sha256(path)
                self._assembler.ignore(sha256)  # the rest of its chunks, if they are still coming, is not needed
                self.predictor.swap_weights(read_checkpoint(path))
            except (InputError, ValueError, RuntimeError, OSError) as exc:
                self.warn("model update", f"{path}: not swapped in: {exc}")
                continue
            self.model_path, self.model_sha256 = path, sha256
            self.swaps += 1
            self.get_logger().info(f"swapped in {path} (loaded in {time.perf_counter() - t0:.2f} s, stream not paused)")
            # Only the model in use is kept of those received: a restart finds it, and rounds do not fill the disk.
            for old in self._models_dir.glob("*.pt"):
                if old != path:
                    old.unlink(missing_ok=True)

    def _report(self) -> None:
        f = self._frames
        mean_ms = 1000 * self.latency_s / self.processed if self.processed else float("nan")
        receiving = ""
        if (transfer := self._assembler.progress()) is not None:
            header, have = transfer
            receiving = f"; receiving {header.describe()}: {have} of {header.chunks} chunks"
        self.get_logger().info(
            f"frames received {f.received}, segmented {self.processed}, dropped {f.dropped} "
            f"({100 * f.drop_rate():.1f}% keep-latest), mean latency {mean_ms:.0f} ms, model {self.model_path.name}"
            f"{receiving}")


def main(args: list[str] | None = None) -> None:
    run(SegmentationNode, args)


if __name__ == "__main__":
    main()
