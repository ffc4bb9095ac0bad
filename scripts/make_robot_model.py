"""Generate ``models/<name>.xml``: a registry robot's file (MJCF) from example-robot-data's URDF.

MuJoCo's compiler reads the URDF (collision .stl meshes stand in for the .dae visuals, which
MuJoCo cannot read; the joints the robot locks, such as a gripper's fingers, become fixed);
this script then adds, with MjSpec:
- position-servo actuators on every arm joint (gains that hold the arm against gravity, force
  limits = the URDF efforts), joint armature and damping, gravity compensation;
- the URDF's joint ranges and velocity limits (``<custom><numeric name="velocity_limit">``);
- the tool on the robot's flange: a slim rod ending in a red sphere and the ``tip`` site;
- ``visual`` / ``collision`` default classes and a ``home`` keyframe (the robot's home posture).

Everything robot-specific comes from its entry in :data:`stereo_servo.robots.ROBOTS`.
Mesh paths are written as bare file names: the loader sets ``meshdir`` to the installed
package at load time, so no mesh is copied into the repository.

Run:  python scripts/make_robot_model.py ur5     (writes models/ur5.xml; also: panda, --all)
"""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from stereo_servo.robot import TOOL
from stereo_servo.robots import ROBOTS, RobotSpec


def urdf_for_mujoco(robot: RobotSpec) -> str:
    """URDF text without its .dae visuals, the locked joints fixed, with a MuJoCo compiler block."""
    text = robot.urdf_path().read_text()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    for name, value in robot.locked.items():
        if value != 0.0:
            raise NotImplementedError(f"{robot.name}: locking {name} away from 0 is not supported")
        pattern = rf'(<joint name="{name}" type=")\w+(">.*?</joint>)'
        text, n = re.subn(pattern, lambda m: m.group(1) + "fixed" + re.sub(r"<mimic[^>]*/>", "", m.group(2)),
                          text, flags=re.S)
        if n != 1:
            raise ValueError(f"{robot.name}: locked joint {name} not found in {robot.urdf}")
    block = '<mujoco><compiler strippath="true" fusestatic="false" balanceinertia="true"/></mujoco>'
    i = text.index(">", text.index("<robot")) + 1
    return text[:i] + block + text[i:]


def build_spec(robot: RobotSpec) -> mujoco.MjSpec:
    # The URDF parser needs the mesh directory while it reads; we clear it afterwards.
    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(robot).replace(
        '<compiler ', f'<compiler meshdir="{robot.mesh_path()}" ', 1))
    spec.modelname = robot.name
    # The URDF importer discards "visual" geoms (contype = conaffinity = 0) by default; ours
    # are all visual-only on purpose, so keep them.
    spec.compiler.discardvisual = False
    vel_limits = []
    root = ET.parse(robot.urdf_path()).getroot()
    limits = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    servo = robot.servo
    for name, kp in zip(robot.joint_names, servo.kp):
        joint = spec.joint(name)
        lim = limits[name]
        lo, hi, effort = float(lim.get("lower")), float(lim.get("upper")), float(lim.get("effort"))
        vel_limits.append(float(lim.get("velocity")))
        joint.range = [lo, hi]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.armature = servo.armature
        joint.damping = [servo.damping, 0.0, 0.0]  # MuJoCo ≥ 4: polynomial coefficients
        joint.actfrcrange = [-effort, effort]
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act = spec.add_actuator(name=name.replace("_joint", ""), target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, dampratio=1.0)
        act.ctrlrange = [lo, hi]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.add_numeric(name="velocity_limit", data=vel_limits, size=len(vel_limits))

    # Gravity compensation on every arm body: the servos then only track, they do not sag.
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0

    # Default classes: robot geoms are grey, visual-only (no contacts with the scene).
    for geom in spec.geoms:
        geom.rgba = [0.72, 0.72, 0.74, 1.0]
        geom.contype = 0
        geom.conaffinity = 0

    # The tool on the flange (the URDF's link, kept as a body: fusestatic is off).
    flange = spec.body(robot.flange)
    flange.add_site(name="tool0", size=[0.002, 0, 0], rgba=[0, 0, 0, 0])
    flange.add_geom(
        name="tool_rod",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0, 0, 0, 0, 0, TOOL.rod_length],
        size=[TOOL.rod_radius, 0, 0],
        rgba=[*TOOL.rod_rgb, 1.0],
        contype=0,
        conaffinity=0,
        mass=0.05,
    )
    mat = spec.add_material(name="tip", rgba=[*TOOL.tip_rgb, 1.0], emission=1.0, specular=0.0, shininess=0.0)
    flange.add_geom(
        name="tip",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=[0, 0, TOOL.tip_offset],
        size=[TOOL.tip_radius, 0, 0],
        material=mat.name,
        contype=0,
        conaffinity=0,
        mass=0.01,
    )
    flange.add_site(name="tip", pos=[0, 0, TOOL.tip_offset], size=[0.001, 0, 0], rgba=[0, 0, 0, 0])
    flange.gravcomp = 1.0

    spec.add_key(name="home", qpos=robot.home.tolist(), ctrl=robot.home.tolist())
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if servo.critical_at == "home":
        _critically_damped_at_home(spec, robot)
    elif servo.critical_at != "qpos0":
        raise ValueError(f"{robot.name}: servo.critical_at must be 'qpos0' or 'home', got {servo.critical_at!r}")
    return spec


def _critically_damped_at_home(spec: mujoco.MjSpec, robot: RobotSpec) -> None:
    """Servo damping kv = 2 √(kp M_ii) from the joint-space inertia M at the home posture
    (armature included), instead of MuJoCo's dampratio evaluated at the zero configuration."""
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = robot.home
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    for name, kp in zip(robot.joint_names, robot.servo.kp):
        dof = model.joint(name).dofadr[0]
        act = spec.actuator(name.replace("_joint", ""))
        act.set_to_position(kp=kp, kv=float(2.0 * np.sqrt(kp * M[dof, dof])))


def robot_xml(robot: RobotSpec) -> str:
    """The robot file's text."""
    spec = build_spec(robot)
    # to_xml compiles, so the mesh directory must be real here; it is then dropped from the
    # file, and the loader points it at the installed package.
    xml = re.sub(r'\s*meshdir="[^"]*"', "", spec.to_xml())
    header = (
        f"<!-- Generated by scripts/make_robot_model.py {robot.name} from example-robot-data's "
        f"{Path(robot.urdf).name}.\n"
        "     Do not edit by hand: re-run the script. Mesh files resolve against the installed\n"
        f"     package (stereo_servo.robots.ROBOTS[{robot.name!r}].mesh_path()) when the model is loaded. -->\n"
    )
    return header + xml


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("robot", nargs="?", choices=list(ROBOTS), help="registry name (default with --all: every robot)")
    ap.add_argument("--all", action="store_true", help="write every registry robot's file")
    ap.add_argument("-o", "--output", type=Path, help="output file (default: models/<robot>.xml)")
    args = ap.parse_args(argv)
    if args.all == (args.robot is not None):
        ap.error("give one robot name or --all")
    if args.all and args.output is not None:
        ap.error("--output needs a single robot")
    for robot in ROBOTS.values() if args.all else [ROBOTS[args.robot]]:
        out = args.output or robot.mjcf_path
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(robot_xml(robot))
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
