"""``stereo-servo``: headless command-line front end.

    stereo-servo list [--paths]                shipped scenes, one line each (or their files)
    stereo-servo show NAME                     a shipped scene's TOML, comments included
    stereo-servo keys [SCENE] [--set ...]      every key the scene can set: key, type, default, meaning
    stereo-servo export SCENE -o world.xml     the assembled MJCF (opens in MuJoCo's viewer)
    stereo-servo render SCENE -o DIR           both camera images as PNG
    stereo-servo run SCENE [-o DIR] [--set key=value ...] [--seed N] [--no-video] [--rerun PATH.rrd] [--rerun-spawn]
    stereo-servo view SCENE [--set ...] [-o DIR] [--screenshot PNG]   the episode in MuJoCo's viewer
    stereo-servo calibrate SCENE -o model.toml [--poses N]   a camera model from a board on the arm
    stereo-servo bench [SCENE] [-o bench.json] [--set key=value ...]
    stereo-servo sweep SPEC.toml -o DIR [--workers N] [--scheduler ADDRESS] [--resume] [--plant]
    stereo-servo sweep-plot DIR                redraw a sweep's figures from its table

The library logs with :mod:`logging` (progress lines, warnings); the command shows them on
stderr (``-v`` debug too, ``-q`` warnings only) and prints its results on stdout.

Errors in the user's input (a bad scene file, an unknown key, an output directory that cannot
be created or written) print one clear line and exit with status 2, without a traceback; the
output directory is checked before an episode starts, so a bad one never costs a run.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .errors import StereoServoError

__all__ = ["main"]


def _cmd_list(args: argparse.Namespace) -> int:
    from .data import scene_files
    from .scene import list_scenes

    scenes = list_scenes()
    if args.paths:
        paths = {p.stem: p for p in scene_files()}
        for name, _ in scenes:
            print(paths[name])
        return 0
    width = max(len(n) for n, _ in scenes)
    for name, desc in scenes:
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    """The shipped scene's TOML as it is installed, comments and all, ready to redirect into a
    file of your own and load by path."""
    from .data import scene_files
    from .scene import list_scenes

    paths = {p.stem: p for p in scene_files()}
    if args.name not in paths:
        raise StereoServoError(f"show: no shipped scene {args.name!r}; allowed: {', '.join(n for n, _ in list_scenes())}")
    sys.stdout.write(paths[args.name].read_text(encoding="utf-8"))
    return 0


def _cmd_keys(args: argparse.Namespace) -> int:
    from .scene import REQUIRED, load_scene, scene_keys

    scene = load_scene(args.scene, args.set, check_reach=False)
    for key, typ, default, desc in scene_keys(scene):
        d = "(required)" if default is REQUIRED else ("" if default is None else
                                                      (str(default).lower() if isinstance(default, bool) else repr(default)
                                                       if isinstance(default, str) else str(default)))
        print(f"{key}\t{typ}\t{d}\t{desc}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from .scene import load_scene
    from .world import export_xml

    scene = load_scene(args.scene, args.set)
    out = export_xml(scene, args.output)
    print(f"wrote {out}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from .records import OutputDir, write_png
    from .render import StereoRenderer
    from .scene import load_scene
    from .world import build_world

    scene = load_scene(args.scene, args.set)
    world = build_world(scene)
    out = OutputDir(args.output).check().path
    with StereoRenderer(world) as renderer:
        for name, image in zip(renderer.cameras, renderer.render()):
            path = out / f"{scene.name}_{name}.png"
            write_png(path, image)
            print(f"wrote {path}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from .episode import run_episode
    from .scene import load_scene

    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"episode.seed={args.seed}")
    scene = load_scene(args.scene, overrides)
    out = Path(args.output) if args.output else Path("runs") / scene.name
    rerun = _rerun_target(args)
    result = run_episode(scene, out_dir=out, video=not args.no_video, progress=True, rerun=rerun,
                         rerun_spawn=args.rerun_spawn)
    m = result.metrics
    print(f"status: {m['status']}")
    if m.get("error"):
        print(f"   error: {m['error']}")
    if m.get("ambiguous_reason"):
        print(f"     why: {m['ambiguous_reason']}")
    fe = m.get("following_error_mm") or {}
    if m.get("time_to_contact_s") is not None:
        print(
            f"contact after {m['time_to_contact_s']:.2f} s; following error rms {fe.get('rms', float('nan')):.3f} mm, "
            f"p95 {fe.get('p95', float('nan')):.3f} mm, max {fe.get('max', float('nan')):.3f} mm; "
            f"mean speed {m.get('mean_speed_mm_s', float('nan')):.1f} mm/s; coverage {100 * m.get('coverage', 0):.1f}%"
        )
    for key in ("video", "figure", "metrics", "log"):
        if result.files.get(key):
            print(f"{key:>8}: {result.files[key]}")
    if rerun is not None:
        print(f"   rerun: {rerun}  (open it with: rerun {rerun})")
    return 0 if m["status"] in ("completed", "reached") else 1


def _cmd_view(args: argparse.Namespace) -> int:
    from .scene import load_scene
    from .viewer import view_episode

    scene = load_scene(args.scene, list(args.set or []))
    result = view_episode(scene, out_dir=args.output, realtime=not args.no_realtime, screenshot=args.screenshot,
                          keep_open_s=args.keep_open)
    m = result.metrics
    print(f"status: {m['status']}")
    if m.get("error"):
        print(f"   error: {m['error']}")
    fe = m.get("following_error_mm") or {}
    if fe:
        print(f"following error p95 {fe['p95']:.3f} mm; mean speed {m.get('mean_speed_mm_s', float('nan')):.1f} mm/s; "
              f"coverage {100 * m.get('coverage', 0):.1f}%")
    print(f"steps behind the simulation clock: {m['viewer']['behind_steps']} of {m['steps']}")
    if args.screenshot:
        print(f"screenshot: {args.screenshot}")
    rc = 0 if m["status"] in ("completed", "reached") else 1
    # Everything is written and closed. MuJoCo's viewer thread and its GLFW context now and then
    # crash Python's own teardown (a segfault after the last line, seen once in six CI runs), so
    # the command ends its process here, with its exit status.
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    logging.shutdown()
    os._exit(rc)


def _rerun_target(args: argparse.Namespace) -> Path | None:
    """``--rerun PATH.rrd`` checked before the episode: the extra installed, a ``.rrd`` name,
    its directory creatable and writable; ``--rerun-spawn`` only where a viewer can open."""
    import os

    from .records import OutputDir
    from .rerun_recording import require_viewer_extra

    if args.rerun is None and not args.rerun_spawn:
        return None
    require_viewer_extra()
    if args.rerun_spawn and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise StereoServoError("--rerun-spawn needs a display to open Rerun's viewer and this session has none "
                               "(no DISPLAY or WAYLAND_DISPLAY); write the recording with --rerun PATH.rrd and open "
                               "it where there is one (rerun PATH.rrd)")
    if args.rerun is None:
        return None
    path = Path(args.rerun)
    if path.suffix != ".rrd":
        raise StereoServoError(f"--rerun {path}: the recording's file name must end in .rrd")
    if path.is_dir():
        raise StereoServoError(f"--rerun {path}: is a directory; give the recording's file, e.g. {path / 'episode.rrd'}")
    OutputDir(path.parent if str(path.parent) else Path(".")).check()
    return path


def _cmd_calibrate(args: argparse.Namespace) -> int:
    """Calibrate the scene's cameras with a board on the arm; write the model file, or nothing."""
    from .calibration import CalibrationOptions, calibrate, write_model
    from .errors import CalibrationError
    from .records import OutputDir
    from .scene import load_scene

    options = CalibrationOptions(poses=args.poses, mount_tolerance_mm=args.mount_tolerance_mm,
                                 mount_tolerance_deg=args.mount_tolerance_deg, max_tilt_deg=args.max_tilt_deg,
                                 seed=args.seed)
    try:
        options.check()
    except ValueError as exc:
        raise StereoServoError(f"calibrate: {exc}") from None
    out = Path(args.output)
    if out.suffix != ".toml":
        raise StereoServoError(f"calibrate: -o {out}: the model file's name must end in .toml")
    if out.is_dir():
        raise StereoServoError(f"calibrate: -o {out}: is a directory; give the model file, e.g. {out / 'model.toml'}")
    OutputDir(out.parent if str(out.parent) else Path(".")).check()
    scene = load_scene(args.scene, list(args.set or []))
    command = "stereo-servo calibrate " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["calibrate"] else \
        f"stereo-servo calibrate {args.scene} -o {args.output} --poses {args.poses}"
    try:
        cal = calibrate(scene, options, command=command)
    except CalibrationError as exc:
        print(f"stereo-servo: calibration failed: {exc}; nothing written", file=sys.stderr)
        return 1
    write_model(cal, out)
    print(f"calibrated {scene.name!r} from {cal.poses} board poses: reprojection RMS {cal.rms_px:.3f} px")
    print(f"{'camera':<8} {'views':>5} {'rms px':>7} {'rot °':>7} {'pos mm':>7} {'focal %':>8} {'pp px':>6} "
          f"{'contour px':>10}")
    for res in cal.cameras:
        e = res.error
        print(f"{res.camera.name:<8} {res.views:>5} {res.rms_px:>7.3f} {e['rotation_deg']:>7.3f} "
              f"{e['position_mm']:>7.2f} {max(map(abs, e['focal_pct'])):>8.3f} {max(map(abs, e['principal_px'])):>6.2f} "
              f"{e['contour_px']:>10.3f}")
    print(f"(errors against the true rig; the board's mount estimated to {cal.mount_error['position_mm']:.2f} mm, "
          f"{cal.mount_error['rotation_deg']:.3f}°)")
    print(f"   model: {out}  (use it with: --set model.file={out})")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    from .bench import format_table

    import shlex

    command = "stereo-servo " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    result = run_bench(args.scene, output=args.output, frames=args.frames, overrides=args.set, quiet=args.quiet,
                       command=command)
    print(format_table(result))
    print(f"wrote {args.output}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweeps import describe, sweep

    try:
        df = sweep(args.spec, args.output, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                   plant=True if args.plant else None, progress=True, dashboard=args.dashboard)
    except KeyboardInterrupt:
        print(f"stereo-servo: interrupted; the finished episodes are in {args.output}/results.parquet "
              "(--resume continues)", file=sys.stderr)
        return 130
    ran = df.attrs.get("ran", [])
    print(f"{describe(df)}; ran {len(ran)} now")
    print(f"   table: {Path(args.output) / 'results.parquet'} (and results.csv)")
    print(f" figures: {Path(args.output) / 'figures'}")
    return 1 if (df["status"] == "error").any() else 0


def _cmd_sweep_plot(args: argparse.Namespace) -> int:
    from .sweep_figures import plot_sweep

    for path in plot_sweep(args.dir, args.output):
        print(f"wrote {path}")
    return 0


_EXIT = "exit status: 0 done, 2 bad input (the message names the file, the key and what is allowed)"


def _epilog(example: str, exit_status: str = _EXIT) -> str:
    return f"example:\n  {example}\n\n{exit_status}"


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = argparse.ArgumentParser(prog="stereo-servo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"stereo-servo {__version__}")
    ap.add_argument("-v", "--verbose", action="store_true", help="also log the library's debug messages")
    ap.add_argument("-q", "--quiet", action="store_true", help="log warnings and errors only (no progress lines)")
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name: str, **kw) -> argparse.ArgumentParser:  # epilogs keep their line breaks
        return sub.add_parser(name, formatter_class=argparse.RawDescriptionHelpFormatter, **kw)

    p = add("list", help="list the shipped scenes", description="The shipped scenes, one per line: name and description.",
                       epilog=_epilog("stereo-servo list --paths"))
    p.add_argument("--paths", action="store_true", help="print each shipped scene file's path instead")
    p.set_defaults(func=_cmd_list)

    p = add("show", help="print a shipped scene's TOML (comments included)",
                       description="Print a shipped scene's TOML file as installed, comments included, so that it "
                       "can be copied, edited and run by path.",
                       epilog=_epilog("stereo-servo show circle > my_scene.toml && stereo-servo run my_scene.toml"))
    p.add_argument("name", help="a shipped scene's name (see `stereo-servo list`)")
    p.set_defaults(func=_cmd_show)

    def scene_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
        if default is None:
            p.add_argument("scene", help="scene file or shipped scene name (see `stereo-servo list`)")
        else:
            p.add_argument("scene", nargs="?", default=default, help=f"scene (default: {default})")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene key, e.g. controller.k=10")

    p = add("keys", help="every key a scene can set (its contour and controller kind): "
                       "key, type, default, meaning, tab-separated",
                       description="Every key the scene can set, for its contour kind and controller kind, one per "
                       "line: key<TAB>type<TAB>default<TAB>description.",
                       epilog=_epilog("stereo-servo keys circle --set controller.kind=chang_paper | grep ^controller"))
    scene_args(p, default="circle")
    p.set_defaults(func=_cmd_keys)

    p = add("export", help="write the assembled MJCF of a scene, with its meshes",
                       description="Write the scene's assembled MuJoCo model (robot, cameras, contour tube) as MJCF, "
                       "its meshes copied into meshes/ beside it and referenced by a relative path: the directory "
                       "opens in plain MuJoCo on another machine.",
                       epilog=_epilog("stereo-servo export circle -o world/ && python -m mujoco.viewer --mjcf=world/world.xml"))
    scene_args(p)
    p.add_argument("-o", "--output", default="world.xml",
                   help="a directory (gets world.xml) or the .xml file (default: world.xml); meshes/ goes beside it")
    p.set_defaults(func=_cmd_export)

    p = add("render", help="render both camera images of a scene as PNG",
                       description="Render both cameras' t = 0 images of the scene as PNG files.",
                       epilog=_epilog("stereo-servo render helix -o renders/"))
    scene_args(p)
    p.add_argument("-o", "--output", default="renders", help="output directory (default: renders)")
    p.set_defaults(func=_cmd_render)

    p = add("run", help="run one closed-loop episode",
                       description="Run one closed-loop episode (rendered images, vision, controller, IK, MuJoCo) and "
                       "write video.mp4, figure.png, metrics.json and log.npz.",
                       epilog=_epilog("stereo-servo run circle --set model_error.left.rotation_deg=10 -o runs/c10",
                                      "exit status: 0 completed (or reached, for a held target), 1 any other end "
                                      "(printed, and in metrics.json), 2 bad input"))
    scene_args(p)
    p.add_argument("-o", "--output", help="output directory (default: runs/SCENE)")
    p.add_argument("--seed", type=int, help="random seed (pixel noise)")
    p.add_argument("--no-video", action="store_true", help="do not encode video.mp4")
    p.add_argument("--rerun", metavar="PATH.rrd",
                   help="also write a Rerun recording: both images with overlays, the 3-D scene, the scalars, one row "
                   "per step (the viewer extra; open it with: rerun PATH.rrd)")
    p.add_argument("--rerun-spawn", action="store_true",
                   help="stream the recording to a Rerun viewer started for it (needs a display)")
    p.set_defaults(func=_cmd_run)

    p = add("view", help="run an episode in MuJoCo's viewer",
            description="Run one episode as `run` does, watched in MuJoCo's passive viewer in step with the "
            "simulation clock (writes no video). Needs a display; without one it exits 2: use `run --rerun` or the "
            "video instead.",
            epilog=_epilog("stereo-servo view circle --set model_error.left.rotation_deg=10",
                           "exit status: 0 completed (or reached), 1 any other end, 2 bad input or no display"))
    scene_args(p)
    p.add_argument("-o", "--output", help="also write metrics.json, log.npz and figure.png here")
    p.add_argument("--no-realtime", action="store_true", help="run as fast as it can, not held to the simulation clock")
    p.add_argument("--screenshot", metavar="PNG", help="save a picture of the display at the end (X11)")
    p.add_argument("--keep-open", type=float, default=0.0, metavar="S",
                   help="keep the window open S seconds after the end (default 0)")
    p.set_defaults(func=_cmd_view)

    p = add("calibrate", help="calibrate the cameras with a board on the arm: a camera model file",
            description="Calibrate both cameras as a user would: the arm carries a ChArUco board through "
            "automatically chosen poses in view of both cameras; OpenCV finds its corners; each camera's "
            "intrinsics, distortion and pose in the robot's base frame (and the board's mount on the flange) "
            "are solved together. Writes the model file, with the reprojection RMS and the model's errors "
            "against the true rig; a scene uses it with model.file = \"FILE\" in place of model_error.",
            epilog=_epilog("stereo-servo calibrate circle -o model.toml && stereo-servo run circle --set model.file=model.toml",
                           "exit status: 0 written, 1 the calibration failed (the reason is printed; nothing is "
                           "written), 2 bad input"))
    scene_args(p)
    p.add_argument("-o", "--output", default="model.toml", help="the model file to write (default: model.toml)")
    p.add_argument("--poses", type=int, default=20, help="board poses to capture (default: 20)")
    p.add_argument("--mount-tolerance-mm", type=float, default=2.0, metavar="MM",
                   help="how far the board's true mount on the flange may be from its nominal one (default: 2)")
    p.add_argument("--mount-tolerance-deg", type=float, default=1.0, metavar="DEG",
                   help="and how much turned (default: 1)")
    p.add_argument("--max-tilt-deg", type=float, default=40.0, metavar="DEG",
                   help="the boards' largest tilt from facing the cameras (default: 40; 0: all parallel, degenerate)")
    p.add_argument("--seed", type=int, default=0, help="seed of the poses, the mount's error and the sensor noise")
    p.set_defaults(func=_cmd_calibrate)

    p = add("bench", help="per-step cost against the rendering floor",
                       description="Time the control step's phases against the rendering floor and write the JSON.",
                       epilog=_epilog("stereo-servo bench circle -o bench.json"))
    p.add_argument("scene", nargs="?", default="circle")
    p.add_argument("-o", "--output", default="bench.json")
    p.add_argument("--frames", type=int, default=200, help="frames per timing (default: 200)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key for every timed episode (e.g. rig.resolution=[640,480])")
    p.set_defaults(func=_cmd_bench)

    p = add("sweep", help="many episodes on Dask (LocalCluster or a scheduler): one results table",
                       description="Run the episodes of a sweep spec on Dask and collect one results table "
                       "(results.parquet, results.csv) with its figures.",
                       epilog=_epilog("stereo-servo sweep ladder.toml -o sweeps/ladder --plant",
                                      "exit status: 0 every episode gave a result, 1 some rows are `error`, "
                                      "2 bad input, 130 interrupted"))
    p.add_argument("spec", help="sweep spec (TOML: scenes, seeds, [grid], [random], [set]; see the README)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="results directory")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes, one thread each (default: CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (e.g. tcp://host:8786) instead")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in DIR/results.parquet")
    p.add_argument("--plant", action="store_true", help="the kinematic plant (ideal measurements, no rendering)")
    p.add_argument("--dashboard", metavar="HOST:PORT", help="serve the LocalCluster's Dask dashboard there "
                   "(':0': every interface; default: 127.0.0.1 on a free port, on a terminal only)")
    p.set_defaults(func=_cmd_sweep)

    p = add("sweep-plot", help="redraw a sweep's figures from DIR/results.parquet",
                       description="Redraw a sweep's figures from its results table.",
                       epilog=_epilog("stereo-servo sweep-plot sweeps/ladder"))
    p.add_argument("dir", metavar="DIR", help="a sweep's results directory")
    p.add_argument("-o", "--output", help="figure directory (default: DIR/figures)")
    p.set_defaults(func=_cmd_sweep_plot)
    return ap


class _StderrHandler(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is at each message (a redirected or captured stderr too)."""

    @property
    def stream(self):  # noqa: D401
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


def _configure_logging(verbose: bool, quiet: bool) -> None:
    """The library logs (``logging.getLogger("stereo_servo…")``); the command shows its INFO
    and above on stderr, one line each (``-v``: DEBUG too, ``-q``: WARNING and above)."""
    logger = logging.getLogger("stereo_servo")
    logger.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    if not any(getattr(h, "_stereo_servo_cli", False) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("stereo-servo: %(message)s"))
        handler._stereo_servo_cli = True
        logger.addHandler(handler)
        logger.propagate = False


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _configure_logging(args.verbose, args.quiet)
    try:
        return args.func(args)
    except StereoServoError as exc:
        print(f"stereo-servo: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `stereo-servo show circle | head`: the reader left, not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0
    except OSError as exc:  # a file that cannot be written (export, bench): one line, no traceback
        print(f"stereo-servo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside an episode (which ends `interrupted` and keeps its results)
        print("stereo-servo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
