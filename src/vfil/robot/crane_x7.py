"""CRANE-X7-like arm: the public parameter table and the MJCF written from it.

Kinematics, limits, masses and inertias follow RT Corporation's public CRANE-X7 description
(see ``shared/reference/crane_x7.md`` §2); the geometry is ours, built from primitive geoms.
Joint 3 is locked at 0 rad as in the paper; the gripper's second finger follows the first
through an equality constraint. Armature (reflected rotor inertia) is chosen so that the
total inertia of each controlled joint at the zero pose is near the nominal J_n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: The seven controlled joints, in the order every array in the project uses.
CONTROLLED_JOINTS: tuple[str, ...] = ("j1", "j2", "j4", "j5", "j6", "j7", "gripper")
N_CONTROLLED = len(CONTROLLED_JOINTS)

#: Height of each joint axis above the base (m) at the zero pose, from the description.
HOME_AXIS_HEIGHTS_M: dict[str, float] = {
    "j1": 0.041,
    "j2": 0.105,
    "j3": 0.170,
    "j4": 0.355,
    "j5": 0.476,
    "j6": 0.605,
    "j7": 0.624,
    "fingers": 0.648,
}

_HALF_PI_X = (math.pi / 2, 0.0, 0.0)


@dataclass(frozen=True)
class LinkSpec:
    """One link of the chain and the joint that carries it (URDF numbers, SI units)."""

    name: str
    joint: str
    parent: str
    origin_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    range_rad: tuple[float, float]
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx ixy ixz iyy iyz izz, kg·m²
    inertia_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


#: The arm from the base link to the fingers (reference §2 and §2.1; ROS 2 joint limits).
LINKS: tuple[LinkSpec, ...] = (
    LinkSpec(
        "shoulder",
        "j1",
        "base",
        (0, 0, 0.036),
        (0, 0, 1),
        (-2.74017, 2.74017),
        0.253,
        (2.43e-4, -1.05e-4, 4.70e-2),
        (1.79e-4, -7.32e-8, 8.89e-7, 1.76e-4, 6.23e-7, 8.96e-5),
    ),
    LinkSpec(
        "upper_arm_fixed",
        "j2",
        "shoulder",
        (0, 0, 0.064),
        (0, -1, 0),
        (-1.5708, 1.5708),
        0.136,
        (3.10e-5, 1.90e-5, 3.42e-2),
        (1.68e-4, 2.05e-8, -4.00e-7, 9.62e-5, 6.24e-8, 1.34e-4),
        _HALF_PI_X,
    ),
    LinkSpec(
        "upper_arm_revolute",
        "j3",
        "upper_arm_fixed",
        (0, 0, 0.065),
        (0, 0, 1),
        (-2.74017, 2.74017),
        0.321,
        (-1.37e-2, -8.10e-5, 9.52e-2),
        (1.82e-3, 7.54e-7, -3.73e-5, 1.88e-3, 4.15e-6, 1.59e-4),
    ),
    LinkSpec(
        "lower_arm_fixed",
        "j4",
        "upper_arm_revolute",
        (0, 0, 0.185),
        (0, -1, 0),
        (-2.77507, 1.7e-5),
        0.222,
        (-9.39e-3, 6.40e-5, 8.04e-2),
        (4.89e-4, -3.90e-6, 8.29e-8, 1.14e-4, 2.82e-6, 5.03e-4),
        _HALF_PI_X,
    ),
    LinkSpec(
        "lower_arm_revolute",
        "j5",
        "lower_arm_fixed",
        (0, 0, 0.121),
        (0, 0, 1),
        (-2.74017, 2.74017),
        0.207,
        (-8.40e-5, 4.62e-4, 6.37e-2),
        (2.90e-4, 1.00e-7, -4.77e-7, 2.57e-4, -1.69e-5, 8.75e-5),
    ),
    LinkSpec(
        "wrist",
        "j6",
        "lower_arm_revolute",
        (0, 0, 0.129),
        (0, -1, 0),
        (-1.5708, 1.5708),
        0.140,
        (6.10e-3, 8.26e-4, -3.55e-3),
        (4.01e-5, -2.91e-6, 6.39e-7, 6.13e-5, -4.90e-7, 7.35e-5),
        _HALF_PI_X,
    ),
    LinkSpec(
        "hand",
        "j7",
        "wrist",
        (0, 0, 0.019),
        (0, 0, 1),
        (-2.9147, 2.9147),
        0.121,
        (1.08e-4, -1.03e-3, 2.08e-2),
        (3.20e-5, -9.45e-8, 2.61e-7, 4.14e-5, 3.88e-7, 4.29e-5),
    ),
    LinkSpec(
        "finger_a",
        "gripper",
        "hand",
        (-0.012, 0, 0.024),
        (0, -1, 0),
        (-0.08727, 1.5708),
        0.0158,
        (-2.65e-3, 3.54e-3, 2.69e-2),
        (1.01e-5, -1.97e-7, -9.89e-8, 4.95e-6, 5.37e-7, 6.24e-6),
        _HALF_PI_X,
    ),
    LinkSpec(
        "finger_b",
        "finger_b",
        "hand",
        (0.012, 0, 0.024),
        (0, 1, 0),
        (-0.08727, 1.5708),
        0.0139,
        (3.01e-3, 2.85e-3, 3.09e-2),
        (7.48e-6, 3.61e-7, 6.34e-8, 4.09e-6, 2.28e-7, 4.37e-6),
        _HALF_PI_X,
    ),
)

#: Base link (shoulder fixed part) on a 5 mm mounting plate.
BASE_MASS_KG = 0.388
BASE_COM_M = (-6.73e-3, -1.00e-6, 1.79e-2)
BASE_INERTIA = (3.25e-4, 1.20e-9, -4.71e-5, 4.83e-4, 1.95e-8, 5.86e-4)
MOUNTING_PLATE_M = 0.005

#: Finger geometry (ours): length from pivot to tip, thickness, width (m).
FINGER_LENGTH_M = 0.045
FINGER_THICKNESS_M = 0.006
FINGER_WIDTH_M = 0.024
#: Palm pad between the fingers: its lower face (toward the fingertips) along hand z (m).
PALM_FACE_Z_M = 0.030
#: Tool point: centre of the palm face, in the hand frame (m).
TOOL_POINT_M = (0.0, 0.0, PALM_FACE_Z_M)


@dataclass(frozen=True)
class ServoSpec:
    """Torque limit of one servo model (N·m): 80 % of stall torque at 12 V, as RT's code clamps."""

    name: str
    torque_limit_nm: float


