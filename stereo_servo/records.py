"""Episode records: PNG images, streamed H.264 video, metrics JSON and the per-step log.

Video goes through mediapy's streaming ``VideoWriter`` with the ffmpeg binary bundled in
imageio-ffmpeg (works offline): frames are piped to the encoder as they come, never kept in
a list, so memory does not grow with episode length. ``STEREO_SERVO_NO_VIDEO=1`` turns video
encoding off everywhere (tests, notebooks under test).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_png", "VideoWriter", "video_disabled", "write_json", "to_jsonable"]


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
        import mediapy

        mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        h, w = shape
        self.shape = (h + h % 2, w + w % 2)
        self._writer = mediapy.VideoWriter(
            self.path, shape=self.shape, fps=fps, codec="h264", encoded_format="yuv420p"
        )
        self._writer.__enter__()
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        h, w = self.shape
        if frame.shape[:2] != (h, w):
            padded = np.zeros((h, w, 3), dtype=np.uint8)
            padded[: frame.shape[0], : frame.shape[1]] = frame
            frame = padded
        self._writer.add_image(frame)
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.__exit__(None, None, None)
            self._writer = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
