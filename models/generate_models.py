"""Generates closerange's SDFormat models (run: ``python models/generate_models.py``).

The generated ``.sdf`` / ``.yaml`` files are committed; this script is the one
place where the DH tables, primitive geometry, masses and limits live, so that
the DH -> SDFormat logic exists exactly once. Re-run it after any change.

Conventions (see ``models/README.md``):

* Arm body frames ARE the standard-DH frames: the pose of ``<arm>_link_i`` in
  ``<arm>_link_0`` is ``A_1(q_1) ... A_i(q_i)`` with
  ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` and ``theta_i = q_i + offset_i``.
  In SDFormat: child link pose relative to its parent = ``A_i(q_i = 0)``, the joint
  sits at the parent's origin (``<pose relative_to=PARENT>``) with axis ``z`` expressed
  in the parent, so rotating by q gives ``Rz(q) A_i(0) = A_i(q)``.
* Geometry of the arms is described in the arm base frame at q = 0 (the picture
  one has of the robot standing in its zero pose) and re-expressed in each link frame.
* Inertias are those of the link's primitives (solid, uniform density, the link's
  mass shared by volume), checked with ``SpatialInertia.IsPhysicallyValid()``.
* Every model has a Drake collision filter group that ignores the model's own
  self-collisions (contacts with everything else are kept).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import SpatialInertia, UnitInertia

MODELS_DIR = Path(__file__).resolve().parent
DEG = math.pi / 180.0

# Colours (RGBA).
LWR_ORANGE = (1.0, 0.50, 0.05, 1.0)
LWR_GREY = (0.62, 0.63, 0.65, 1.0)
ABB_ORANGE = (0.96, 0.42, 0.05, 1.0)
ABB_GREY = (0.35, 0.35, 0.37, 1.0)
YOUBOT_DARK = (0.20, 0.20, 0.22, 1.0)
YOUBOT_ORANGE = (0.95, 0.55, 0.10, 1.0)
BLACK = (0.06, 0.06, 0.06, 1.0)
PLATFORM_GREY = (0.72, 0.73, 0.75, 1.0)
SKIN = (0.87, 0.70, 0.57, 1.0)
SKIN_SUPPORT = (0.15, 0.35, 0.75, 1.0)
BROWN = (0.55, 0.36, 0.20, 1.0)
CARDBOARD = (0.72, 0.56, 0.36, 1.0)
CONCRETE = (0.60, 0.60, 0.60, 1.0)
FLOOR_GREY = (0.82, 0.82, 0.80, 1.0)
WALL_GREY = (0.88, 0.88, 0.86, 1.0)


# --------------------------------------------------------------------------- #
# Geometry primitives
# --------------------------------------------------------------------------- #
@dataclass
class Shape:
    kind: str  # "box" | "cylinder" | "capsule" | "sphere"
    size: tuple  # box: (x, y, z); cylinder/capsule: (radius, length); sphere: (radius,)

    def volume(self):
        if self.kind == "box":
            return float(np.prod(self.size))
        if self.kind == "cylinder":
            r, length = self.size
            return math.pi * r * r * length
        if self.kind == "capsule":
            r, length = self.size
            return math.pi * r * r * length + 4.0 / 3.0 * math.pi * r**3
        (r,) = self.size
        return 4.0 / 3.0 * math.pi * r**3

    def unit_inertia(self):
        """Unit inertia about the shape's centre, in the shape's frame (axis z)."""
        z = np.array([0.0, 0.0, 1.0])
        if self.kind == "box":
            return UnitInertia.SolidBox(*self.size)
        if self.kind == "cylinder":
            return UnitInertia.SolidCylinder(self.size[0], self.size[1], z)
        if self.kind == "capsule":
            return UnitInertia.SolidCapsule(self.size[0], self.size[1], z)
        return UnitInertia.SolidSphere(self.size[0])

    def xml(self):
        if self.kind == "box":
            return f"<box><size>{_nums(self.size)}</size></box>"
        if self.kind in ("cylinder", "capsule"):
            r, length = self.size
            return (f"<{self.kind}><radius>{_num(r)}</radius>"
                    f"<length>{_num(length)}</length></{self.kind}>")
        return f"<sphere><radius>{_num(self.size[0])}</radius></sphere>"


def box(x, y, z):
    return Shape("box", (x, y, z))


def cylinder(radius, length):
    return Shape("cylinder", (radius, length))


def capsule(radius, length):
    return Shape("capsule", (radius, length))


def sphere(radius):
    return Shape("sphere", (radius,))


@dataclass
class Geom:
    """A primitive on a body: visual and (unless visual_only) collision."""
    name: str
    shape: Shape
    X: RigidTransform  # pose in the frame the geometry was described in
    rgba: tuple
    visual_only: bool = False
    mass_bearing: bool = True  # counts for the link's inertia


def at(xyz, rpy=(0.0, 0.0, 0.0)):
    return RigidTransform(RollPitchYaw(*rpy), np.asarray(xyz, dtype=float))


def rotation_with_z(z_axis, x_hint=(1.0, 0.0, 0.0)):
    """A rotation whose +z is ``z_axis``; +x is ``x_hint`` made perpendicular."""
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.asarray(x_hint, dtype=float)
    x = x - z * (x @ z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        x = x - z * (x @ z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return RotationMatrix(np.column_stack([x, y, z]))


def segment(name, p0, p1, radius, rgba, kind="capsule", **kwargs):
    """A capsule or cylinder whose axis joins p0 and p1 (capsule: caps beyond)."""
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    length = float(np.linalg.norm(p1 - p0))
    shape = capsule(radius, length) if kind == "capsule" else cylinder(radius, length)
    X = RigidTransform(rotation_with_z(p1 - p0), 0.5 * (p0 + p1))
    return Geom(name, shape, X, rgba, **kwargs)


# --------------------------------------------------------------------------- #
# Number / pose formatting
# --------------------------------------------------------------------------- #
def _num(x):
    x = float(x)
    if abs(x) < 1e-13:
        return "0"
    return f"{x:.15g}"


def _nums(values):
    return " ".join(_num(v) for v in values)


def pose_text(X):
    rpy = RollPitchYaw(X.rotation()).vector()
    return _nums(list(X.translation()) + list(rpy))


def pose_xml(X, relative_to=None, indent=""):
    rel = f' relative_to="{relative_to}"' if relative_to else ""
    return f"{indent}<pose{rel}>{pose_text(X)}</pose>"


def material_xml(rgba):
    c = _nums(rgba)
    return f"<material><ambient>{c}</ambient><diffuse>{c}</diffuse></material>"


# --------------------------------------------------------------------------- #
# Model description
# --------------------------------------------------------------------------- #
@dataclass
class Link:
    name: str
    mass: float
    geoms: list  # Geom with X = X_LG (pose in this link's frame)
    X_RL: RigidTransform = field(default_factory=RigidTransform)
    relative_to: str | None = None  # None: model frame

    def spatial_inertia(self):
        """Spatial inertia about the link origin, expressed in the link frame."""
        bearing = [g for g in self.geoms if g.mass_bearing]
        if self.mass == 0.0:
            return SpatialInertia.Zero()
        if not bearing:
            raise ValueError(f"link {self.name} has mass but no mass-bearing geometry")
        total_volume = sum(g.shape.volume() for g in bearing)
        com = np.zeros(3)
        parts = []
        for g in bearing:
            m = self.mass * g.shape.volume() / total_volume
            R = g.X.rotation().matrix()
            I_G = g.shape.unit_inertia().CopyToFullMatrix3() * m
            p = g.X.translation()
            parts.append((m, p, R @ I_G @ R.T))
            com += m * p
        com /= self.mass
        I_com = np.zeros((3, 3))
        for m, p, I in parts:
            d = p - com
            I_com += I + m * (d @ d * np.eye(3) - np.outer(d, d))
        I_com = 0.5 * (I_com + I_com.T)
        G = I_com / self.mass
        M_Lcm = SpatialInertia(self.mass, np.zeros(3), UnitInertia(
            G[0, 0], G[1, 1], G[2, 2], G[0, 1], G[0, 2], G[1, 2]))
        M_Lo = M_Lcm.Shift(-com)
        if not (M_Lcm.IsPhysicallyValid() and M_Lo.IsPhysicallyValid()):
            raise ValueError(f"link {self.name}: invalid inertia")
        return M_Lo, com, I_com

    def xml(self):
        lines = [f'    <link name="{self.name}">']
        lines.append(pose_xml(self.X_RL, self.relative_to, "      "))
        if self.mass == 0.0:
            lines.append("      <inertial><mass>0</mass><inertia><ixx>0</ixx><ixy>0</ixy>"
                         "<ixz>0</ixz><iyy>0</iyy><iyz>0</iyz><izz>0</izz></inertia></inertial>")
        else:
            _, com, I = self.spatial_inertia()
            lines.append("      <inertial>")
            lines.append(f"        <pose>{_nums(com)} 0 0 0</pose>")
            lines.append(f"        <mass>{_num(self.mass)}</mass>")
            lines.append(
                f"        <inertia><ixx>{_num(I[0, 0])}</ixx><ixy>{_num(I[0, 1])}</ixy>"
                f"<ixz>{_num(I[0, 2])}</ixz><iyy>{_num(I[1, 1])}</iyy>"
                f"<iyz>{_num(I[1, 2])}</iyz><izz>{_num(I[2, 2])}</izz></inertia>")
            lines.append("      </inertial>")
        for g in self.geoms:
            geometry = f"<geometry>{g.shape.xml()}</geometry>"
            lines.append(f'      <visual name="{g.name}">')
            lines.append(pose_xml(g.X, None, "        "))
            lines.append(f"        {geometry}")
            lines.append(f"        {material_xml(g.rgba)}")
            lines.append("      </visual>")
            if not g.visual_only:
                lines.append(f'      <collision name="{g.name}">')
                lines.append(pose_xml(g.X, None, "        "))
                lines.append(f"        {geometry}")
                lines.append("      </collision>")
        lines.append("    </link>")
        return "\n".join(lines)


@dataclass
class Joint:
    name: str
    type: str  # revolute | prismatic | fixed
    parent: str
    child: str
    axis: tuple = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0
    damping: float = 0.0
    at_parent: bool = True  # joint frame = parent frame, axis expressed in parent

    def xml(self):
        lines = [f'    <joint name="{self.name}" type="{self.type}">',
                 f"      <parent>{self.parent}</parent>",
                 f"      <child>{self.child}</child>"]
        if self.type != "fixed":
            if self.at_parent:
                lines.append(f'      <pose relative_to="{self.parent}">0 0 0 0 0 0</pose>')
                expressed = f' expressed_in="{self.parent}"'
            else:
                expressed = ""  # joint frame = child frame
            lines += [
                "      <axis>",
                f"        <xyz{expressed}>{_nums(self.axis)}</xyz>",
                f"        <limit><lower>{_num(self.lower)}</lower><upper>{_num(self.upper)}</upper>"
                f"<effort>{_num(self.effort)}</effort><velocity>{_num(self.velocity)}</velocity></limit>",
                f"        <dynamics><damping>{_num(self.damping)}</damping></dynamics>",
                "      </axis>"]
        lines.append("    </joint>")
        return "\n".join(lines)


@dataclass
class Frame:
    name: str
    attached_to: str
    X: RigidTransform

    def xml(self):
        return (f'    <frame name="{self.name}" attached_to="{self.attached_to}">\n'
                f"{pose_xml(self.X, self.attached_to, '      ')}\n    </frame>")


@dataclass
class Model:
    name: str
    description: str
    links: list = field(default_factory=list)
    joints: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    filter_self_collisions: bool = True

    def link(self, *args, **kwargs):
        link = Link(*args, **kwargs)
        self.links.append(link)
        return link

    def joint(self, *args, **kwargs):
        joint = Joint(*args, **kwargs)
        self.joints.append(joint)
        return joint

    def frame(self, *args, **kwargs):
        frame = Frame(*args, **kwargs)
        self.frames.append(frame)
        return frame

    def xml(self):
        out = ['<?xml version="1.0"?>',
               "<!-- GENERATED by models/generate_models.py: edit the generator, not this file. -->",
               f"<!-- {self.description} -->",
               '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">',
               f'  <model name="{self.name}">']
        out += [link.xml() for link in self.links]
        out += [joint.xml() for joint in self.joints]
        out += [frame.xml() for frame in self.frames]
        members = [link.name for link in self.links if any(not g.visual_only for g in link.geoms)]
        if self.filter_self_collisions and len(members) > 1:
            group = f"{self.name}_self"
            out.append(f'    <drake:collision_filter_group name="{group}">')
            out += [f"      <drake:member>{m}</drake:member>" for m in members]
            out.append(f"      <drake:ignored_collision_filter_group>{group}"
                       "</drake:ignored_collision_filter_group>")
            out.append("    </drake:collision_filter_group>")
        out += ["  </model>", "</sdf>", ""]
        return "\n".join(out)


# --------------------------------------------------------------------------- #
# DH arms
# --------------------------------------------------------------------------- #
def dh_transform(theta, d, a, alpha):
    """A = Rz(theta) Tz(d) Tx(a) Rx(alpha) (standard DH)."""
    Rz = RotationMatrix.MakeZRotation(theta)
    return RigidTransform(Rz.multiply(RotationMatrix.MakeXRotation(alpha)),
                          Rz.multiply(np.array([a, 0.0, d])))


@dataclass
class DHJoint:
    d: float
    a: float
    alpha: float
    offset: float
    lower: float
    upper: float
    velocity: float
    effort: float
    damping: float
    mass: float  # of the link this joint moves


def add_dh_arm(model, link_prefix, joint_prefix, table, base_mass, geoms_by_link):
    """Adds links <link_prefix>0..n and revolute joints <joint_prefix>1..n.

    ``geoms_by_link[i]`` lists Geoms posed in the arm base frame (link 0) at q = 0.
    Link 0 is added at the model frame; the caller re-poses / welds it.
    Returns the Link objects and the q = 0 poses X_0i.
    """
    X_0i = [RigidTransform()]
    for j in table:
        X_0i.append(X_0i[-1].multiply(dh_transform(j.offset, j.d, j.a, j.alpha)))
    links = []
    for i in range(len(table) + 1):
        geoms = [Geom(g.name, g.shape, X_0i[i].inverse().multiply(g.X), g.rgba,
                      g.visual_only, g.mass_bearing) for g in geoms_by_link[i]]
        if i == 0:
            links.append(model.link(f"{link_prefix}0", base_mass, geoms))
        else:
            j = table[i - 1]
            links.append(model.link(
                f"{link_prefix}{i}", j.mass, geoms,
                X_RL=dh_transform(j.offset, j.d, j.a, j.alpha),
                relative_to=f"{link_prefix}{i - 1}"))
            model.joint(f"{joint_prefix}{i}", "revolute", f"{link_prefix}{i - 1}",
                        f"{link_prefix}{i}", (0.0, 0.0, 1.0), j.lower, j.upper,
                        j.velocity, j.effort, j.damping)
    return links, X_0i


# ---- KUKA LWR IV ----------------------------------------------------------- #
LWR_D = [0.3105, 0.0, 0.40, 0.0, 0.39, 0.0, 0.078]
LWR_ALPHA_DEG = [90, -90, -90, 90, 90, -90, 0]
LWR_LIMIT_DEG = [170, 120, 170, 120, 170, 120, 170]
LWR_SPEED_DEG_S = [110, 110, 128, 128, 204, 184, 184]
LWR_EFFORT_NM = [176, 176, 100, 100, 100, 30, 30]
LWR_MASS_KG = [2.7, 2.7, 2.5, 2.5, 1.7, 1.6, 0.3]
LWR_BASE_MASS_KG = 2.0


def lwr_table():
    return [DHJoint(d=LWR_D[k], a=0.0, alpha=LWR_ALPHA_DEG[k] * DEG, offset=0.0,
                    lower=-LWR_LIMIT_DEG[k] * DEG, upper=LWR_LIMIT_DEG[k] * DEG,
                    velocity=LWR_SPEED_DEG_S[k] * DEG, effort=LWR_EFFORT_NM[k],
                    damping=0.1, mass=LWR_MASS_KG[k]) for k in range(7)]


def lwr_geoms():
    """LWR geometry at q = 0 (arm straight up) in lwr_link_0 coordinates."""
    z_base, z2, z3, z4, z5, z6, z7 = 0.11, 0.3105, 0.5105, 0.7105, 0.9055, 1.1005, 1.1785
    z_flange = z7 - 0.0135
    up = lambda z: (0.0, 0.0, z)  # noqa: E731
    return {
        0: [segment("base", up(0.0), up(z_base), 0.075, LWR_GREY, kind="cylinder")],
        1: [segment("segment", up(z_base), up(z2), 0.065, LWR_ORANGE)],
        2: [segment("segment", up(z2), up(z3), 0.065, LWR_ORANGE)],
        3: [segment("segment", up(z3), up(z4), 0.065, LWR_ORANGE)],
        4: [segment("segment", up(z4), up(z5), 0.062, LWR_ORANGE)],
        5: [segment("segment", up(z5), up(z6 - 0.02), 0.058, LWR_ORANGE)],
        6: [Geom("wrist", sphere(0.058), at(up(z6)), LWR_ORANGE),
            segment("neck", up(z6), up(z_flange), 0.045, LWR_GREY, kind="cylinder")],
        7: [segment("flange", up(z_flange), up(z7), 0.04, LWR_GREY, kind="cylinder")],
    }


def build_kuka_lwr4():
    model = Model("kuka_lwr4", "KUKA LWR IV: 7 revolute joints, standard-DH body frames "
                  "lwr_link_0..7 (lwr_link_0 = base, not welded here).")
    add_dh_arm(model, "lwr_link_", "lwr_joint_", lwr_table(), LWR_BASE_MASS_KG, lwr_geoms())
    return model


# ---- OmniRob + LWR --------------------------------------------------------- #
OMNIROB_SIZE = (1.2, 0.6, 0.6)
OMNIROB_CLEARANCE = 0.02  # box bottom above the floor (m): no contact with a floor prop
OMNIROB_MASS_KG = 250.0
OMNIROB_LWR_MOUNT = (0.35, 0.0, 0.6)  # lwr_link_0 origin in omnirob_base (m)
OMNIROB_MAST_XY = (-0.56, 0.26)  # rear corners, +-y
OMNIROB_MAST_TOP = 1.38
OMNIROB_CAMERA_POS = (-0.52, 0.26, 1.40)  # +-y
OMNIROB_CAMERA_TARGET = (0.90, 0.35, 0.60)  # +-y: camera looks at this point


def look_at(position, target):
    """Drake camera pose: +z towards target, +x right, +y down (world z up)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), np.asarray(position, float))