XM430 = ServoSpec("XM430-W350", 0.8 * 4.1)
XM540 = ServoSpec("XM540-W270", 0.8 * 10.6)


@dataclass(frozen=True)
class ArmParameters:
    """Per-controlled-joint physical parameters of the simulated arm (order: CONTROLLED_JOINTS).

    Nominal inertia J_n is the identified value of RT's bilateral code (reference §4.2); the
    simulator's armature is J_n minus the link inertia at the zero pose (never below
    ``min_armature``). Friction is Coulomb (N·m) plus viscous (N·m·s/rad).
    """

    nominal_inertia: tuple[float, ...] = (
        0.012258,
        0.11299,
        0.04,
        0.005676,
        0.0066,
        0.006281,
        0.006891,
    )
    min_armature: tuple[float, ...] = (0.004, 0.02, 0.008, 0.002, 0.002, 0.002, 0.002)
    coulomb_friction_nm: tuple[float, ...] = (0.06, 0.10, 0.06, 0.04, 0.04, 0.04, 0.03)
    viscous_friction: tuple[float, ...] = (0.0501, 0.03, 0.03, 0.040, 0.0391, 0.05, 0.021)
    servos: tuple[ServoSpec, ...] = (XM430, XM540, XM430, XM430, XM430, XM430, XM430)
    locked_joint3: bool = True

    def __post_init__(self) -> None:
        for name in (
            "nominal_inertia",
            "min_armature",
            "coulomb_friction_nm",
            "viscous_friction",
            "servos",
        ):
            value = getattr(self, name)
            if len(value) != N_CONTROLLED:
                raise ValueError(
                    f"ArmParameters.{name}: expected {N_CONTROLLED} values, got {len(value)}"
                )
        for name in ("nominal_inertia", "coulomb_friction_nm", "viscous_friction"):
            if any(not (v >= 0 and math.isfinite(v)) for v in getattr(self, name)):
                raise ValueError(f"ArmParameters.{name}: values must be finite and >= 0")

    @property
    def torque_limits_nm(self) -> np.ndarray:
        """Servo torque limits (N·m), one per controlled joint."""
        return np.array([s.torque_limit_nm for s in self.servos])

    @property
    def joint_ranges_rad(self) -> np.ndarray:
        """Lower/upper limits (rad) of the controlled joints, shape (7, 2)."""
        by_joint = {link.joint: link.range_rad for link in LINKS}
        return np.array([by_joint[j] for j in CONTROLLED_JOINTS])


