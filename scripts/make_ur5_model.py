"""Generate ``models/ur5.xml``: the UR5 robot file (MJCF) from example-robot-data's URDF.

MuJoCo's compiler reads the URDF (collision .stl meshes stand in for the .dae visuals, which
MuJoCo cannot read); this script then adds, with MjSpec:
- position-servo actuators on every joint (gains that hold the arm against gravity, force
  limits = the URDF efforts), joint armature and damping, gravity compensation;
- the URDF's joint ranges and velocity limits (``<custom><numeric name="velocity_limit">``);
- the tool on ``tool0``: a slim rod ending in a red sphere and the ``tip`` site;
- ``visual`` / ``collision`` default classes and a ``home`` keyframe with the tool pointing
  along +x (towards the cameras of the shipped scenes).

Mesh paths are written as bare file names: the loader sets ``meshdir`` to the installed
package at load time, so no mesh is copied into the repository.

Run:  python scripts/make_ur5_model.py   (writes models/ur5.xml)
"""

from __future__ import annotations

import argparse
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from stereo_servo.robot import HOME, JOINT_NAMES, ROBOT_XML, TOOL, ur5_mesh_dir, ur5_urdf_path

# Position-servo stiffness per joint [N·m/rad] and the URDF effort limits [N·m].
KP = (2000.0, 2000.0, 1500.0, 400.0, 400.0, 300.0)
ARMATURE = 0.1  # [kg·m²] reflected rotor inertia (the UR5's harmonic drives), steadies 2 ms steps
DAMPING = 1.0  # [N·m·s/rad] joint viscous friction



def urdf_for_mujoco(urdf_path: Path) -> str:
    """URDF text without its .dae visuals, with a MuJoCo compiler block."""
    text = urdf_path.read_text()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    block = '<mujoco><compiler strippath="true" fusestatic="false" balanceinertia="true"/></mujoco>'
    i = text.index(">", text.index("<robot")) + 1
    return text[:i] + block + text[i:]


def build_spec() -> mujoco.MjSpec:
    urdf = ur5_urdf_path()
    # The URDF parser needs the mesh directory while it reads; we clear it afterwards.
    spec = mujoco.MjSpec.from_string(urdf_for_mujoco(urdf).replace(
        '<compiler ', f'<compiler meshdir="{ur5_mesh_dir()}" ', 1))
    spec.modelname = "ur5"
    # The URDF importer discards "visual" geoms (contype = conaffinity = 0) by default; ours
    # are all visual-only on purpose, so keep them.
    spec.compiler.discardvisual = False
    vel_limits = []
    root = ET.parse(urdf).getroot()
    limits = {j.get("name"): j.find("limit") for j in root.findall("joint")}
    for name, kp in zip(JOINT_NAMES, KP):
        joint = spec.joint(name)
        lim = limits[name]
        lo, hi, effort = float(lim.get("lower")), float(lim.get("upper")), float(lim.get("effort"))
        vel_limits.append(float(lim.get("velocity")))
        joint.range = [lo, hi]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.armature = ARMATURE
        joint.damping = [DAMPING, 0.0, 0.0]  # MuJoCo ≥ 4: polynomial coefficients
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

    # The tool on tool0 (the URDF's flange frame, kept as a body: fusestatic is off).
    tool0 = spec.body("tool0")
    tool0.add_site(name="tool0", size=[0.002, 0, 0], rgba=[0, 0, 0, 0])
    tool0.add_geom(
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
    tool0.add_geom(
        name="tip",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=[0, 0, TOOL.tip_offset],
        size=[TOOL.tip_radius, 0, 0],
        material=mat.name,
        contype=0,
        conaffinity=0,
        mass=0.01,
    )
    tool0.add_site(name="tip", pos=[0, 0, TOOL.tip_offset], size=[0.001, 0, 0], rgba=[0, 0, 0, 0])
    tool0.gravcomp = 1.0

    spec.add_key(name="home", qpos=HOME.tolist(), ctrl=HOME.tolist())
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return spec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", type=Path, default=ROBOT_XML)
    args = ap.parse_args(argv)
    spec = build_spec()
    # to_xml compiles, so the mesh directory must be real here; it is then dropped from the
    # file, and the loader points it at the installed package.
    xml = re.sub(r'\s*meshdir="[^"]*"', "", spec.to_xml())
    header = (
        "<!-- Generated by scripts/make_ur5_model.py from example-robot-data's ur5_robot.urdf.\n"
        "     Do not edit by hand: re-run the script. Mesh files resolve against the installed\n"
        "     package (stereo_servo.robot.ur5_mesh_dir()) when the model is loaded. -->\n"
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(header + xml)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
