"""Sweeps: many episodes on Dask distributed, one tidy results table (issue 13).

A sweep spec (TOML, or the same as a dict) names scenes, seeds, a grid of scene-key overrides
(full product), optional uniform random samples of other keys, and fixed overrides::

    scenes = ["circle", "circle_rotated"]       # shipped names or paths (relative to the spec)
    seeds = [0, 1, 2]                           # episode.seed of each episode (default [0])
    plant = false                               # true: the kinematic plant (as --plant)
    [grid]
    "model_error.left.rotation_deg" = [0.0, 10.0, 20.0]
    [random]                                    # samples draws, uniform in [lo, hi]
    samples = 50
    seed = 0                                    # of the draws (default 0)
    "model_error.right.focal_pct" = [-20.0, 20.0]
    "contour.normal" = [[-0.2, 0.2], [-0.2, 0.2], [0.9, 1.0]]   # a vector: one [lo, hi] each
    [set]
    "episode.duration_s" = 20.0

Episodes are the product scenes × grid × random samples × seeds. Every key is checked against
the scene schema by :func:`stereo_servo.scene.load_scene` before any worker starts, so a
misspelt key fails with the same message as ``--set``; so will a future ``controller.kind``
once the controller registry adds it (categorical keys become one line per value in the
figures).

Each episode runs as one Dask task (:func:`run_task`) on a worker process with one thread: the
closed loop (:func:`stereo_servo.episode.run_episode`, rendering) or, with ``plant``, the
kinematic plant (:func:`stereo_servo.plant.simulate`, ideal measurements) with the same metrics
(:func:`stereo_servo.metrics.following_stats`, :func:`~stereo_servo.metrics.false_completion`).
The task returns its metrics; the client writes ``DIR/episodes/<episode_id>/metrics.json`` and
the table ``DIR/results.parquet`` + ``DIR/results.csv`` in batches, so workers need no shared
file system for results (scene files given as paths must be readable on the workers).
"""

from __future__ import annotations

import copy
import hashlib
import io
import itertools
import json
import logging
import math
import os
import socket
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MissingExtraError, SceneError, StereoServoError

_log = logging.getLogger(__name__)

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "SweepSpec", "SpecError", "MissingExtraError", "require_sweep_extra", "SweepEpisode", "load_sweep_spec", "prepare", "run_task", "sweep", "read_results",
    "local_client", "gl_info", "ID_COLUMNS", "METRIC_COLUMNS", "INFO_COLUMNS",
]

#: The table's first columns; then one column per swept key, then the metrics, then the info.
ID_COLUMNS = ("episode_id", "scene", "seed")
#: metrics.json's fields, flattened with dots.
METRIC_COLUMNS = ("status", "following_error_mm.p95", "following_error_mm.max", "coverage", "mean_speed_mm_s",
                  "time_to_contact_s", "false_completion", "target_error_mm", "false_reached", "wall_s", "error")
#: Where each row ran: the worker's OpenGL renderer (closed loop only) and host:pid.
INFO_COLUMNS = ("gl_renderer", "worker")
_FLOAT_COLUMNS = ("following_error_mm.p95", "following_error_mm.max", "coverage", "mean_speed_mm_s",
                  "time_to_contact_s", "target_error_mm", "wall_s")
_SPEC_KEYS = ("scenes", "seeds", "plant", "logs", "grid", "random", "set")
_RANDOM_RESERVED = ("samples", "seed")
#: Keys the kinematic plant does not use (it renders nothing and has no physics).
_PLANT_IGNORES = ("render.", "vision.", "episode.physics_dt_s", "episode.tip_lost_timeout_s",
                  "episode.stop_at_completion")
WORKER_DIED = "worker died"


#: The ``sweep`` extra: the modules a sweep needs beyond the core package (import name →
#: distribution).
SWEEP_MODULES = {"dask": "dask[distributed,diagnostics]", "distributed": "distributed", "bokeh": "bokeh",
                 "pandas": "pandas", "pyarrow": "pyarrow"}


def require_sweep_extra(what: str = "a sweep") -> None:
    """Raise :class:`MissingExtraError` naming every missing module and the pip command, unless
    the ``sweep`` extra is installed."""
    import importlib.util

    missing = []
    for name in SWEEP_MODULES:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError, AttributeError):  # None in sys.modules (blocked), or broken
            found = False
        if not found:
            missing.append(name)
    if missing:
        raise MissingExtraError(f"{what} needs the sweep extra, and {', '.join(missing)} "
                                f"{'is' if len(missing) == 1 else 'are'} not installed: "
                                "pip install 'stereo_servo[sweep]' (from a checkout: pip install -e '.[sweep]')")


