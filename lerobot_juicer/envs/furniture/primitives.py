"""Building blocks for furniture parts, from MuJoCo primitives only (convex hulls would fill the holes).

- contact classes: parts, the table, and a "plate" class whose geoms do not collide with the table;
- a plate with square openings, a hole (ring of boxes tangent to a circle) in each opening;
- a virtual nut per hole (reference/mujoco.md §5, one_leg_prototype.md §4): a hinge and a slide along the hole
  axis, coupled by a joint equality (the thread), carrying the stop disk that holds a peg at the thread start;
  a leg is fastened by activating a weld between it and the nut, after which turning the leg drives it down.

Collision-bit trick (prototype §1): plate geoms use contype 4 / conaffinity 1 and the table contype 2 /
conaffinity 1, so the dozens of plate boxes never generate contacts with the table (a thin bottom slab does);
they still collide with legs, fingers, robot and obstacles (contype 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

PART_FRICTION = [0.15, 0.005, 0.0001]  # FurnitureSim part friction 0.15
TABLE_FRICTION = [0.10, 0.005, 0.0001]
PART_SOLREF = [0.005, 1.0]
PART_SOLIMP = [0.95, 0.99, 0.001, 0.5, 2.0]

CONTYPE_DEFAULT, CONTYPE_TABLE, CONTYPE_PLATE = 1, 2, 4


def add_part_geom(body: mujoco.MjsBody, kind: str, size, pos=(0, 0, 0), quat=(1, 0, 0, 0), rgba=None,
                  plate: bool = False, density: float | None = None, name: str = "", fromto=None,
                  contact: bool = True) -> mujoco.MjsGeom:
    types = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
             "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
    g = body.add_geom()
    if name:
        g.name = name
    g.type = types[kind]
    g.size = list(size) + [0.0] * (3 - len(size))
    if fromto is not None:
        g.fromto = list(fromto)
    else:
        g.pos = list(pos)
        g.quat = list(quat)
    g.friction = PART_FRICTION
    g.condim = 4
    g.solref = PART_SOLREF
    g.solimp = PART_SOLIMP
    if contact:
        g.contype = CONTYPE_PLATE if plate else CONTYPE_DEFAULT
        g.conaffinity = 1
    else:
        g.contype = g.conaffinity = 0
    if rgba is not None:
        g.rgba = list(rgba)
    if density is not None:
        g.density = density
    return g


def set_damping(joint: mujoco.MjsJoint, value: float) -> None:
    """Joint damping is a scalar in MuJoCo 3.x and a polynomial (3 coefficients) in 4.x."""
    try:
        joint.damping = value
    except TypeError:
        joint.damping = [value, 0.0, 0.0]


def add_plate_with_openings(body, half_x: float, half_y: float, half_z: float, openings_xz, opening_half: float,
                            density: float, rgba, slab: float = 0.002) -> None:
    """A plate (thickness axis = local y) tiled by boxes around square openings, plus a thin bottom slab.

    The openings are left empty (holes are added into them). Tiling: the x and z axes are cut into strips at
    the opening edges; every (x strip, z strip) cell that is not an opening becomes a box, merged along x
    where a whole row is solid.
    """
    y_lo, y_hi = -half_y + slab, half_y
    ym, yh = (y_lo + y_hi) / 2, (y_hi - y_lo) / 2
    centres = sorted({c for xz in openings_xz for c in xz})

    def strips(lo, hi):
        edges = [lo]
        for c in centres:
            edges += [c - opening_half, c + opening_half]
        edges.append(hi)
        return [(edges[i], edges[i + 1], i % 2 == 1) for i in range(len(edges) - 1)]  # (a, b, is_opening)

    xs, zs = strips(-half_x, half_x), strips(-half_z, half_z)
    openings = {(round(x, 6), round(z, 6)) for x, z in openings_xz}
    for za, zb, z_open in zs:
        if not z_open:  # a solid row across the whole plate
            add_part_geom(body, "box", [half_x, yh, (zb - za) / 2], [0, ym, (za + zb) / 2], rgba=rgba, plate=True,
                          density=density)
            continue
        for xa, xb, x_open in xs:
            key = (round((xa + xb) / 2, 6), round((za + zb) / 2, 6))
            if x_open and key in openings:
                continue
            add_part_geom(body, "box", [(xb - xa) / 2, yh, (zb - za) / 2], [(xa + xb) / 2, ym, (za + zb) / 2],
                          rgba=rgba, plate=True, density=density)
    # Only the slab touches the table (contype 1): 4 contacts at rest instead of ~100.
    add_part_geom(body, "box", [half_x, slab / 2, half_z], [0, -half_y + slab / 2, 0], rgba=rgba, density=density)


def add_round_hole(body, centre_xz, top_y: float, bottom_y: float, radius: float, opening_half: float, depth: float,
                   density: float, rgba, n_boxes: int = 12) -> None:
    """A cylindrical hole of `radius` and `depth` below `top_y`: a ring of boxes whose inner faces are tangent to
    the circle, filling the square opening, and a filler box below it down to `bottom_y`."""
    cx, cz = centre_xz
    wall = opening_half - radius
    half_chord = radius * np.tan(np.pi / n_boxes) * 1.02 + 0.0005
    yc = top_y - depth / 2
    for k in range(n_boxes):
        phi = 2 * np.pi * k / n_boxes
        r = radius + wall / 2
        # Box local x is radial: rotate about the part's y axis by -phi so that x maps to (cos phi, 0, sin phi).
        quat = [np.cos(-phi / 2), 0.0, np.sin(-phi / 2), 0.0]
        add_part_geom(body, "box", [wall / 2, depth / 2, half_chord], [cx + r * np.cos(phi), yc, cz + r * np.sin(phi)],
                      quat=quat, rgba=rgba, plate=True, density=density)
    filler_top = top_y - depth
    add_part_geom(body, "box", [opening_half, (filler_top - bottom_y) / 2, opening_half],
                  [cx, (filler_top + bottom_y) / 2, cz], rgba=rgba, plate=True, density=density)


@dataclass(frozen=True)
class NutSpec:
    """Thread of a virtual nut: `travel` radians of turning drive the fastened part `lead` metres down."""

    engagement_depth: float = 0.006  # the peg rests this deep before it is screwed (the stop disk)
    lead: float = 0.0065  # axial travel over the whole thread
    travel: float = 2 * np.pi  # one full turn: final yaw = yaw at engagement (FurnitureBench's check is not 90° symmetric)
    frictionloss: float = 0.02  # self-locking before fastening, and the reaction torque on the part while screwing


def _add_limited_joint(body, name, kind, limits, damping, armature, frictionloss=0.0) -> mujoco.MjsJoint:
    """A joint along the body's z axis with stiff range limits."""
    j = body.add_joint()
    j.name = name
    j.type = kind
    j.axis = [0, 0, 1]
    j.range = list(limits)
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    set_damping(j, damping)
    j.armature = armature
    j.frictionloss = frictionloss
    j.solref_limit = [0.004, 1.0]
    return j


