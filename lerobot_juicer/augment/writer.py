"""Recording one episode into its own single-episode LeRobotDataset shard, all-or-nothing.

An episode is written into a fresh directory under the work dir's `tmp/`, encoded while it runs (the two
camera streams go to per-camera encoder threads: no PNG round trip), `save_episode()` + `finalize()`d, given
its provenance file `meta/juicer_episode.json`, and only then moved to its final name with one `os.rename`.
A kill at any point before the rename leaves a `tmp/` directory that the next run deletes; after it, a
complete shard that loads with upstream `LeRobotDataset`. Nothing half-written ever has a final name.

Upstream's streaming encoder drops a frame when its queue is full (the encoder could not keep up) and only
logs a warning: that would silently desynchronise video and data. `BackgroundVideoEncoder` makes the
producer wait instead and checks the encoded frame count; it also skips the PIL round trip and samples the
image stats (see its docstring), which is what keeps recording cheap next to software rendering.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import shutil
import tempfile
import threading
import uuid
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.features import FPS, ROBOT_TYPE, SOURCES, camera_keys

EPISODE_META = "juicer_episode.json"
VCODECS = ("h264", "libsvtav1", "hevc")
# streaming: frames go to per-camera encoder threads as they are recorded (default, measured fastest here);
# png: upstream lerobot-record's path, PNGs written by 4 threads, encoded by a process pool in save_episode.
ENCODINGS = ("streaming", "png")


class _CameraEncoder(threading.Thread):
    """Encodes one camera's frames from a queue into an mp4 with PyAV; image stats on every k-th frame."""

    def __init__(self, path: Path, fps: int, video_encoder, encoder_threads: int | None, maxsize: int,
                 stats_every: int):
        super().__init__(daemon=True, name=f"juicer-encoder-{path.stem}")
        self.path, self.fps, self.video_encoder, self.encoder_threads = path, fps, video_encoder, encoder_threads
        self.queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self.stats_every = stats_every
        self.cancelled = threading.Event()
        self.encoded = 0
        self.result: tuple | None = None

    def run(self) -> None:
        from lerobot.datasets.compute_stats import RunningQuantileStats, auto_downsample_height_width

        container, stream, stats, sampled = None, None, RunningQuantileStats(), 0
        try:
            while True:
                frame = self.queue.get()
                if frame is None or self.cancelled.is_set():
                    break
                if container is None:
                    # Upstream calls elsewhere restore FFmpeg's default logger, which prints x264's statistics
                    # for every file: keep only errors.
                    av.logging.set_level(av.logging.ERROR)
                    av.logging.set_libav_level(av.logging.ERROR)
                    container = av.open(str(self.path), "w")
                    stream = container.add_stream(self.video_encoder.vcodec, self.fps, options=
                                                  self.video_encoder.get_codec_options(self.encoder_threads,
                                                                                       as_strings=True))
                    stream.pix_fmt = self.video_encoder.pix_fmt
                    stream.height, stream.width = frame.shape[:2]
                    stream.time_base = Fraction(1, self.fps)
                vf = av.VideoFrame.from_ndarray(frame, format="rgb24")
                vf.pts, vf.time_base = self.encoded, Fraction(1, self.fps)
                for packet in stream.encode(vf):
                    container.mux(packet)
                if self.encoded % self.stats_every == 0:
                    small = auto_downsample_height_width(frame.transpose(2, 0, 1))
                    stats.update(small.transpose(1, 2, 0).reshape(-1, small.shape[0]))
                    sampled += 1
                self.encoded += 1
            if container is not None:
                if not self.cancelled.is_set():
                    for packet in stream.encode():
                        container.mux(packet)
                container.close()
            self.result = ("ok", stats.get_statistics() if sampled >= 2 else None)
        except Exception as e:  # noqa: BLE001 - reported to the producer
            with contextlib.suppress(Exception):
                if container is not None:
                    container.close()
            self.result = ("error", f"{type(e).__name__}: {e}")
            while True:  # unblock a producer waiting on a full queue
                try:
                    self.queue.get_nowait()
                except queue.Empty:
                    break


