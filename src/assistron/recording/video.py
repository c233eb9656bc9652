"""Video of a recording: one H.264 (by default) mp4 per camera and episode, encoded while
recording (with the exact pixel histogram the stats need) and decoded for the reader."""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from assistron.recording.integrity import _read_bytes
from assistron.recording.schema import _FIX, RecordingError, VideoConfig, _sha256


class _VideoEncoder:
    """Streams RGB uint8 frames into one mp4 file."""

    def __init__(self, path: Path, fps: int, shape: tuple[int, ...], cfg: VideoConfig) -> None:
        self.path = path
        self.fps = fps
        self.n = 0
        self.hist = np.zeros((3, 256), dtype=np.int64)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), mode="w", format="mp4")
        stream = self.container.add_stream(cfg.codec, rate=fps)
        stream.width, stream.height = shape[1], shape[0]
        stream.pix_fmt = cfg.pix_fmt
        opts = {"g": str(cfg.gop)}
        if cfg.codec in ("libx264", "libx265", "libsvtav1"):
            opts["crf"] = str(cfg.crf)
        stream.options = opts
        if cfg.threads:
            stream.codec_context.thread_count = cfg.threads
        self.stream = stream

    def add(self, img: np.ndarray) -> None:
        frame = av.VideoFrame.from_ndarray(img, format="rgb24")
        frame.pts = self.n
        frame.time_base = Fraction(1, self.fps)
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.n += 1
        for c in range(3):
            self.hist[c] += np.bincount(img[..., c].ravel(), minlength=256)

    def finish(self) -> str:
        """Flush and close; returns the file's SHA-256."""
        for packet in self.stream.encode(None):
            self.container.mux(packet)
        self.container.close()
        with open(self.path, "rb+") as fh:
            data = fh.read()
            os.fsync(fh.fileno())
        return _sha256(data)

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # best effort clean-up of a half-written file
            pass
        self.path.unlink(missing_ok=True)


def _iter_video_bytes(
    data: bytes, source: str, window: tuple[float, float] | None = None, fps: int = 1
) -> Iterator[np.ndarray]:
    """Decode RGB frames from an mp4 in memory; ``window`` = (from_s, to_s) keeps that segment.

    Raises RecordingError naming ``source`` when the file does not decode."""
    try:
        with av.open(io.BytesIO(data)) as container:
            stream = container.streams.video[0]
            for i, frame in enumerate(container.decode(stream)):
                if window is not None:
                    t = frame.time if frame.time is not None else i / fps
                    half = 0.5 / fps
                    if t < window[0] - half:
                        continue
                    if t >= window[1] - half:
                        break
                yield frame.to_ndarray(format="rgb24")
    except RecordingError:
        raise
    except Exception as exc:  # PyAV raises FFmpegError subclasses, IndexError (no stream), ...
        raise RecordingError(f"{source}: video does not decode ({exc}); {_FIX}") from exc


def decode_video(path: str | Path) -> np.ndarray:
    """Decode a whole video file to a (T, H, W, 3) uint8 array."""
    path = Path(path)
    frames = list(_iter_video_bytes(_read_bytes(path), str(path)))
    if not frames:
        raise RecordingError(f"no frames decoded from {path}; {_FIX}")
    return np.stack(frames)