class SpecError(SceneError):
    """A sweep spec is malformed (names the spec file and the entry)."""


# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec (see the module docstring for the file format)."""

    scenes: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, list[Any]] = field(default_factory=dict)
    samples: int = 0
    random_seed: int = 0
    set: dict[str, Any] = field(default_factory=dict)
    plant: bool = False
    logs: bool = False
    path: Path | None = None  # the spec file; relative scene paths resolve against its folder
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def swept_keys(self) -> list[str]:
        """The grid keys, then the random keys: one table column each."""
        return [*self.grid, *self.random]

    @property
    def where(self) -> str:
        return str(self.path) if self.path else "<sweep spec>"


def load_sweep_spec(source: str | Path | dict | SweepSpec) -> SweepSpec:
    """Parse a sweep spec from a TOML file or a dict (the shape of the file); check its shape
    (the scene keys are checked by :func:`prepare`)."""
    if isinstance(source, SweepSpec):
        return source
    path = None
    if isinstance(source, dict):
        raw = copy.deepcopy(source)
    else:
        path = Path(source)
        if not path.is_file():
            raise SpecError(str(path), None, "no such sweep spec file")
        try:
            raw = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise SpecError(str(path), None, f"not valid TOML: {exc}") from None
    where = str(path) if path else "<sweep spec>"

    def bad(key: str | None, msg: str) -> SpecError:
        return SpecError(where, key, msg)

    for k in raw:
        if k not in _SPEC_KEYS:
            raise bad(k, f"unknown entry; allowed: {', '.join(_SPEC_KEYS)}")
    scenes = raw.get("scenes")
    if isinstance(scenes, str):
        scenes = [scenes]
    if not isinstance(scenes, list) or not scenes or not all(isinstance(s, str) and s for s in scenes):
        raise bad("scenes", f"expected a non-empty list of scene names or paths, got {scenes!r}")
    seeds = raw.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise bad("seeds", f"expected a non-empty list of integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds) or len(set(scenes)) != len(scenes):
        raise bad("seeds" if len(set(seeds)) != len(seeds) else "scenes", "has repeated entries")
    for flag in ("plant", "logs"):
        if not isinstance(raw.get(flag, False), bool):
            raise bad(flag, f"expected true or false, got {raw[flag]!r}")
    tables = {}
    for name in ("grid", "random", "set"):
        t = raw.get(name, {})
        if not isinstance(t, dict):
            raise bad(name, "expected a table of quoted dotted scene keys, e.g. \"controller.k\" = ...")
        tables[name] = dict(t)
    grid = tables["grid"]
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise bad(f"grid.{k}", f"expected a non-empty list of values, got {v!r}")
    rnd = tables["random"]
    samples = rnd.pop("samples", None)
    random_seed = rnd.pop("seed", 0)
    if rnd and (not isinstance(samples, int) or isinstance(samples, bool) or samples < 1):
        raise bad("random.samples", f"expected a positive integer (how many draws), got {samples!r}")
    if not isinstance(random_seed, int) or isinstance(random_seed, bool):
        raise bad("random.seed", f"expected an integer, got {random_seed!r}")
    for k, v in rnd.items():
        _check_range(where, k, v)
    seen: dict[str, str] = {}
    for name in ("grid", "random", "set"):
        for k in tables[name]:
            if k == "episode.seed":
                raise bad(f"{name}.{k}", "the seed is swept by the top-level `seeds = [...]`")
            if k in seen:
                raise bad(f"{name}.{k}", f"also given in [{seen[k]}]; give each key in one table")
            seen[k] = name
    return SweepSpec(scenes=tuple(scenes), seeds=tuple(seeds), grid=grid, random=rnd,
                     samples=int(samples or 0) if rnd else 0, random_seed=random_seed, set=tables["set"],
                     plant=raw.get("plant", False), logs=raw.get("logs", False), path=path, raw=raw)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_range(where: str, key: str, v: Any) -> None:
    """``[lo, hi]`` for a scalar key, ``[[lo, hi], ...]`` (one per component) for a vector."""
    def is_pair(p: Any) -> bool:
        return isinstance(p, list) and len(p) == 2 and all(_number(x) for x in p) and p[0] <= p[1]

    if is_pair(v) or (isinstance(v, list) and v and all(is_pair(p) for p in v)):
        return
    raise SpecError(where, f"random.{key}", f"expected [lo, hi] with lo ≤ hi, or one [lo, hi] per component of a "
                    f"vector key, got {v!r}")


# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepEpisode:
    """One episode of a sweep: what runs and its stable id."""

    index: int
    scene: str  # as written in the spec (the table's `scene` column)
    source: str  # what load_scene gets: a shipped name or an absolute path
    seed: int
    swept: dict[str, Any]  # the swept keys' values (the table's key columns)
    overrides: dict[str, Any]  # every override: [set] + swept
    plant: bool
    episode_id: str

    def task(self, logs: bool = False) -> dict[str, Any]:
        """The picklable task :func:`run_task` runs (the seed is the scene's ``episode.seed``)."""
        return {"episode_id": self.episode_id, "scene": self.scene, "source": self.source, "seed": self.seed,
                "overrides": {**self.overrides, "episode.seed": self.seed}, "plant": self.plant, "logs": logs}


def episode_id(scene: str, overrides: dict[str, Any], seed: int, plant: bool) -> str:
    """A stable hash of the scene (as written), every override, the seed and the kind of run
    (closed loop or plant): 16 hex digits."""
    blob = json.dumps({"scene": scene, "overrides": overrides, "seed": seed, "plant": bool(plant)},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _setting(settings: dict, dotted: str) -> Any:
    node: Any = settings
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _normalise(value: Any, current: Any) -> Any:
    """An integer given for a float key becomes a float (so 0 and 0.0 hash alike)."""
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(current, list) and isinstance(value, list) and len(value) == len(current):
        return [_normalise(v, c) for v, c in zip(value, current)]
    return value


def _scene_source(spec: SweepSpec, scene: str) -> str:
    """A shipped name stays a name; a path is made absolute (relative to the spec's folder)."""
    from .data import scenes_dir

    p = Path(scene)
    if spec.path is not None and not p.is_absolute() and (spec.path.parent / p).is_file():
        return str((spec.path.parent / p).resolve())
    if p.is_file():
        return str(p.resolve())
    if (scenes_dir() / f"{scene}.toml").is_file():
        return scene
    return scene  # load_scene names the problem


def prepare(spec: SweepSpec | dict | str | Path, *, plant: bool | None = None) -> list[SweepEpisode]:
    """Check every key of the spec against each scene's schema and expand it into episodes.

    Each scene loads with the fixed overrides, with each grid value and with the middle of each
    random range, so an unknown key, a wrong type or a bad value raises :class:`SceneError`
    (the same message as ``--set``) before anything runs. Values drawn at random that put a
    scene out of view become ``error`` rows instead.
    """
    from .scene import load_scene

    spec = load_sweep_spec(spec)
    plant = spec.plant if plant is None else bool(plant)
    rng = np.random.default_rng(spec.random_seed)
    draws: list[dict[str, Any]] = [{}]
    kinds: dict[str, str] = {}
    sources = {s: _scene_source(spec, s) for s in spec.scenes}
    bases = {}
    for scene in spec.scenes:
        base = bases[scene] = load_scene(sources[scene], dict(spec.set), check_reach=False)
        fixed = {k: _normalise(v, _setting(base.settings, k)) for k, v in spec.set.items()}
        for key, values in spec.grid.items():
            cur = _setting(base.settings, key)
            for v in values:
                load_scene(sources[scene], {**fixed, key: _normalise(v, cur)}, check_reach=False)
        for key, rng_ in spec.random.items():
            cur = _setting(base.settings, key)
            vector = isinstance(rng_[0], list)
            if isinstance(cur, bool) or isinstance(cur, str):
                raise SpecError(spec.where, f"random.{key}", f"a random key must be numeric; {key} is {cur!r}")
            if vector and isinstance(cur, list) and len(cur) != len(rng_):
                raise SpecError(spec.where, f"random.{key}", f"{key} has {len(cur)} components, got {len(rng_)} ranges")
            kind = "vector" if vector else ("int" if isinstance(cur, int) else "float")
            if kinds.setdefault(key, kind) != kind:
                raise SpecError(spec.where, f"random.{key}", "has a different type in different scenes")
            mid = [(lo + hi) / 2 for lo, hi in rng_] if vector else (
                int(round((rng_[0] + rng_[1]) / 2)) if kind == "int" else (rng_[0] + rng_[1]) / 2)
            load_scene(sources[scene], {**fixed, key: mid}, check_reach=False)
    if spec.random:
        draws = []
        for _ in range(spec.samples):
            d: dict[str, Any] = {}
            for key, r in spec.random.items():
                if kinds[key] == "vector":
                    d[key] = [float(rng.uniform(lo, hi)) for lo, hi in r]
                elif kinds[key] == "int":
                    d[key] = int(rng.integers(int(math.ceil(r[0])), int(math.floor(r[1])) + 1))
                else:
                    d[key] = float(rng.uniform(r[0], r[1]))
            draws.append(d)
    if plant:
        ignored = [k for k in [*spec.set, *spec.swept_keys] if k.startswith(_PLANT_IGNORES)]
        if ignored:
            _log.warning("the kinematic plant ignores %s", ", ".join(ignored))

    episodes: list[SweepEpisode] = []
    grid_keys = list(spec.grid)
    for scene in spec.scenes:
        base = bases[scene]
        fixed = {k: _normalise(v, _setting(base.settings, k)) for k, v in spec.set.items()}
        combos = itertools.product(*(spec.grid[k] for k in grid_keys)) if grid_keys else [()]
        for combo in combos:
            g = {k: _normalise(v, _setting(base.settings, k)) for k, v in zip(grid_keys, combo)}
            for d in draws:
                swept = {**g, **d}
                overrides = {**fixed, **swept}
                for seed in spec.seeds:
                    eid = episode_id(scene, overrides, seed, plant)
                    episodes.append(SweepEpisode(len(episodes), scene, sources[scene], seed, swept, overrides, plant, eid))
    ids = [e.episode_id for e in episodes]
    if len(set(ids)) != len(ids):
        raise SpecError(spec.where, None, "two episodes are identical (repeated grid values?)")
    return episodes


# ---------------------------------------------------------------------------------------
# The worker side
_GL_INFO: dict[str, Any] | None = None


def _gpu_present() -> bool:
    """An NVIDIA GPU on this host (its device nodes, or nvidia-smi on the PATH)."""
    import shutil

    return Path("/dev/nvidiactl").exists() or Path("/dev/nvidia0").exists() or shutil.which("nvidia-smi") is not None


def gl_info() -> dict[str, Any]:
    """Create an offscreen GL context as the episodes will (``MUJOCO_GL``, EGL by default) and
    report the OpenGL renderer string; raises when no context can be made. Once per process."""
    global _GL_INFO
    if _GL_INFO is not None:
        return _GL_INFO
    os.environ.setdefault("MUJOCO_GL", "egl")
    from . import _gl  # noqa: F401

    import mujoco

    info: dict[str, Any] = {"MUJOCO_GL": os.environ.get("MUJOCO_GL"), "worker": _worker_name(),
                            "gpu_present": _gpu_present(), "gl_renderer": None}
    ctx = mujoco.GLContext(16, 16)
    try:
        ctx.make_current()
        try:
            from OpenGL import GL

            s = GL.glGetString(GL.GL_RENDERER)
            info["gl_renderer"] = s.decode() if s else None
        except Exception as exc:  # noqa: BLE001 - the context works; only the string is missing
            info["gl_renderer"] = f"unknown ({type(exc).__name__})"
    finally:
        ctx.free()
    info["software"] = bool(info["gl_renderer"]) and any(
        w in info["gl_renderer"].lower() for w in ("llvmpipe", "softpipe", "swrast", "software"))
    _GL_INFO = info
    return info


def warm_up(plant: bool) -> str:
    """Import what an episode needs (run on every worker before the first task, so the first
    episode does not carry the imports and a broken environment fails before any episode)."""
    from . import episode, metrics, plant as _plant, scene  # noqa: F401
    from .robot import load_pinocchio_arm

    load_pinocchio_arm()
    if not plant:
        gl_info()
    return _worker_name()


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _run_plant(task: dict[str, Any]) -> dict[str, Any]:
    """One episode on the kinematic plant ṙ = u (ideal measurements), metrics.json's fields."""
    from .metrics import false_completion, false_reached, following_stats, scene_target_error_mm
    from .plant import simulate_scene
    from .scene import load_scene

    t0 = time.perf_counter()
    scene = load_scene(task["source"], task["overrides"], check_reach=False)
    run = simulate_scene(scene, seed=task["seed"])  # the scene's controller.kind, whatever it is
    s, dist = scene.contour.nearest(run.r)  # as the closed loop's metrics: the analytic contour
    s, dist = np.atleast_1d(s), np.atleast_1d(dist)
    st = following_stats(scene.contour, run.t, run.r, dist, s)
    status = run.final_status.value if run.final_status.ends_episode else "timeout"
    fe = None if st["p95_mm"] is None else {"rms": st["rms_mm"], "p95": st["p95_mm"], "max": st["max_mm"]}
    target = scene_target_error_mm(scene, run.r, run.status == "approaching")
    return {
        "status": status, "duration_s": float(run.t[-1]), "initial_distance_mm": float(dist[0] * 1e3),
        "final_distance_mm": float(dist[-1] * 1e3), "time_to_contact_s": st["contact_s"], "following_error_mm": fe,
        "mean_speed_mm_s": st["speed_mm_s"], "coverage": st["coverage"],
        "false_completion": false_completion(status, st["p95_mm"], st["coverage"]),
        "target_error_mm": target, "false_reached": false_reached(status, target), "steps": int(len(run.t)),
        "wall_s": time.perf_counter() - t0, "error": None, "plant": True, "settings": scene.settings,
    }, {"t": run.t, "tip": run.r, "y": run.y, "yd": run.yd, "e": run.e, "u": run.u, "distance": dist,
        "status": run.status}


def _run_closed_loop(task: dict[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    from .episode import run_episode
    from .scene import load_scene

    result = run_episode(load_scene(task["source"], task["overrides"]), video=False, figure=False)
    return dict(result.metrics), result.log


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep episode (in a worker, or in-process): ``{"metrics", "info", "log",
    "task_s", "cpu_s"}`` (the task's wall and CPU time). An exception becomes metrics with status ``error`` and its message."""
    t0, c0 = time.perf_counter(), time.process_time()
    info: dict[str, Any] = {"worker": _worker_name(), "gl_renderer": None}
    log = None
    try:
        if task["plant"]:
            metrics, arrays = _run_plant(task)
        else:
            info["gl_renderer"] = gl_info()["gl_renderer"]
            metrics, arrays = _run_closed_loop(task)
        if task.get("logs"):
            buf = io.BytesIO()
            np.savez_compressed(buf, **arrays)
            log = buf.getvalue()
    except Exception as exc:  # noqa: BLE001 - a failing episode is a row, never the end of the sweep
        metrics = {"status": "error", "error": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - t0}
    return {"metrics": metrics, "info": info, "log": log, "task_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


# ---------------------------------------------------------------------------------------
# The table
def _flatten(metrics: dict[str, Any]) -> dict[str, Any]:
    fe = metrics.get("following_error_mm") or {}
    return {
        "status": metrics.get("status"),
        "following_error_mm.p95": fe.get("p95"),
        "following_error_mm.max": fe.get("max"),
        "coverage": metrics.get("coverage"),
        "mean_speed_mm_s": metrics.get("mean_speed_mm_s"),
        "time_to_contact_s": metrics.get("time_to_contact_s"),
        "false_completion": metrics.get("false_completion"),
        "target_error_mm": metrics.get("target_error_mm"),
        "false_reached": metrics.get("false_reached"),
        "wall_s": metrics.get("wall_s"),
        "error": metrics.get("error"),
    }


def make_row(ep: SweepEpisode, payload: dict[str, Any]) -> dict[str, Any]:
    """One table row from an episode and what its task returned."""
    return {"episode_id": ep.episode_id, "scene": ep.scene, "seed": ep.seed, **ep.swept,
            **_flatten(payload["metrics"]), **{k: payload["info"].get(k) for k in INFO_COLUMNS}}


def _frame(rows: list[dict[str, Any]], swept: list[str]) -> "pd.DataFrame":
    import pandas as pd

    extra = sorted({k for r in rows for k in r} - set(ID_COLUMNS) - set(swept) - set(METRIC_COLUMNS)
                   - set(INFO_COLUMNS))
    cols = [*ID_COLUMNS, *swept, *extra, *METRIC_COLUMNS, *INFO_COLUMNS]
    df = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
    for c in _FLOAT_COLUMNS:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    df["seed"] = df["seed"].astype("int64")
    df["false_completion"] = df["false_completion"].astype("boolean")
    df["false_reached"] = df["false_reached"].astype("boolean")
    for c in ("episode_id", "scene", "status", "error", *INFO_COLUMNS):
        df[c] = df[c].astype(object).where(df[c].notna(), None)
    return df


def _write_table(df: "pd.DataFrame", out: Path) -> None:
    """results.parquet and results.csv, each replaced atomically (a crash keeps the last)."""
    for name, write in (("results.parquet", lambda p: df.to_parquet(p, engine="pyarrow", index=False)),
                        ("results.csv", lambda p: df.to_csv(p, index=False))):
        tmp = out / f".{name}.tmp"
        write(tmp)
        os.replace(tmp, out / name)


def read_results(out_dir: str | Path) -> "pd.DataFrame":
    """``DIR/results.parquet`` as a DataFrame."""
    import pandas as pd

    path = Path(out_dir) / "results.parquet"
    if not path.is_file():
        raise StereoServoError(f"{path}: no results table (run `stereo-servo sweep SPEC -o {out_dir}` first)")
    return pd.read_parquet(path, engine="pyarrow")


def _spec_toml(spec: SweepSpec) -> str:
    """The spec as TOML (a copy of the file when it came from one)."""
    if spec.path is not None:
        return spec.path.read_text()

    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = [f"{k} = {val(spec.raw[k])}" for k in ("scenes", "seeds", "plant", "logs") if k in spec.raw]
    for table in ("grid", "random", "set"):
        t = spec.raw.get(table)
        if t:
            lines += ["", f"[{table}]"] + [f"{json.dumps(k)} = {val(v)}" for k, v in t.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------
# The client side
def local_client(workers: int | None = None, *, dashboard: bool | str = False, env: dict[str, str] | None = None):
    """A :class:`distributed.Client` on a new LocalCluster: ``workers`` processes (default:
    the CPU count) with one thread each, ``MUJOCO_GL`` set in their environment, and a task
    that kills a worker retried once (``allowed-failures = 1``: a second death is an error).
    Each worker holds one task at a time (``worker-saturation = 1``), so a dying worker takes
    down only the episode it was running, never a queued bystander. Dask's statistical
    profiler is off: it samples each worker's task thread every 10 ms under the GIL, for the
    dashboard's Profile page only (the other pages work without it), and it cost the episodes
    (small Python and numpy calls) about a tenth of their time (7–22% in four comparisons on
    a busy host). A client of your own, passed to :func:`sweep`, keeps whatever profiling you
    configure. ``dashboard``: serve Dask's dashboard (``client.dashboard_link``): ``True`` on
    a free port of 127.0.0.1 (this machine only), or at the ``"HOST:PORT"`` given (``":0"``:
    every interface, a free port); off, the scheduler's plain HTTP routes take a free local
    port, never Dask's 8787."""
    import dask
    import distributed  # noqa: F401  (loads its config defaults before they are overridden)
    from distributed import Client, LocalCluster

    n = int(workers or os.cpu_count() or 1)
    wenv = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for k in ("LP_NUM_THREADS", "STEREO_SERVO_NO_VIDEO"):
        if k in os.environ:
            wenv[k] = os.environ[k]
    wenv.update(env or {})
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.profile.enabled": False}):
        # Without the dashboard the scheduler still serves its plain HTTP routes (health,
        # metrics), by default on port 8787: a free local port instead, so a sweep never takes
        # 8787 from a Dask cluster of the user's, nor clashes with a second sweep.
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard if isinstance(dashboard, str) else "127.0.0.1:0",
                               scheduler_kwargs={"dashboard": bool(dashboard)}, env=wenv,
                               silence_logs=logging.ERROR)
        return Client(cluster)


def _check_workers(client, report: bool = True) -> dict[str, Any]:
    """Run :func:`gl_info` on every worker: rendering works there, and which GL renderer."""
    try:
        infos = client.run(gl_info)
    except Exception as exc:  # noqa: BLE001 - no GL context on a worker: nothing could render
        raise StereoServoError(f"rendering does not work on the workers (MUJOCO_GL="
                               f"{os.environ.get('MUJOCO_GL')!r} here): {type(exc).__name__}: {exc}. "
                               "Install libegl1 and libgl1-mesa-dri, or run with --plant") from exc
    for addr, info in infos.items():
        if info["software"] and info["gpu_present"]:
            _log.warning("worker %s renders in software (%s) although a GPU is present: MUJOCO_GL=%s fell back "
                         "to the CPU", addr, info["gl_renderer"], info["MUJOCO_GL"])
    renderers = sorted({str(i["gl_renderer"]) for i in infos.values()})
    if report:
        _log.info("%d workers render with %s", len(infos), ", ".join(renderers))
    return infos


class _Progress:
    """A tqdm bar (episodes done, failed, remaining time) or, without a terminal, a line per
    batch."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.failed, self.t0 = total, 0, 0, time.perf_counter()
        self.enabled = enabled
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="episode", desc="sweep", dynamic_ncols=True)

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(failed=self.failed)

    def line(self) -> None:
        if self.enabled and self.bar is None and self.done:
            el = time.perf_counter() - self.t0
            left = el / self.done * (self.total - self.done)
            _log.info("sweep: %d/%d episodes done, %d failed, ~%.0f s left", self.done, self.total, self.failed, left)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(
    spec: SweepSpec | dict | str | Path,
    out_dir: str | Path,
    client: "distributed.Client | None" = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    plant: bool | None = None,
    progress: bool = False,
    figures: bool = True,
    batch: int = 20,
    flush_s: float = 10.0,
    retries: int = 1,
    dashboard: str | None = None,
) -> "pd.DataFrame":
    """Run a sweep and return its table (one row per episode, the columns of ``results.parquet``).

    Needs the ``sweep`` extra (``pip install 'stereo_servo[sweep]'``): without it a
    :class:`MissingExtraError` says what to install.

    Args:
        spec: a spec file, a dict of the same shape, or a :class:`SweepSpec`.
        out_dir: receives ``results.parquet``, ``results.csv``, ``spec.toml``, ``episodes/<id>/``.
        client: a :class:`distributed.Client` to run on; default: one on ``scheduler`` (an
            address such as ``tcp://host:8786``), else a new LocalCluster of ``workers``
            processes with one thread each (closed when done).
        resume: skip the episodes whose ``episode_id`` is already in ``results.parquet``.
        plant: the kinematic plant instead of the closed loop (default: the spec's ``plant``).
        progress: a live bar (or lines without a terminal), the GL check's summary and, on a
            terminal, the dashboard link.
        batch: the table is rewritten after this many new rows ...
        flush_s: ... or this many seconds.
        figures: draw ``DIR/figures/`` from the table at the end (:func:`plot_sweep`).
        retries: Dask's retries of a task that raised outside the episode (the episode's own
            exceptions are rows already).
        dashboard: where the LocalCluster serves Dask's dashboard, ``"HOST:PORT"`` (``":0"``:
            every interface). Default: on a terminal, 127.0.0.1 on a free port; otherwise none.

    The DataFrame's ``attrs["timing"]`` has the run's elapsed time from the first submission,
    the sums of the tasks' own wall and CPU times and the number of workers (for the throughput
    benchmark); ``attrs["ran"]`` the episode ids run this time.
    """
    require_sweep_extra("stereo-servo sweep")
    import pandas as pd

    spec = load_sweep_spec(spec)
    episodes = prepare(spec, plant=plant)  # raises on a bad key before any worker starts
    is_plant = episodes[0].plant
    out = Path(out_dir)
    table = out / "results.parquet"
    if table.exists() and not resume:
        raise StereoServoError(f"{out} already holds a sweep (results.parquet): pass resume "
                               "(--resume) to continue it, or choose another directory")
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.toml").write_text(_spec_toml(spec))
    old_rows: dict[str, dict[str, Any]] = {}
    if resume and table.exists():
        old = pd.read_parquet(table, engine="pyarrow")
        old_rows = {r["episode_id"]: _unnumpy(r) for r in old.to_dict("records")}
    todo = [e for e in episodes if e.episode_id not in old_rows]
    new_rows: dict[str, dict[str, Any]] = {}
    order = {e.episode_id: e.index for e in episodes}
    swept = spec.swept_keys

    def frame() -> pd.DataFrame:
        rows = {**old_rows, **new_rows}
        ids = sorted(rows, key=lambda i: (order.get(i, len(order)), i))
        return _frame([rows[i] for i in ids], swept)

    timing = {"workers": 0, "episodes": len(todo), "elapsed_s": 0.0, "task_s": 0.0, "cpu_s": 0.0, "plant": is_plant}
    if not todo:
        df = frame()
        _write_table(df, out)
        if figures:
            from .sweep_figures import plot_sweep

            plot_sweep(df, out / "figures")
        df.attrs["timing"], df.attrs["ran"] = timing, []
        return df

    own = client is None
    bar = _Progress(len(todo), progress)
    try:
        if own:
            if scheduler:
                from distributed import Client

                client = Client(scheduler)
            else:
                client = local_client(workers, dashboard=dashboard or (progress and sys.stdout.isatty()))
        if progress and (sys.stdout.isatty() or dashboard) and client.dashboard_link:
            _log.info("dashboard: %s", client.dashboard_link)
        timing["workers"] = len(client.scheduler_info().get("workers", {}))
        client.run(warm_up, is_plant)
        if not is_plant:
            _check_workers(client, report=progress)
        from distributed import as_completed

        by_key = {}
        t0 = time.perf_counter()
        futures = []
        for ep in todo:
            key = f"episode-{ep.episode_id}-{os.urandom(3).hex()}"
            fut = client.submit(run_task, ep.task(spec.logs), key=key, pure=False, retries=retries)
            by_key[fut.key] = ep
            futures.append(fut)
        last_flush, since = time.perf_counter(), 0
        for fut in as_completed(futures):
            ep = by_key[fut.key]
            payload = _result(fut)
            fut.release()
            timing["task_s"] += payload.get("task_s") or 0.0
            timing["cpu_s"] += payload.get("cpu_s") or 0.0
            _write_episode(out, ep, payload)
            new_rows[ep.episode_id] = make_row(ep, payload)
            bar.update(payload["metrics"].get("status") == "error")
            since += 1
            if since >= batch or time.perf_counter() - last_flush >= flush_s:
                _write_table(frame(), out)
                bar.line()
                last_flush, since = time.perf_counter(), 0
        timing["elapsed_s"] = time.perf_counter() - t0
    finally:
        bar.close()
        if new_rows or old_rows:
            _write_table(frame(), out)
        if own and client is not None:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None and not scheduler:
                cluster.close()
    df = frame()
    if figures:
        from .sweep_figures import plot_sweep

        plot_sweep(df, out / "figures")
    df.attrs["timing"], df.attrs["ran"] = timing, [e.episode_id for e in todo]
    return df


def _unnumpy(row: dict[str, Any]) -> dict[str, Any]:
    """A row read back from parquet with plain Python values (arrays → lists, NaN/NA → None)."""
    out = {}
    for k, v in row.items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        try:
            if v is None or (not isinstance(v, (list, str)) and bool(v != v)):
                v = None
        except (TypeError, ValueError):
            if str(v) == "<NA>":
                v = None
        out[k] = v
    return out


def _result(fut) -> dict[str, Any]:
    """The task's payload; a task Dask gave up on (a worker died twice) or that raised
    outside the episode becomes an ``error`` payload."""
    from distributed import KilledWorker

    try:
        return fut.result()
    except KilledWorker:
        msg = WORKER_DIED
    except Exception as exc:  # noqa: BLE001
        msg = f"{type(exc).__name__}: {exc}"
    return {"metrics": {"status": "error", "error": msg}, "info": {}, "log": None, "task_s": None}


def _write_episode(out: Path, ep: SweepEpisode, payload: dict[str, Any]) -> None:
    from .records import write_json

    d = out / "episodes" / ep.episode_id
    d.mkdir(parents=True, exist_ok=True)
    metrics = {**payload["metrics"], "sweep": {"episode_id": ep.episode_id, "scene": ep.scene, "seed": ep.seed,
                                               "plant": ep.plant, "overrides": ep.overrides, **payload["info"]}}
    write_json(d / "metrics.json", metrics)
    if payload.get("log"):
        (d / "log.npz").write_bytes(payload["log"])


def describe(df: "pd.DataFrame") -> str:
    """A one-paragraph summary of a sweep table (statuses, completion, error)."""
    n = len(df)
    counts = df["status"].value_counts().to_dict()
    p95 = df["following_error_mm.p95"].dropna()
    fc = int(df["false_completion"].fillna(False).sum())
    parts = [f"{n} episodes: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))]
    if len(p95):
        parts.append(f"following p95 median {p95.median():.3f} mm, 90th percentile {p95.quantile(0.9):.3f} mm")
    parts.append(f"{fc} false completions")
    fr = int(df["false_reached"].fillna(False).sum()) if "false_reached" in df else 0
    if fr or (df["status"] == "reached").any():
        parts.append(f"{fr} false reached")
    return "; ".join(parts)