class BackgroundVideoEncoder:
    """Drop-in for upstream's `StreamingVideoEncoder` (the interface `DatasetWriter` calls) that

    - never drops a frame (upstream drops one, with a warning, when its 30-frame queue is full): the producer
      waits, and `finish_episode` checks that every fed frame was encoded;
    - encodes from the uint8 array directly (no PIL round trip);
    - computes the per-episode image stats on every `stats_every`-th frame (upstream's non-streaming path
      samples ~100-120 frames per episode too), which halves the encoder threads' CPU here.
    """

    def __init__(self, fps: int, rgb_encoder=None, encoder_threads: int | None = None, queue_maxsize: int = 60,
                 stats_every: int = 4):
        from lerobot.configs import rgb_encoder_defaults

        self.fps = fps
        self.video_encoder = rgb_encoder or rgb_encoder_defaults()
        self.encoder_threads = encoder_threads
        self.queue_maxsize = queue_maxsize
        self.stats_every = stats_every
        self._threads: dict[str, _CameraEncoder] = {}
        self._fed: dict[str, int] = {}
        self._dirs: list[Path] = []

    def start_episode(self, video_keys: list[str], temp_dir: Path, depth_video_keys: list[str] | None = None) -> None:
        if depth_video_keys:
            raise ValueError("depth cameras are not supported by juicer's encoder")
        self.cancel_episode()
        for key in video_keys:
            d = Path(tempfile.mkdtemp(dir=temp_dir))
            self._dirs.append(d)
            t = _CameraEncoder(d / f"{key}.mp4", self.fps, self.video_encoder, self.encoder_threads,
                               self.queue_maxsize, self.stats_every)
            t.start()
            self._threads[key], self._fed[key] = t, 0

    def feed_frame(self, video_key: str, image) -> None:
        thread = self._threads.get(video_key)
        if thread is None:
            raise RuntimeError(f"no episode is being encoded for {video_key}")
        frame = np.ascontiguousarray(image, dtype=np.uint8).copy()
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"{video_key}: expected an HxWx3 uint8 image, got shape {frame.shape}")
        while True:
            if thread.result is not None and thread.result[0] == "error":
                raise RuntimeError(f"video encoder for {video_key} failed: {thread.result[1]}")
            try:
                thread.queue.put(frame, timeout=0.5)
                self._fed[video_key] += 1
                return
            except queue.Full:
                if not thread.is_alive():
                    raise RuntimeError(f"video encoder for {video_key} stopped: {thread.result}")

    def finish_episode(self) -> dict:
        results = {}
        for key, thread in self._threads.items():
            thread.queue.put(None)
        for key, thread in self._threads.items():
            thread.join()
            status, data = thread.result or ("error", "no result")
            if status != "ok":
                raise RuntimeError(f"video encoder for {key} failed: {data}")
            if thread.encoded != self._fed[key]:
                raise RuntimeError(f"video encoder for {key} encoded {thread.encoded} of {self._fed[key]} frames")
            results[key] = (thread.path, data)
        self._threads, self._fed, self._dirs = {}, {}, []
        return results

    def cancel_episode(self) -> None:
        for thread in self._threads.values():
            thread.cancelled.set()
            with contextlib.suppress(queue.Full):
                thread.queue.put_nowait(None)
        for thread in self._threads.values():
            thread.join(timeout=10)
        for d in self._dirs:
            shutil.rmtree(d, ignore_errors=True)
        self._threads, self._fed, self._dirs = {}, {}, []

    def close(self) -> None:
        self.cancel_episode()


class _RecordingDataset(LeRobotDataset):
    """LeRobotDataset that encodes with `BackgroundVideoEncoder` (writing only; the files are standard)."""

    @staticmethod
    def _build_streaming_encoder(fps, rgb_encoder, depth_encoder, encoder_queue_maxsize, encoder_threads):
        return BackgroundVideoEncoder(fps=fps, rgb_encoder=rgb_encoder, encoder_threads=encoder_threads,
                                      queue_maxsize=encoder_queue_maxsize)


@contextlib.contextmanager
def _skip_image_embedding(features: dict):
    """Upstream's `save_episode` runs `embed_images` (a row-by-row `datasets.map`, ~5 ms per frame here) even
    when the dataset has no `image` feature, where it changes nothing. Skip it in that case only."""
    from lerobot.datasets import dataset_writer

    if any(f["dtype"] == "image" for f in features.values()) or not hasattr(dataset_writer, "embed_images"):
        yield
        return
    saved = dataset_writer.embed_images
    dataset_writer.embed_images = lambda dataset: dataset
    try:
        yield
    finally:
        dataset_writer.embed_images = saved


