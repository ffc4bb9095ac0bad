"""Episode records: PNG images, streamed H.264 video, metrics JSON and the per-step log.

Video is piped to the ffmpeg binary bundled in imageio-ffmpeg (works offline) as frames come,
never kept in a list, so memory does not grow with episode length. (mediapy's reader passes
``-vsync``, which the bundled ffmpeg 9 no longer accepts, so imageio-ffmpeg does both ways.) ``STEREO_SERVO_NO_VIDEO=1`` turns video
encoding off everywhere (tests, notebooks under test).

Nothing is lost or half-written: every file is written under a hidden temporary name in its
final directory and renamed into place (``os.replace``, atomic on POSIX) once complete, so a
crash or Ctrl-C never leaves a truncated ``metrics.json`` or ``log.npz`` under its real name.
:class:`OutputDir` checks an episode's directory before the episode starts and replaces the
previous run's results as a set (``metrics.json``, the marker of a complete set, goes last).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OutputError

__all__ = [
    "write_png", "VideoWriter", "read_video", "video_disabled", "write_json", "to_jsonable",
    "atomic_path", "OutputDir", "RESULT_FILES",
]

#: The files an episode writes into its output directory (``metrics.json`` last).
RESULT_FILES = ("video.mp4", "figure.png", "log.npz", "metrics.json")

_TMP_RE = re.compile(r"^\.(?P<name>.+)\.tmp-(?P<pid>\d+)-\d+(?P<suffix>\.[^.]*)?$")
_tmp_counter = itertools.count()


def _temp_name(path: Path) -> Path:
    """A hidden temporary sibling of ``path`` that keeps its suffix (OpenCV, matplotlib and
    ffmpeg choose the format from it): ``DIR/.metrics.json.tmp-PID-N.json``."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{next(_tmp_counter)}{path.suffix}")


def _fsync(path: Path) -> None:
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


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to ``path``; when the block ends without an exception the
    file written there is flushed to disk and renamed onto ``path``, otherwise it is removed.

    Readers see either the old file or the whole new one, never a truncated file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(path)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG."""
    import cv2

    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")
    return path


def video_disabled() -> bool:
    """True when ``STEREO_SERVO_NO_VIDEO`` is set to a non-empty value other than 0."""
    return os.environ.get("STEREO_SERVO_NO_VIDEO", "") not in ("", "0")


class VideoWriter:
    """Stream RGB frames into an H.264 (yuv420p) MP4. Frame sizes are padded to even.

    The frames go to ``temp_path`` (default: a hidden sibling of ``path``); :meth:`close`
    finishes the file (ffmpeg writes its index) and, unless ``temp_path`` was given (the
    caller then moves it, see :class:`OutputDir`), renames it onto ``path``. ffmpeg runs
    outside the terminal's process group, so Ctrl-C (SIGINT) reaches only Python, which then
    closes the video properly: an interrupted episode keeps a valid, shorter video."""

    def __init__(self, path: str | Path, shape: tuple[int, int], fps: float, *, temp_path: str | Path | None = None) -> None:
        import imageio_ffmpeg

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rename = temp_path is None
        self.temp_path = Path(temp_path) if temp_path is not None else _temp_name(self.path)
        h, w = shape
        self.shape = (h + h % 2, w + w % 2)
        self._gen = imageio_ffmpeg.write_frames(
            str(self.temp_path),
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
            gen, self._gen = self._gen, None
            gen.close()
            if self._rename:
                _fsync(self.temp_path)
                os.replace(self.temp_path, self.path)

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
    """Write ``data`` as JSON (NaN/inf as null), atomically."""
    path = Path(path)
    text = json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, owned by someone else
    return True


class OutputDir:
    """An episode's output directory: checked before the episode, replaced as a set after.

    :meth:`check` creates the directory and proves it writable (before any simulation runs);
    :meth:`temp` names a hidden temporary file for one result; :meth:`commit` moves the
    finished temporaries into place and removes the previous run's results that this run
    did not write (a run without video leaves no old ``video.mp4``). ``metrics.json`` marks a
    complete set: the old one is removed first and the new one moved in last, so a directory
    with a ``metrics.json`` never mixes two runs' files. Files other than :data:`RESULT_FILES`
    are left alone."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._temps: dict[str, Path] = {}

    def check(self) -> "OutputDir":
        """Create the directory and write (then remove) a probe file in it; raise
        :class:`~stereo_servo.errors.OutputError` with the reason otherwise. Temporaries left
        by a crashed earlier run (whose process is gone) are removed."""
        where = f"output directory '{self.path}'"
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{where} exists and is not a directory")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{where} cannot be created: {exc.strerror or exc}") from None
        probe = _temp_name(self.path / "probe")
        try:
            with open(probe, "wb") as f:
                f.write(b"ok")
            probe.unlink()
        except OSError as exc:
            raise OutputError(f"{where} is not writable: {exc.strerror or exc}") from None
        self._remove_stale_temps()
        return self

    def _remove_stale_temps(self) -> None:
        for p in self.path.iterdir():
            m = _TMP_RE.match(p.name)
            if m and m["name"] in RESULT_FILES and not _pid_alive(int(m["pid"])):
                with contextlib.suppress(OSError):
                    p.unlink()

    def temp(self, name: str) -> Path:
        """The temporary path the result ``name`` (one of :data:`RESULT_FILES`) is written to."""
        if name not in RESULT_FILES:
            raise ValueError(f"unknown result file {name!r}; one of {RESULT_FILES}")
        if name not in self._temps:
            self._temps[name] = _temp_name(self.path / name)
        return self._temps[name]

    def commit(self) -> dict[str, Path]:
        """Move every written temporary into place (``metrics.json`` last) and remove the old
        results this run did not write. Returns name → final path of the files moved in."""
        written = {n: t for n, t in self._temps.items() if t.is_file()}
        for t in written.values():
            _fsync(t)
        final = {n: self.path / n for n in written}
        marker = self.path / "metrics.json"
        with contextlib.suppress(FileNotFoundError):
            marker.unlink()
        for name in RESULT_FILES:
            if name not in written:
                with contextlib.suppress(FileNotFoundError):
                    (self.path / name).unlink()
        for name in RESULT_FILES:
            if name in written and name != "metrics.json":
                os.replace(written[name], final[name])
        if "metrics.json" in written:
            os.replace(written["metrics.json"], marker)
        _fsync(self.path)
        self._temps.clear()
        return final

    def discard(self) -> None:
        """Remove the temporaries (nothing is moved into place)."""
        for t in self._temps.values():
            with contextlib.suppress(OSError):
                t.unlink()
        self._temps.clear()