def _rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles (rad)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _full_inertia(inertia: tuple[float, ...], rpy: tuple[float, float, float]) -> str:
    """MJCF ``fullinertia`` (link frame) of a URDF tensor given in a frame rotated by rpy."""
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    rot = _rpy_matrix(rpy)
    t = rot @ tensor @ rot.T
    return _fmt((t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2]))


def _fmt(values: tuple[float, ...] | list[float] | np.ndarray) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


@dataclass(frozen=True)
class ArmGeometry:
    """Collision settings of one arm's geoms (MuJoCo contype/conaffinity bits)."""

    contype: int = 1
    conaffinity: int = 0
    rgba: tuple[float, float, float, float] = (0.85, 0.85, 0.88, 1.0)
    finger_friction: tuple[float, float, float] = field(default=(1.2, 0.01, 0.001))


def _link_geoms(link: LinkSpec, prefix: str, geo: ArmGeometry) -> list[str]:
    """Primitive geoms of a link (massless: the inertial element carries the mass)."""
    col = f'contype="{geo.contype}" conaffinity="{geo.conaffinity}" rgba="{_fmt(geo.rgba)}"'
    segments = {
        "shoulder": [("cylinder", "0.030", "0 0 0.002 0 0 0.060")],
        "upper_arm_fixed": [("capsule", "0.026", "0 0 0 0 0 0.060")],
        "upper_arm_revolute": [("capsule", "0.024", "0 0 0.010 0 0 0.180")],
        "lower_arm_fixed": [("capsule", "0.022", "0 0 0 0 0 0.115")],
        "lower_arm_revolute": [("capsule", "0.021", "0 0 0.010 0 0 0.125")],
        "wrist": [("capsule", "0.020", "0 0 -0.010 0 0 0.015")],
    }
    geoms = []
    for i, (kind, size, fromto) in enumerate(segments.get(link.name, [])):
        geoms.append(
            f'<geom name="{prefix}{link.name}_g{i}" type="{kind}" size="{size}" '
            f'fromto="{fromto}" mass="0" {col}/>'
        )
    if link.name == "hand":
        geoms.append(
            f'<geom name="{prefix}hand_body" type="box" size="0.024 0.020 0.012" '
            f'pos="0 0 0.012" mass="0" {col}/>'
        )
        pad_half = (PALM_FACE_Z_M - 0.024) / 2
        geoms.append(
            f'<geom name="{prefix}palm" type="box" size="0.007 0.012 {pad_half:.6g}" '
            f'pos="0 0 {0.024 + pad_half:.6g}" mass="0" friction="{_fmt(geo.finger_friction)}" '
            f"{col}/>"
        )
        geoms.append(
            f'<site name="{prefix}tool" pos="{_fmt(TOOL_POINT_M)}" size="0.004" rgba="1 0 0 1"/>'
        )
        geoms.append(
            f'<site name="{prefix}fingers_axis" pos="0 0 0.024" size="0.003" rgba="0 0 1 1"/>'
        )
    if link.name in ("finger_a", "finger_b"):
        # The finger hangs from its pivot along +z of the hand (toward the work).
        geoms.append(
            f'<geom name="{prefix}{link.name}" type="box" '
            f'size="{_fmt((FINGER_THICKNESS_M / 2, FINGER_WIDTH_M / 2, FINGER_LENGTH_M / 2))}" '
            f'pos="0 0 {FINGER_LENGTH_M / 2:.6g}" mass="0" '
            f'friction="{_fmt(geo.finger_friction)}" {col}/>'
        )
        geoms.append(
            f'<site name="{prefix}{link.name}_tip" pos="0 0 {FINGER_LENGTH_M:.6g}" size="0.003"/>'
        )
    return geoms