def rgb_encoder(vcodec: str = "h264", crf: int = 30):
    """Video settings for the cameras: `h264` (default: the fastest here, and decodable everywhere) or AV1."""
    from lerobot.configs import RGBEncoderConfig

    if vcodec not in VCODECS:
        raise ValueError(f"vcodec must be one of {VCODECS}, got {vcodec!r}")
    return RGBEncoderConfig(vcodec=vcodec, crf=crf)


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_json_atomic(path: Path, obj) -> None:
    """Write JSON so that `path` holds either the old or the new content, never a torn file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class EpisodeShardWriter:
    """One episode -> one single-episode dataset at `dest`, published by an atomic rename on `commit`.

    Frame t is `add(obs_t, action_t, sim_state_t, bottleneck_t)`: the observation the action was chosen from,
    the simulator state at that moment, and the annotation. `commit(success, info)` writes it;
    `discard()` throws it away. Use as a context manager: leaving the block without `commit` discards.
    """

    def __init__(self, tmp_root: Path, dest: Path, repo_id: str, features: dict, task: str, seed: int,
                 source: str = "scripted", vcodec: str = "h264", crf: int = 30, encoder_threads: int | None = None,
                 encoder_queue_maxsize: int = 60, encoding: str = "streaming",
                 episode_columns: dict[str, int] | None = None):
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
        self.dest = Path(dest)
        self.tmp = Path(tmp_root) / f"{self.dest.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        self.features = features
        self.task, self.seed, self.source = task, int(seed), source
        self.cameras = camera_keys(features)
        self.n = 0
        self.bottlenecks = 0
        # Per-episode int64 columns: `seed` (default: the shard's seed), `origin_episode`/`origin_frame` (-1).
        cols = {"seed": self.seed, "origin_episode": -1, "origin_frame": -1, **(episode_columns or {})}
        self._episode_cols = {k: np.array([int(v)], dtype=np.int64) for k, v in cols.items()
                              if k in features or k == "seed"}
        self._closed = False
        self._committed = False
        Path(tmp_root).mkdir(parents=True, exist_ok=True)
        streaming = bool(self.cameras) and encoding == "streaming"
        self.ds = _RecordingDataset.create(
            repo_id, fps=FPS, features=features, root=self.tmp, robot_type=ROBOT_TYPE, use_videos=True,
            streaming_encoding=streaming, rgb_encoder=rgb_encoder(vcodec, crf),
            image_writer_threads=4 if self.cameras and not streaming else 0,
            encoder_threads=encoder_threads, encoder_queue_maxsize=encoder_queue_maxsize, video_backend="pyav")

    def add(self, obs: dict, action: np.ndarray, sim_state: np.ndarray, bottleneck: bool) -> None:
        frame = {
            "observation.state": np.asarray(obs["agent_pos"], dtype=np.float32),
            "action": np.asarray(action, dtype=np.float32),
            "bottleneck": np.array([bool(bottleneck)]),
            "source": self.source,
            "sim_state": np.asarray(sim_state, dtype=np.float64),
            **self._episode_cols,
            "episode_success": np.array([False]),  # set for the whole episode on commit
            "task": self.task,
        }
        if "observation.environment_state" in self.features:
            frame["observation.environment_state"] = np.asarray(obs["environment_state"], dtype=np.float32)
        for key in self.cameras:
            frame[key] = obs["pixels"][key.rsplit(".", 1)[-1]]
        self.ds.add_frame(frame)
        self.n += 1
        self.bottlenecks += bool(bottleneck)

    def commit(self, success: bool, info: dict | None = None) -> Path:
        """Write the episode (the per-frame `episode_success` flag = `success`) and move it to `dest`."""
        if self.n == 0:
            raise ValueError(f"episode with seed {self.seed} has no frames")
        try:
            buf = self.ds.writer.episode_buffer
            if len(buf["episode_success"]) != self.n:
                raise RuntimeError("unexpected LeRobotDataset episode buffer layout (episode_success)")
            buf["episode_success"] = [np.array([bool(success)])] * self.n
            with _skip_image_embedding(self.features):
                self.ds.save_episode()  # our encoder raises if a camera frame went missing
        finally:
            self.ds.finalize()
            self._closed = True
        meta = {"seed": self.seed, "success": bool(success), "frames": self.n, "bottleneck_frames": self.bottlenecks,
                "source": self.source, **(info or {})}
        write_json_atomic(self.tmp / "meta" / EPISODE_META, meta)
        self.dest.parent.mkdir(parents=True, exist_ok=True)
        if self.dest.exists():  # a shard of this seed from an earlier (killed) run: identical by determinism
            shutil.rmtree(self.dest)
        fsync_dir(self.tmp)
        os.rename(self.tmp, self.dest)
        fsync_dir(self.dest.parent)
        self._committed = True
        return self.dest

    def discard(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                if self.ds.has_pending_frames():
                    self.ds.clear_episode_buffer(delete_images=True)
                self.ds.finalize()
            except Exception:  # noqa: BLE001 - best effort; the directory goes anyway
                pass
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if not self._committed:
            self.discard()
        return False


def read_episode_meta(shard: Path) -> dict:
    return json.loads((Path(shard) / "meta" / EPISODE_META).read_text())