def add_planar_base(model, prefix, joint_names, origin, base, X_base, base_mass, base_geoms,
                    speed, yaw_speed, effort, yaw_effort):
    """origin -> prismatic x -> prismatic y -> revolute yaw -> base (massless chain links)."""
    jx, jy, jyaw = joint_names
    model.link(origin, 0.0, [])
    model.link(f"{prefix}x_link", 0.0, [], relative_to=origin)
    model.link(f"{prefix}y_link", 0.0, [], relative_to=f"{prefix}x_link")
    model.link(base, base_mass, base_geoms, X_RL=X_base, relative_to=f"{prefix}y_link")
    model.joint(jx, "prismatic", origin, f"{prefix}x_link", (1.0, 0.0, 0.0),
                -20.0, 20.0, speed, effort, 1.0)
    model.joint(jy, "prismatic", f"{prefix}x_link", f"{prefix}y_link", (0.0, 1.0, 0.0),
                -20.0, 20.0, speed, effort, 1.0)
    model.joint(jyaw, "revolute", f"{prefix}y_link", base, (0.0, 0.0, 1.0),
                -1e3, 1e3, yaw_speed, yaw_effort, 1.0)


def build_omnirob_lwr():
    model = Model("omnirob_lwr", "KUKA OmniRob (x, y, yaw) with a KUKA LWR IV on top: "
                  "one model instance, 10 DoF.")
    L, W, H = OMNIROB_SIZE
    body_h = H - OMNIROB_CLEARANCE
    geoms = [Geom("body", box(L, W, body_h), at((0, 0, OMNIROB_CLEARANCE + body_h / 2)),
                  PLATFORM_GREY)]
    mast_h = OMNIROB_MAST_TOP - H
    for side, sign in (("left", 1.0), ("right", -1.0)):
        mx, my = OMNIROB_MAST_XY[0], sign * OMNIROB_MAST_XY[1]
        geoms.append(Geom(f"mast_{side}", cylinder(0.025, mast_h),
                          at((mx, my, H + mast_h / 2)), BLACK))
        X_BC = look_at(camera_position(sign), camera_target(sign))
        # Camera housing (Kinect-like), entirely behind the optical centre.
        geoms.append(Geom(f"camera_{side}_housing", box(0.28, 0.05, 0.06),
                          X_BC.multiply(at((0, 0, -0.04))), BLACK, mass_bearing=False))
    add_planar_base(model, "omnirob_", ("omnirob_x", "omnirob_y", "omnirob_yaw"),
                    "omnirob_origin", "omnirob_base", RigidTransform(), OMNIROB_MASS_KG,
                    geoms, speed=0.8, yaw_speed=1.0, effort=2000.0, yaw_effort=1000.0)
    links, _ = add_dh_arm(model, "lwr_link_", "lwr_joint_", lwr_table(), LWR_BASE_MASS_KG,
                          lwr_geoms())
    links[0].X_RL = at(OMNIROB_LWR_MOUNT)
    links[0].relative_to = "omnirob_base"
    model.joint("lwr_mount", "fixed", "omnirob_base", "lwr_link_0")
    for side, sign in (("left", 1.0), ("right", -1.0)):
        model.frame(f"camera_{side}_mount", "omnirob_base",
                    look_at(camera_position(sign), camera_target(sign)))
    # Laser scanners: diagonal corners, 2 cm outside the corner edge, 0.15 m high.
    d = 0.02 / math.sqrt(2.0)
    model.frame("laser_front_mount", "omnirob_base",
                at((L / 2 + d, -W / 2 - d, 0.15), (0, 0, -math.pi / 4)))
    model.frame("laser_rear_mount", "omnirob_base",
                at((-L / 2 - d, W / 2 + d, 0.15), (0, 0, 3 * math.pi / 4)))
    return model