def arm_mjcf_body(
    prefix: str,
    base_pos_m: tuple[float, float, float],
    params: ArmParameters,
    armature: np.ndarray | None = None,
    geometry: ArmGeometry | None = None,
) -> str:
    """MJCF ``<body>`` tree of one arm whose base sits at ``base_pos_m``; names get ``prefix``."""
    geo = geometry or ArmGeometry()
    arm = np.zeros(N_CONTROLLED) if armature is None else np.asarray(armature, dtype=float)
    index = {name: i for i, name in enumerate(CONTROLLED_JOINTS)}
    children: dict[str, list[LinkSpec]] = {}
    for link in LINKS:
        children.setdefault(link.parent, []).append(link)

    def body(link: LinkSpec, depth: int) -> str:
        pad = "  " * depth
        lines = [f'{pad}<body name="{prefix}{link.name}" pos="{_fmt(link.origin_m)}">']
        lines.append(
            f'{pad}  <inertial pos="{_fmt(link.com_m)}" mass="{link.mass_kg:.9g}" '
            f'fullinertia="{_full_inertia(link.inertia, link.inertia_rpy)}"/>'
        )
        if link.joint in index:
            i = index[link.joint]
            lines.append(
                f'{pad}  <joint name="{prefix}{link.joint}" type="hinge" axis="{_fmt(link.axis)}" '
                f'range="{_fmt(link.range_rad)}" limited="true" armature="{arm[i]:.9g}" '
                f'damping="{params.viscous_friction[i]:.9g}" '
                f'frictionloss="{params.coulomb_friction_nm[i]:.9g}" solreffriction="0.002 1"/>'
            )
        else:
            # j3 (locked by an equality constraint) and the passive finger b: light friction only.
            lines.append(
                f'{pad}  <joint name="{prefix}{link.joint}" type="hinge" axis="{_fmt(link.axis)}" '
                f'range="{_fmt(link.range_rad)}" limited="true" armature="0.0005" damping="0.01"/>'
            )
        lines += [f"{pad}  {g}" for g in _link_geoms(link, prefix, geo)]
        lines += [body(child, depth + 1) for child in children.get(link.name, [])]
        lines.append(f"{pad}</body>")
        return "\n".join(lines)

    col = f'contype="{geo.contype}" conaffinity="{geo.conaffinity}" rgba="{_fmt(geo.rgba)}"'
    base = [
        f'<body name="{prefix}base" pos="{_fmt(base_pos_m)}">',
        f'  <geom name="{prefix}plate" type="box" size="0.06 0.06 {MOUNTING_PLATE_M / 2}" '
        f'pos="0 0 {MOUNTING_PLATE_M / 2}" mass="0" {col}/>',
        f'  <body name="{prefix}shoulder_fixed" pos="0 0 {MOUNTING_PLATE_M}">',
        f'    <inertial pos="{_fmt(BASE_COM_M)}" mass="{BASE_MASS_KG}" '
        f'fullinertia="{_full_inertia(BASE_INERTIA, (0, 0, 0))}"/>',
        f'    <geom name="{prefix}base_g" type="cylinder" size="0.032 0.016" pos="0 0 0.018" '
        f'mass="0" {col}/>',
        body(children["base"][0], 2),
        "  </body>",
        "</body>",
    ]
    return "\n".join(base)


def arm_equalities(prefix: str, params: ArmParameters) -> str:
    """Equality constraints: finger b mirrors finger a; j3 held at 0 rad when locked."""
    eqs = [
        f'<joint name="{prefix}finger_mimic" joint1="{prefix}finger_b" joint2="{prefix}gripper" '
        f'polycoef="0 1 0 0 0" solref="0.004 1"/>'
    ]
    if params.locked_joint3:
        eqs.append(
            f'<joint name="{prefix}j3_lock" joint1="{prefix}j3" polycoef="0 0 0 0 0" '
            f'solref="0.004 1"/>'
        )
    return "\n".join(eqs)


def arm_actuators(prefix: str, params: ArmParameters) -> str:
    """Direct-torque motors on the controlled joints (the servo's current loop), N·m."""
    lines = []
    for joint, servo in zip(CONTROLLED_JOINTS, params.servos, strict=True):
        lim = servo.torque_limit_nm
        lines.append(
            f'<motor name="{prefix}{joint}_motor" joint="{prefix}{joint}" gear="1" '
            f'ctrllimited="true" ctrlrange="{-lim:.6g} {lim:.6g}"/>'
        )
    return "\n".join(lines)
