"""A scripted operator for the bilateral demo: smooth torque bumps, then a press onto the board.

The script acts on the leader only. Each bump is a full sine period of torque, so it speeds a
joint up and brings it back to rest (the pair behaves like a free inertia under the force
channel); a light viscous "hand" damps drift; the press is a downward force at the leader's
tool point ramped up smoothly, which the follower turns into contact with the board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vfil.rig import Rig, RigConfig
from vfil.robot.crane_x7 import N_CONTROLLED
from vfil.robot.scene import SceneConfig
from vfil.robot.sim import SimConfig

#: A start pose with the hand pointing down, about 11 cm above a 10 cm board (rad).
READY_POSE_RAD: tuple[float, ...] = (0.0, -0.3, -1.6, 0.0, -1.2, 0.0, 0.3)


@dataclass(frozen=True)
class TorqueBump:
    """One full sine period of torque on one joint: peak (N·m), start (s), duration (s)."""

    joint: int
    peak_nm: float
    start_s: float
    duration_s: float

    def at(self, t_s: float) -> float:
        """Torque of this bump at time t (N·m)."""
        u = (t_s - self.start_s) / self.duration_s
        if 0.0 <= u <= 1.0:
            return self.peak_nm * math.sin(2 * math.pi * u)
        return 0.0


@dataclass(frozen=True)
class DemoScript:
    """Timing and sizes of the demo (s, N·m, N, N·m·s/rad)."""

    duration_s: float = 8.0
    bumps: tuple[TorqueBump, ...] = (
        TorqueBump(joint=0, peak_nm=0.25, start_s=0.5, duration_s=1.2),
        TorqueBump(joint=2, peak_nm=-0.10, start_s=1.0, duration_s=1.0),
        TorqueBump(joint=0, peak_nm=-0.25, start_s=2.0, duration_s=1.2),
    )
    press_start_s: float = 3.8
    press_ramp_s: float = 1.5
    press_force_n: float = 6.0
    hand_damping: tuple[float, ...] = (0.25, 1.5, 0.8, 0.03, 0.05, 0.03, 0.02)
    hand_stiffness: tuple[float, ...] = (0.0, 0.0, 0.0, 0.3, 0.4, 0.3, 0.2)

    def joint_torques(
        self, t_s: float, theta_rad: np.ndarray, omega_rad_s: np.ndarray
    ) -> np.ndarray:
        """Torque the operator's hand puts on the leader's joints at time t (N·m)."""
        tau = -np.asarray(self.hand_damping) * omega_rad_s
        tau += np.asarray(self.hand_stiffness) * (np.asarray(READY_POSE_RAD) - theta_rad)
        for bump in self.bumps:
            tau[bump.joint] += bump.at(t_s)
        return tau

    def press_force(self, t_s: float) -> float:
        """Downward force at the leader's tool point at time t (N), a smooth ramp."""
        u = min(max((t_s - self.press_start_s) / self.press_ramp_s, 0.0), 1.0)
        return self.press_force_n * 0.5 * (1 - math.cos(math.pi * u))


@dataclass
class DemoLog:
    """What the demo recorded, one row per control period."""

    names: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.names[key]


def demo_rig_config(seed: int = 0, board_height_m: float = 0.10) -> RigConfig:
    """A rig at the ready pose above the board, the eraser set aside where the hand lands."""
    return RigConfig(
        sim=SimConfig(
            initial_angles_rad=READY_POSE_RAD,
            scene=SceneConfig(board_height_m=board_height_m, eraser_start_xy_m=(0.40, -0.15)),
            seed=seed,
        )
    )


def run_bilateral_demo(
    script: DemoScript | None = None, config: RigConfig | None = None
) -> DemoLog:
    """Runs the scripted operator through 4-channel bilateral control and logs everything."""
    script = script or DemoScript()
    rig = Rig(config or demo_rig_config())
    sim, gt = rig.sim, rig.sim.ground_truth
    n = round(script.duration_s / sim.control_period_s)
    rows: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "theta_leader",
            "theta_follower",
            "tau_leader",
            "tau_follower",
            "true_reaction_leader",
            "true_reaction_follower",
            "tool_leader",
            "tool_follower",
        )
    }
    scalars: dict[str, list[float]] = {
        "t": [],
        "press_force": [],
        "board_force": [],
        "tip_leader": [],
        "tip_follower": [],
    }
    for k in range(n):
        t = k * sim.control_period_s
        sim.apply_joint_torques(
            sim.leader,
            script.joint_torques(t, gt.joint_angles(sim.leader), gt.joint_velocities(sim.leader)),
        )
        press = script.press_force(t)
        sim.apply_tool_force(sim.leader, np.array([0.0, 0.0, -press]))
        rig.bilateral_step()
        joints = rig.bilateral.joints
        rows["theta_leader"].append(joints.theta[0].copy())
        rows["theta_follower"].append(joints.theta[1].copy())
        rows["tau_leader"].append(joints.tau_res[0].copy())
        rows["tau_follower"].append(joints.tau_res[1].copy())
        rows["true_reaction_leader"].append(-gt.external_torques(sim.leader))
        rows["true_reaction_follower"].append(-gt.external_torques(sim.follower))
        rows["tool_leader"].append(gt.tool_position(sim.leader))
        rows["tool_follower"].append(gt.tool_position(sim.follower))
        scalars["t"].append(t + sim.control_period_s)
        scalars["press_force"].append(press)
        scalars["tip_leader"].append(gt.fingertip_height(sim.leader))
        scalars["tip_follower"].append(gt.fingertip_height(sim.follower))
        scalars["board_force"].append(float(np.linalg.norm(gt.board_force_by(sim.follower))))
    log = DemoLog({k: np.array(v) for k, v in rows.items()})
    log.names.update({k: np.array(v) for k, v in scalars.items()})
    log.names["board_height"] = np.array(rig.config.sim.scene.board_height_m)
    assert log["theta_leader"].shape[1] == N_CONTROLLED
    return log
