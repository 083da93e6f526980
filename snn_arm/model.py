"""The MJCF model of the planar arm (docs/tasks.md, the arm), generated for any size and grid map.

Units: metres for lengths (one link is ``link_length``), radians for joint angles.
The arm lies in the x-y plane, base at the origin, hinges along z, joint angles relative
to the parent link. Every joint has a position actuator; the learners set joint targets.

Servo tuning: links are nearly massless and every joint carries ``ARMATURE``, so each
joint behaves as an independent unit-inertia servo ``q'' = KP (q* - q) - DAMPING q'``
(the links' mass is scaled with the arm's size so that the whole chain's inertia about the
base stays ``CHAIN_INERTIA`` of the armature: joints do not push each other around),
critically damped with natural frequency ``OMEGA``; the ``implicitfast`` integrator treats
the damping implicitly, so a 5 ms step stays stable. The settling time this gives is
measured by ``tests/test_model.py`` and documented in docs/tasks.md.
"""

from __future__ import annotations

import math
import numbers
import xml.etree.ElementTree as ET

from snn_arm import grid as grid_lib

TIMESTEP = 0.005          # s
OMEGA = 100.0             # rad/s, natural frequency of each joint servo
ARMATURE = 1.0            # kg m^2, dominates the links' own inertia (see CHAIN_INERTIA)
KP = ARMATURE * OMEGA ** 2
DAMPING = 2.0 * ARMATURE * OMEGA   # critical damping
CHAIN_INERTIA = 1e-3      # the chain's inertia about the base, as a fraction of ARMATURE
LINK_RADIUS = 0.07        # of link_length (visible in a 480 px top view of 21 cells)
EE_RADIUS = 0.08          # of link_length
WALL_HALF_HEIGHT = 0.25   # of link_length

# Collision filtering: walls have contype WALL_BIT; geoms that may touch them have
# conaffinity WALL_BIT and contype 0, so the arm never collides with itself and walls
# never with each other. Every contact MuJoCo reports is therefore an arm-wall touch.
WALL_BIT = 1
COLLISIONS = ("end_effector", "arm")

# Sensors, recorded by mujoco.rollout at every physics step (snn_arm/suite/common.py,
# snn_arm/batch.py): the end effector's position, and, with walls, the number of contacts.
# They only read the state: the dynamics are the same with or without them.
EE_SENSOR = "end_effector"
WALL_SENSOR = "wall_contact"


def joint_ranges(n_links: int, task: str) -> list[tuple[float, float] | None]:
    """Per joint: the (low, high) limit of its angle and target, or None when unlimited.

    reach: every target lies in (-pi, pi] (docs/tasks.md, reach), no limit is needed on the joint.
    navigate: joints 2..n are limited to [0, pi], the base joint is free (docs/tasks.md, navigate).
    """
    if task == "reach":
        return [None] * n_links
    if task == "navigate":
        return [None] + [(0.0, math.pi)] * (n_links - 1)
    raise ValueError(f"unknown task {task!r}; expected 'reach' or 'navigate'")


MAX_LINKS = 100                   # MuJoCo compiles and settles every arm up to these sizes
LINK_LENGTHS = (0.01, 100.0)      # (tested in tests/test_model.py); beyond, its compiler refuses