def add_nut(spec: mujoco.MjSpec, parent, name: str, pos, hole_radius: float, nut: NutSpec) -> None:
    """Virtual nut as a child of `parent` at `pos` (part frame), its z axis along the part's +y (the hole axis)."""
    body = parent.add_body()
    body.name = name
    body.pos = list(pos)
    body.quat = [np.sqrt(0.5), -np.sqrt(0.5), 0, 0]  # Rx(-90deg): nut z = part +y
    hinge = _add_limited_joint(body, f"{name}_hinge", mujoco.mjtJoint.mjJNT_HINGE, (-nut.travel, 0.0), damping=0.02,
                               armature=0.001, frictionloss=nut.frictionloss)
    # A light slide overshoots its stop under the thread's axial force: give it armature.
    slide = _add_limited_joint(body, f"{name}_slide", mujoco.mjtJoint.mjJNT_SLIDE, (-nut.lead, 0.0), damping=0.5,
                               armature=0.05)
    # The stop disk rides on the nut: it holds the peg at the thread start, then goes down with it.
    g = add_part_geom(body, "cylinder", [hole_radius - 0.0005, 0.001], [0, 0, -0.001], rgba=[0.3, 0.3, 0.3, 0.0])
    g.mass = 0.001
    g.group = 3
    thread = spec.add_equality()
    thread.name = f"{name}_thread"
    thread.type = mujoco.mjtEq.mjEQ_JOINT
    thread.name1 = slide.name
    thread.name2 = hinge.name
    data = np.zeros(len(thread.data))
    data[1] = nut.lead / nut.travel
    thread.data = data
    thread.solref = [0.004, 1.0]
    # A hard impedance: with MuJoCo's default (0.9, 0.95) a 5 N push slides the nut 4 mm without turning it.
    thread.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]


def add_lock(spec: mujoco.MjSpec, name: str, nut_body: str, part_body: str) -> None:
    """An inactive weld nut <-> part; the env sets its relative pose and activates it at engagement."""
    eq = spec.add_equality()
    eq.name = name
    eq.type = mujoco.mjtEq.mjEQ_WELD
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1 = nut_body
    eq.name2 = part_body
    eq.active = False
    data = np.zeros(len(eq.data))  # MjSpec's default data would anchor the weld at (0, 1, 0)
    data[6] = 1.0  # identity relative quaternion until activation
    data[10] = 1.0  # torquescale
    eq.data = data
    eq.solref = [0.005, 1.0]
