"""Episode records: PNG images, streamed H.264 video, metrics JSON and the per-step log.

Video is piped to the ffmpeg binary bundled in imageio-ffmpeg (works offline) as frames come,
never kept in a list, so memory does not grow with episode length. (mediapy's reader passes
``-vsync``, which the bundled ffmpeg 9 no longer accepts, so imageio-ffmpeg does both ways.) ``STEREO_SERVO_NO_VIDEO=1`` turns video
encoding off everywhere (tests, notebooks under test).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_png", "VideoWriter", "read_video", "video_disabled", "write_json", "to_jsonable"]


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG."""
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path


def video_disabled() -> bool:
    """True when ``STEREO_SERVO_NO_VIDEO`` is set to a non-empty value other than 0."""
    return os.environ.get("STEREO_SERVO_NO_VIDEO", "") not in ("", "0")


class VideoWriter:
    """Stream RGB frames into an H.264 (yuv420p) MP4. Frame sizes are padded to even."""

    def __init__(self, path: str | Path, shape: tuple[int, int], fps: float) -> None:
        import imageio_ffmpeg

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        h, w = shape
        self.shape = (h + h % 2, w + w % 2)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.path),
            (self.shape[1], self.shape[0]),
            fps=fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            # ultrafast + zerolatency + one thread: the encoder competes least with the CPU renderer.
            output_params=["-crf", "20", "-preset", "ultrafast", "-tune", "zerolatency", "-threads", "1"],
            macro_block_size=1,
        )
        self._gen.send(None)  # start ffmpeg
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        h, w = self.shape
        if frame.shape[:2] != (h, w):
            padded = np.zeros((h, w, 3), dtype=np.uint8)
            padded[: frame.shape[0], : frame.shape[1]] = frame
            frame = padded
        self._gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
        self.frames += 1

    def close(self) -> None:
        if self._gen is not None:
            self._gen.close()
            self._gen = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_video(path: str | Path) -> tuple[np.ndarray, float]:
    """All frames of a video as uint8 RGB (n, H, W, 3), and its frame rate."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return np.stack(frames) if frames else np.zeros((0, h, w, 3), np.uint8), float(meta["fps"])


def to_jsonable(obj: Any) -> Any:
    """numpy scalars/arrays and Paths → plain JSON types; NaN/inf → None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, data: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")
    return path
