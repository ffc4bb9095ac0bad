"""``stereo-servo``: headless command-line front end.

    stereo-servo list                          shipped scenes, one line each
    stereo-servo keys [SCENE] [--set ...]      every key the scene can set: key, type, default, meaning
    stereo-servo export SCENE -o world.xml     the assembled MJCF (opens in MuJoCo's viewer)
    stereo-servo render SCENE -o DIR           both camera images as PNG
    stereo-servo run SCENE [-o DIR] [--set key=value ...] [--seed N] [--no-video]
    stereo-servo bench [SCENE] [-o bench.json] [--set key=value ...]
    stereo-servo sweep SPEC.toml -o DIR [--workers N] [--scheduler ADDRESS] [--resume] [--plant]
    stereo-servo sweep-plot DIR                redraw a sweep's figures from its table

Errors in the user's input (a bad scene file, an unknown key, an output directory that cannot
be created or written) print one clear line and exit with status 2, without a traceback; the
output directory is checked before an episode starts, so a bad one never costs a run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import StereoServoError

__all__ = ["main"]


def _cmd_list(args: argparse.Namespace) -> int:
    from .scene import list_scenes

    scenes = list_scenes()
    width = max(len(n) for n, _ in scenes)
    for name, desc in scenes:
        print(f"{name:<{width}}  {desc}")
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
    result = run_episode(scene, out_dir=out, video=not args.no_video, progress=True)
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
    return 0 if m["status"] in ("completed", "reached") else 1


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    run_bench(args.scene, output=args.output, frames=args.frames, overrides=args.set)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweeps import describe, sweep

    try:
        df = sweep(args.spec, args.output, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                   plant=True if args.plant else None, progress=True)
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


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    ap = argparse.ArgumentParser(prog="stereo-servo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"stereo-servo {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list the shipped scenes")
    p.set_defaults(func=_cmd_list)

    def scene_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
        if default is None:
            p.add_argument("scene", help="scene file or shipped scene name (see `stereo-servo list`)")
        else:
            p.add_argument("scene", nargs="?", default=default, help=f"scene (default: {default})")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene key, e.g. controller.k=10")

    p = sub.add_parser("keys", help="every key a scene can set (its contour and controller kind): "
                       "key, type, default, meaning, tab-separated")
    scene_args(p, default="circle")
    p.set_defaults(func=_cmd_keys)

    p = sub.add_parser("export", help="write the assembled MJCF of a scene")
    scene_args(p)
    p.add_argument("-o", "--output", default="world.xml", help="output .xml (default: world.xml)")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("render", help="render both camera images of a scene as PNG")
    scene_args(p)
    p.add_argument("-o", "--output", default="renders", help="output directory (default: renders)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("run", help="run one closed-loop episode")
    scene_args(p)
    p.add_argument("-o", "--output", help="output directory (default: runs/SCENE)")
    p.add_argument("--seed", type=int, help="random seed (pixel noise)")
    p.add_argument("--no-video", action="store_true", help="do not encode video.mp4")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("bench", help="per-step cost against the rendering floor")
    p.add_argument("scene", nargs="?", default="circle")
    p.add_argument("-o", "--output", default="bench.json")
    p.add_argument("--frames", type=int, default=200, help="frames per timing (default: 200)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key for every timed episode (e.g. rig.resolution=[640,480])")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("sweep", help="many episodes on Dask (LocalCluster or a scheduler): one results table")
    p.add_argument("spec", help="sweep spec (TOML: scenes, seeds, [grid], [random], [set]; see the README)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="results directory")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes, one thread each (default: CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (e.g. tcp://host:8786) instead")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in DIR/results.parquet")
    p.add_argument("--plant", action="store_true", help="the kinematic plant (ideal measurements, no rendering)")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("sweep-plot", help="redraw a sweep's figures from DIR/results.parquet")
    p.add_argument("dir", metavar="DIR", help="a sweep's results directory")
    p.add_argument("-o", "--output", help="figure directory (default: DIR/figures)")
    p.set_defaults(func=_cmd_sweep_plot)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except StereoServoError as exc:
        print(f"stereo-servo: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file that cannot be written (export, bench): one line, no traceback
        print(f"stereo-servo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside an episode (which ends `interrupted` and keeps its results)
        print("stereo-servo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