def check_arm(n_links, link_length) -> None:
    """ValueError unless n_links is an integer in [1, MAX_LINKS] and link_length a number in LINK_LENGTHS."""
    if not isinstance(n_links, numbers.Integral) or isinstance(n_links, bool) or not 1 <= n_links <= MAX_LINKS:
        raise ValueError(f"n_links must be an integer from 1 to {MAX_LINKS}, got {n_links!r}")
    low, high = LINK_LENGTHS
    if (not isinstance(link_length, numbers.Real) or isinstance(link_length, bool)
            or not math.isfinite(link_length) or not low <= link_length <= high):
        raise ValueError(f"link_length must be a number from {low:g} to {high:g}, got {link_length!r}")


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def make_arm(n_links: int = 10, link_length: float = 1.0, task: str = "reach",
             grid: grid_lib.Grid | None = None, collision: str = "end_effector") -> str:
    """Returns the MJCF XML of an ``n_links`` arm, with walls from ``grid`` if given.

    ``collision`` says which geoms touch walls: ``"end_effector"`` (the thesis) or
    ``"arm"`` (every link and the end effector).
    """
    check_arm(n_links, link_length)
    if grid is not None and grid.cell_size != link_length:
        raise ValueError(f"the grid's cells are {grid.cell_size} wide but the links {link_length} long; "
                         "parse the map with cell_size=link_length")
    if collision not in COLLISIONS:
        raise ValueError(f"collision must be one of {COLLISIONS}, got {collision!r}")
    n_links = int(n_links)
    ranges = joint_ranges(n_links, task)
    L = float(link_length)
    # n links of mass m at distances ~(k - 1/2) L from the base: inertia ~ m L^2 n^3 / 3.
    link_mass = 3 * CHAIN_INERTIA * ARMATURE / (n_links ** 3 * L ** 2)

    root = ET.Element("mujoco", model=f"{task}_arm_{n_links}")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=_fmt(TIMESTEP), integrator="implicitfast", gravity="0 0 0")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1280", offheight="1280")
    ET.SubElement(visual, "quality", shadowsize="0", offsamples="0")
    ET.SubElement(visual, "map", znear="0.01")
    # Flat, even light from the camera: colours in the top view stay what the materials say.
    ET.SubElement(visual, "headlight", ambient="0.5 0.5 0.5", diffuse="0.5 0.5 0.5", specular="0 0 0")

    # Half extent of what the camera must show: the arm's reach, or the whole map.
    half = n_links * L * 1.1
    if grid is not None:
        x0, x1, y0, y1 = grid.bounds()
        half = max(abs(x0), abs(x1), abs(y0), abs(y1)) * 1.02

    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="cells", type="2d", builtin="checker", width="64", height="64",
                  rgb1="0.93 0.93 0.93", rgb2="0.86 0.86 0.86")
    # Placeholder repeat, set below once the floor's size is known.
    cells = ET.SubElement(asset, "material", name="cells", texture="cells")
    ET.SubElement(asset, "material", name="link", rgba="0.2 0.4 0.8 1")
    ET.SubElement(asset, "material", name="wall", rgba="0.45 0.45 0.45 1")
    ET.SubElement(asset, "material", name="target", rgba="0.9 0.1 0.1 1")

    default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", type="hinge", axis="0 0 1", armature=_fmt(ARMATURE), damping=_fmt(DAMPING))
    ET.SubElement(default, "geom", contype="0", conaffinity="0")
    ET.SubElement(default, "position", kp=_fmt(KP))

    world = ET.SubElement(root, "worldbody")
    # Floor a little below the arm; with a grid its checker squares are the cells.
    floor_half = half
    floor_pos = (0.0, 0.0)
    if grid is not None:
        x0, x1, y0, y1 = grid.bounds()
        floor_half = max(x1 - x0, y1 - y0) / 2
        floor_pos = ((x0 + x1) / 2, (y0 + y1) / 2)
    # A checker repeat holds 2 x 2 squares: one square per cell, aligned with the grid.
    cells.set("texrepeat", _fmt(floor_half / L, floor_half / L))
    ET.SubElement(world, "geom", name="floor", type="plane", pos=_fmt(*floor_pos, -WALL_HALF_HEIGHT * L),
                  size=_fmt(floor_half, floor_half, 0.1), material="cells")
    fovy = 45.0
    height = half / math.tan(math.radians(fovy / 2))
    ET.SubElement(world, "camera", name="top", pos=_fmt(0, 0, height), xyaxes="1 0 0 0 1 0", fovy=_fmt(fovy))

    if grid is not None:
        for (r0, c0), lo, hi in grid.wall_rects():
            ET.SubElement(world, "geom", name=f"wall_{r0}_{c0}", type="box", material="wall",
                          pos=_fmt(*(lo + hi) / 2, 0), size=_fmt(*(hi - lo) / 2, WALL_HALF_HEIGHT * L),
                          contype=str(WALL_BIT), conaffinity="0")

    # The target marker: a red cross on a mocap body, moved by the task, never colliding.
    target = ET.SubElement(world, "body", name="target", mocap="true", pos=_fmt(n_links * L, 0, 0))
    for name, euler in (("target_a", 0.25 * math.pi), ("target_b", -0.25 * math.pi)):
        ET.SubElement(target, "geom", name=name, type="box", material="target",
                      size=_fmt(0.35 * L, 0.1 * L, 0.01 * L), euler=_fmt(0, 0, euler), pos=_fmt(0, 0, 0.3 * L))

    link_touches = collision == "arm"
    parent = world
    for k in range(n_links):
        body = ET.SubElement(parent, "body", name=f"link{k + 1}", pos=_fmt(L if k else 0, 0, 0))
        joint = ET.SubElement(body, "joint", name=f"q{k + 1}")
        if ranges[k] is not None:
            joint.set("range", _fmt(*ranges[k]))
        geom = ET.SubElement(body, "geom", name=f"link{k + 1}", type="capsule", fromto=_fmt(0, 0, 0, L, 0, 0),
                             size=_fmt(LINK_RADIUS * L), mass=_fmt(link_mass), material="link")
        if link_touches:
            geom.set("conaffinity", str(WALL_BIT))
        parent = body
    ET.SubElement(parent, "geom", name="end_effector", type="sphere", pos=_fmt(L, 0, 0),
                  size=_fmt(EE_RADIUS * L), mass=_fmt(link_mass), rgba="0.1 0.1 0.1 1",
                  conaffinity=str(WALL_BIT))
    ET.SubElement(parent, "site", name="end_effector", pos=_fmt(L, 0, 0), size=_fmt(0.02 * L))

    actuator = ET.SubElement(root, "actuator")
    for k in range(n_links):
        act = ET.SubElement(actuator, "position", name=f"q{k + 1}", joint=f"q{k + 1}")
        if ranges[k] is not None:
            act.set("ctrlrange", _fmt(*ranges[k]))
    sensor = ET.SubElement(root, "sensor")
    ET.SubElement(sensor, "framepos", name=EE_SENSOR, objtype="site", objname="end_effector")
    if grid is not None and grid.walls.any():
        # No matching criteria: every contact counts, and every contact is an arm-wall touch.
        ET.SubElement(sensor, "contact", name=WALL_SENSOR, data="found")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


DEFAULT_MODELS = {
    "reach": dict(task="reach"),
    "navigate": dict(task="navigate", grid_text=grid_lib.DEFAULT_MAP),
    "navigate_maze": dict(task="navigate", grid_text=grid_lib.MAZE_MAP),
}


def default_model(name: str) -> str:
    """The MJCF of one of ``DEFAULT_MODELS`` (10 links of length 1)."""
    kwargs = dict(DEFAULT_MODELS[name])
    text = kwargs.pop("grid_text", None)
    return make_arm(grid=grid_lib.parse(text) if text else None, **kwargs)