def camera_position(sign):
    x, y, z = OMNIROB_CAMERA_POS
    return (x, sign * y, z)


def camera_target(sign):
    x, y, z = OMNIROB_CAMERA_TARGET
    return (x, sign * y, z)


OMNIROB_DIRECTIVES = """\
# GENERATED by models/generate_models.py.
# The OmniRob + LWR, its root body welded to the world (the platform moves with
# its own omnirob_x / omnirob_y / omnirob_yaw joints).
directives:
- add_model:
    name: omnirob_lwr
    file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf
- add_weld:
    parent: world
    child: omnirob_lwr::omnirob_origin
"""


def generated_files():
    """{relative path: text} of every generated file."""
    return {
        "kuka_lwr4/kuka_lwr4.sdf": build_kuka_lwr4().xml(),
        "omnirob_lwr/omnirob_lwr.sdf": build_omnirob_lwr().xml(),
        "omnirob_lwr/omnirob_lwr.dmd.yaml": OMNIROB_DIRECTIVES,
    }


def main(argv=None):
    """Writes the files; with ``--check`` only reports files that are out of date."""
    import sys

    argv = sys.argv[1:] if argv is None else argv
    check = "--check" in argv
    stale = []
    for relative_path, text in generated_files().items():
        path = MODELS_DIR / relative_path
        if check:
            if not path.exists() or path.read_text() != text:
                stale.append(relative_path)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote models/{relative_path}")
    if stale:
        print("out of date (run python models/generate_models.py): " + ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
