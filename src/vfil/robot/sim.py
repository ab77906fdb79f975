"""MuJoCo backend of the robot interface: a leader and a follower CRANE-X7 in one world.

For autonomous operation the world can hold the follower alone (``include_leader=False``).

What a controller sees is what a real arm gives: encoder angles quantized at 4096 counts/rev,
and torque commands that pass through the servo (current quantization, saturation at the servo
limit, noise on the current→torque path). Ground truth (true angles and velocities, applied and
external torques, contacts, hand position) is kept on :class:`SimulatorTruth`, for tests and plots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from vfil import jit
from vfil.robot import kernels
from vfil.robot.crane_x7 import CONTROLLED_JOINTS, N_CONTROLLED, ArmParameters
from vfil.robot.interface import Arm, ArmPair, UnsafeCommandError
from vfil.robot.scene import (
    FOLLOWER_PREFIX,
    LEADER_PREFIX,
    PhysicsConfig,
    SceneConfig,
    armature_for,
    world_mjcf,
)
from vfil.timebase import CONTROL_PERIOD_S

#: Current-command resolution of the servos (N·m per LSB): 2.69 mA × K_t × 1.3 (RT's factor).
XM430_TORQUE_LSB_NM = 2.69e-3 * 1.783 * 1.3
XM540_TORQUE_LSB_NM = 2.69e-3 * 2.409 * 1.3


@dataclass(frozen=True)
class SensorConfig:
    """Encoder and current-path imperfections (all seeded)."""

    encoder_counts_per_rev: int = 4096
    torque_noise_std_nm: float = 0.005
    torque_lsb_nm: tuple[float, ...] = (
        XM430_TORQUE_LSB_NM,
        XM540_TORQUE_LSB_NM,
        XM430_TORQUE_LSB_NM,
        XM430_TORQUE_LSB_NM,
        XM430_TORQUE_LSB_NM,
        XM430_TORQUE_LSB_NM,
        XM430_TORQUE_LSB_NM,
    )

    def __post_init__(self) -> None:
        if self.encoder_counts_per_rev < 0:
            raise ValueError(
                "SensorConfig.encoder_counts_per_rev must be >= 0 (0 = no quantization)"
            )
        if not (self.torque_noise_std_nm >= 0 and math.isfinite(self.torque_noise_std_nm)):
            raise ValueError("SensorConfig.torque_noise_std_nm must be finite and >= 0")
        lsb = self.torque_lsb_nm
        if len(lsb) != N_CONTROLLED or not (all(v > 0 for v in lsb) or all(v == 0 for v in lsb)):
            raise ValueError(
                f"SensorConfig.torque_lsb_nm: {N_CONTROLLED} values, all > 0 (quantize) or all 0 "
                f"(no quantization), expected; got {lsb}"
            )


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated arm pair; the seed drives every random draw."""

    control_period_s: float = CONTROL_PERIOD_S
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    arm: ArmParameters = field(default_factory=ArmParameters)
    scene: SceneConfig = field(default_factory=SceneConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    initial_angles_rad: tuple[float, ...] = (0.0,) * N_CONTROLLED
    seed: int = 0

    def __post_init__(self) -> None:
        ratio = self.control_period_s / self.physics.timestep_s
        if not (self.physics.timestep_s > 0 and self.control_period_s > 0):
            raise ValueError("control period and physics timestep must be > 0 s")
        if self.physics.timestep_s > 0.001 + 1e-12:
            raise ValueError(
                f"physics timestep {self.physics.timestep_s} s exceeds 1 ms; the brief asks <= 1 ms"
            )
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control period {self.control_period_s} s must be a whole multiple of the "
                f"physics timestep {self.physics.timestep_s} s"
            )
        if len(self.initial_angles_rad) != N_CONTROLLED:
            raise ValueError(f"initial_angles_rad: expected {N_CONTROLLED} values")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period_s / self.physics.timestep_s)


#: Gains of the servo's own position hold (fallback after a refused command), per unit J_n.
_HOLD_KP = 400.0  # 1/s²
_HOLD_KD = 40.0  # 1/s


class SimArm(Arm):
    """One simulated arm; reads and commands go through the parent :class:`BilateralSim`."""

    joint_names = CONTROLLED_JOINTS

    def __init__(self, sim: BilateralSim, index: int, name: str) -> None:
        self._sim = sim
        self._index = index
        self.name = name
        self._encoder_row = sim._encoders[index]  # a view, updated in place every step

    def connect(self) -> None:
        """Nothing to open: the simulated servos are always there; leaves a hold, if any."""
        self.release_hold()

    def close(self) -> None:
        """Stops commanding torque: the servo's own position hold at the present angles."""
        self.hold()

    @property
    def parameters(self) -> ArmParameters:
        """The simulated arm's parameters (those its MJCF was built from)."""
        return self._sim.config.arm

    def read_joint_angles(self) -> np.ndarray:
        """Returns the encoder reading of every controlled joint (rad)."""
        return self._sim._encoder(self._index)

    def read_joint_angles_into(self, out: np.ndarray) -> np.ndarray:
        """Writes the encoder reading (rad) into ``out`` (7,) and returns it (no allocation)."""
        np.copyto(out, self._encoder_row)
        return out

    def command_joint_torques(self, torque_nm: np.ndarray) -> None:
        """Stores the torque command (N·m) for the next physics interval."""
        self._sim._set_command(self._index, torque_nm)

    def hold(self) -> None:
        """Holds the present angles with the servo's own position loop (safe stop)."""
        self._sim._start_hold(self._index)

    def release_hold(self) -> None:
        """Returns from the servo's position hold to torque control."""
        self._sim._release_hold(self._index)

    @property
    def holding(self) -> bool:
        """Whether the arm is in its safe position hold."""
        return bool(self._sim._holding[self._index])

    @property
    def torque_limits_nm(self) -> np.ndarray:
        """Servo torque limits (N·m)."""
        return self._sim.torque_limits_nm.copy()

    @property
    def joint_ranges_rad(self) -> np.ndarray:
        """Joint limits (rad), shape (7, 2)."""
        return self._sim.config.arm.joint_ranges_rad


class BilateralSim(ArmPair):
    """Leader (free space) and follower (wiping scene) CRANE-X7 arms in one MuJoCo world: the
    simulated implementation of :class:`~vfil.robot.interface.ArmPair`."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        cfg = self.config
        self.control_period_s = cfg.control_period_s
        self.armature = armature_for(cfg.arm)
        self.mjcf = world_mjcf(cfg.arm, cfg.scene, cfg.physics, self.armature)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        # MuJoCo would silently reset an unstable simulation to its initial state (a run that
        # "goes on" from the start pose); without the reset the non-finite state reaches
        # step()'s divergence check, which stops the run.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        m = self.model
        prefixes = (
            (LEADER_PREFIX, FOLLOWER_PREFIX) if cfg.scene.include_leader else (FOLLOWER_PREFIX,)
        )
        self._n_arms = n_arms = len(prefixes)
        self._qadr = np.array(
            [[m.jnt_qposadr[m.joint(p + j).id] for j in CONTROLLED_JOINTS] for p in prefixes]
        )
        self._dofadr = np.array(
            [[m.jnt_dofadr[m.joint(p + j).id] for j in CONTROLLED_JOINTS] for p in prefixes]
        )
        self._finger_b_q = np.array([m.jnt_qposadr[m.joint(p + "finger_b").id] for p in prefixes])
        self._finger_b_dof = np.array([m.jnt_dofadr[m.joint(p + "finger_b").id] for p in prefixes])
        self._actuators = np.array(
            [[m.actuator(p + j + "_motor").id for j in CONTROLLED_JOINTS] for p in prefixes]
        )
        self._hand_body = np.array([m.body(p + "hand").id for p in prefixes])
        self._tool_site = np.array([m.site(p + "tool").id for p in prefixes])
        self._tip_sites = np.array(
            [[m.site(p + "finger_a_tip").id, m.site(p + "finger_b_tip").id] for p in prefixes]
        )
        self._arm_bodies = [
            {b for b in range(m.nbody) if m.body(b).name.startswith(p)} for p in prefixes
        ]
        if cfg.scene.include_board:
            self._board_geom = m.geom("board").id
            self._eraser_geom = m.geom("eraser").id
            self._eraser_handle_geom = m.geom("eraser_handle").id
            self._contact_sensor = int(m.sensor_adr[m.sensor("eraser_board").id])
            scene = cfg.scene
            self._handle_top_local = np.array(
                [0.0, 0.0, scene.eraser_base_size_m[2] / 2 + scene.eraser_handle_size_m[2]]
            )
            self._eraser_body = m.body("eraser").id
            self._felt_corners_local = scene.felt_corners_local_m.T.copy()  # (3, 4)
            self._board_top_m = scene.board_height_m
        else:
            self._board_geom = self._eraser_geom = self._eraser_body = -1
            self._eraser_handle_geom = -1
        self.torque_limits_nm = cfg.arm.torque_limits_nm
        lsb = np.asarray(cfg.sensors.torque_lsb_nm, dtype=float)
        self._quantize_torque = bool(lsb.all())
        # The servos' constants in one (4, n_arms, 7) block, the servo kernel's one argument;
        # the NumPy path's names below are views of its rows.
        block = self._servo_constants = np.zeros((4, n_arms, N_CONTROLLED))
        block[kernels.INV_LSB] = 1.0 / lsb if self._quantize_torque else lsb
        block[kernels.LSB] = lsb
        block[kernels.LIMIT] = self.torque_limits_nm
        block[kernels.NEG_LIMIT] = -block[kernels.LIMIT]
        self._inv_lsb, self._lsb = block[kernels.INV_LSB, 0], block[kernels.LSB, 0]
        self._limits2, self._neg_limits2 = block[kernels.LIMIT], block[kernels.NEG_LIMIT]
        counts = cfg.sensors.encoder_counts_per_rev
        self._counts_per_rad = counts / (2 * math.pi) if counts else 0.0
        # Actuators are declared leader first, then follower, in joint order: one slice writes all.
        if not np.array_equal(self._actuators.ravel(), np.arange(n_arms * N_CONTROLLED)):
            raise RuntimeError("unexpected actuator order in the generated model")
        self._hold_kp = _HOLD_KP * np.asarray(cfg.arm.nominal_inertia)
        self._hold_kd = _HOLD_KD * np.asarray(cfg.arm.nominal_inertia)
        # The 500 Hz path's buffers and MjData views, made once and updated in place.
        shape = (n_arms, N_CONTROLLED)
        self._substeps = cfg.substeps
        self._noise_std = cfg.sensors.torque_noise_std_nm
        self._qpos = self.data.qpos
        self._ctrl = self.data.ctrl[: n_arms * N_CONTROLLED].reshape(shape)
        self._command = np.zeros(shape)
        self._add_noise = bool(self._noise_std)
        self.applied_torque_nm = np.zeros(shape)
        self._holding = np.zeros(n_arms, dtype=bool)
        self._any_holding = False
        self._hold_angles = np.zeros(shape)
        self._encoders = np.zeros(shape)
        self._encoders_view = self._encoders.view()
        self._encoders_view.flags.writeable = False
        self.leader: SimArm | None = SimArm(self, 0, "leader") if n_arms == 2 else None
        self.follower = SimArm(self, n_arms - 1, "follower")
        self.ground_truth = SimulatorTruth(self)
        self.reset(cfg.seed)

    # --- lifecycle -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, initial_angles_rad: np.ndarray | None = None) -> None:
        """Puts both arms at the initial angles, the eraser at its start, time at 0."""
        mujoco.mj_resetData(self.model, self.data)
        self._rng = np.random.default_rng(self.config.seed if seed is None else seed)
        q0 = np.asarray(
            self.config.initial_angles_rad if initial_angles_rad is None else initial_angles_rad,
            dtype=float,
        )
        n = self._n_arms
        for arm in range(n):
            self.data.qpos[self._qadr[arm]] = q0
            self.data.qpos[self._finger_b_q[arm]] = q0[-1]
        for buffer in (self._command, self.applied_torque_nm, self._holding, self._hold_angles):
            buffer.fill(0)
        self._any_holding = False
        self._steps = 0
        self._noise = np.zeros((0, n, N_CONTROLLED))
        self._noise_index = 0
        mujoco.mj_forward(self.model, self.data)
        self._read_encoders()

    @property
    def time_s(self) -> float:
        """Simulated time since reset (s), counted in whole control periods."""
        return self._steps * self.control_period_s

    @property
    def step_count(self) -> int:
        """Control periods since reset."""
        return self._steps

    @property
    def encoder_angles_rad(self) -> np.ndarray:
        """All arms' encoder readings (rad), (n_arms, 7): a read-only view updated each step."""
        return self._encoders_view

    # --- the interface's internals ------------------------------------------------------
    def _read_encoders(self) -> None:
        """Samples both arms' encoders (rad, quantized) once per control period."""
        q = self._qpos.take(self._qadr, out=self._encoders)
        if self._counts_per_rad:
            q *= self._counts_per_rad
            np.rint(q, out=q)
            q /= self._counts_per_rad

    def read_angles_into(self, out: np.ndarray) -> np.ndarray:
        """Every arm's encoder reading (rad), (n_arms, 7), into ``out`` in one copy."""
        np.copyto(out, self._encoders)
        return out

    def _encoder(self, arm: int) -> np.ndarray:
        return self._encoders[arm].copy()

    def _next_noise_row(self) -> int:
        """The row of :attr:`_noise` that holds this period's current-path noise (N·m), drawn
        from the seeded stream in blocks."""
        if self._noise_index >= len(self._noise):
            std = self.config.sensors.torque_noise_std_nm
            self._noise = self._rng.normal(0.0, std, (4096, self._n_arms, N_CONTROLLED))
            self._noise_index = 0
        self._noise_index += 1
        return self._noise_index - 1

    def _next_noise(self) -> np.ndarray:
        """Current-path noise for one period (N·m), (n_arms, 7)."""
        row = self._next_noise_row()  # first: it may draw a new block
        return self._noise[row]

    def _set_command(self, arm: int, torque_nm: np.ndarray) -> None:
        tau = np.asarray(torque_nm, dtype=float)
        if tau.shape != (N_CONTROLLED,):
            raise ValueError(
                f"{self.arms[arm].name}: torque command has shape {tau.shape}, expected "
                f"({N_CONTROLLED},)"
            )
        if jit.ENABLED and kernels.copy_row_if_finite(tau, self._command, arm):
            return
        if not math.isfinite(np.add.reduce(tau)):  # NaN and ±inf propagate through the sum
            self._refuse(arm, tau)
        self._command[arm] = tau

    def command_all(self, torque_nm: np.ndarray) -> None:
        """Stores every arm's torque command (N·m), shape (n_arms, 7), in one call.

        The same checks as :meth:`SimArm.command_joint_torques` arm by arm: a non-finite value
        refuses that arm's command (and, as there, the leader's is checked first).
        """
        if torque_nm.shape != self._command.shape:
            raise ValueError(
                f"torque commands have shape {torque_nm.shape}, expected {self._command.shape}"
            )
        if jit.ENABLED and kernels.copy_if_finite(torque_nm, self._command):
            return
        if math.isfinite(np.add.reduce(torque_nm, axis=None)):
            np.copyto(self._command, torque_nm)
            return
        for arm in range(self._n_arms):  # find the arm, refuse it, as the per-arm calls would
            self._set_command(arm, torque_nm[arm])

    def _release_hold(self, arm: int) -> None:
        self._holding[arm] = False
        self._any_holding = bool(self._holding.any())

    def _start_hold(self, arm: int) -> None:
        if not self._holding[arm]:
            self._holding[arm] = True
            self._any_holding = True
            self._hold_angles[arm] = self.data.qpos[self._qadr[arm]]
        self._command[arm] = 0.0

    def _refuse(self, arm: int, tau: np.ndarray) -> None:
        bad = [CONTROLLED_JOINTS[i] for i in np.flatnonzero(~np.isfinite(tau))]
        self._start_hold(arm)
        what = (
            f"non-finite torque command on joint(s) {', '.join(bad)}"
            if bad
            else ("torque command overflows")
        )
        raise UnsafeCommandError(
            f"{self.arms[arm].name}: {what} ({tau.tolist()}); the arm now holds its angles "
            f"(call release_hold() to resume)"
        )

    def _servo_torques(self) -> np.ndarray:
        """What the servos apply: held or commanded, quantized, noisy, saturated (N·m).

        Written into :attr:`applied_torque_nm` (returned), in place.
        """
        tau = self.applied_torque_nm
        if self._quantize_torque:
            np.multiply(self._command, self._inv_lsb, out=tau)
            np.rint(tau, out=tau)
            tau *= self._lsb
        else:
            np.copyto(tau, self._command)
        if self._any_holding:
            d = self.data
            for arm in np.flatnonzero(self._holding):
                q = d.qpos[self._qadr[arm]]
                qd = d.qvel[self._dofadr[arm]]
                tau[arm] = (
                    self._hold_kp * (self._hold_angles[arm] - q)
                    - self._hold_kd * qd
                    + d.qfrc_bias[self._dofadr[arm]]
                )
        if self._noise_std:
            tau += self._next_noise()
        # np.clip's arithmetic (max with the lower limit, then min with the upper).
        np.maximum(tau, self._neg_limits2, out=tau)
        np.minimum(tau, self._limits2, out=tau)
        return tau

    def step(self) -> None:
        """Advances the world one control period with the torques held (zero-order hold)."""
        if jit.ENABLED and not self._any_holding:
            row = self._next_noise_row() if self._add_noise else -1  # -1: no noise
            kernels.servo_torques(
                self._command,
                self._servo_constants,
                self._quantize_torque,
                self._noise,
                row,
                self.applied_torque_nm,
                self._ctrl,
            )
        else:
            np.copyto(self._ctrl, self._servo_torques())
        mujoco.mj_step(self.model, self.data, nstep=self._substeps)
        self._steps += 1
        if jit.ENABLED and kernels.read_encoders(
            self._qpos, self._qadr, self._counts_per_rad, self._encoders
        ):
            return
        if math.isfinite(np.add.reduce(self._qpos)):
            self._read_encoders()
            return
        raise FloatingPointError(f"simulation diverged at t={self.time_s:.3f} s (non-finite state)")

    # --- external forces (the operator's hand, test loads) ------------------------------
    def apply_joint_torques(self, arm: Arm, torque_nm: np.ndarray) -> None:
        """Applies external torques (N·m) to an arm's controlled joints until changed."""
        self.data.qfrc_applied[self._dofadr[self._arm_index(arm)]] = torque_nm

    def apply_tool_force(
        self, arm: Arm, force_n: np.ndarray, torque_nm: np.ndarray | None = None
    ) -> None:
        """Applies a world-frame force (N) and torque (N·m) at an arm's tool point until changed."""
        i = self._arm_index(arm)
        body = self._hand_body[i]
        d = self.data
        offset = d.site_xpos[self._tool_site[i]] - d.xipos[body]
        d.xfrc_applied[body, :3] = force_n
        d.xfrc_applied[body, 3:] = np.cross(offset, force_n)
        if torque_nm is not None:
            d.xfrc_applied[body, 3:] += torque_nm

    def _arm_index(self, arm: Arm) -> int:
        if arm is self.follower:
            return self._n_arms - 1
        if arm is self.leader and arm is not None:
            return 0
        raise ValueError("arm does not belong to this simulator")


class SimulatorTruth:
    """The simulator's true state: for tests, plots and success criteria, never for controllers."""

    def __init__(self, sim: BilateralSim) -> None:
        self._sim = sim
        self._jac = np.zeros((3, sim.model.nv))

    def joint_angles(self, arm: Arm) -> np.ndarray:
        """True joint angles (rad)."""
        s = self._sim
        return s.data.qpos[s._qadr[s._arm_index(arm)]].copy()

    def joint_velocities(self, arm: Arm) -> np.ndarray:
        """True joint velocities (rad/s)."""
        s = self._sim
        return s.data.qvel[s._dofadr[s._arm_index(arm)]].copy()

    def applied_torques(self, arm: Arm) -> np.ndarray:
        """Torques the servos applied over the last control period (N·m)."""
        s = self._sim
        return s.applied_torque_nm[s._arm_index(arm)].copy()

    def tool_position(self, arm: Arm) -> np.ndarray:
        """World position of the tool point (palm centre) (m)."""
        s = self._sim
        return s.data.site_xpos[s._tool_site[s._arm_index(arm)]].copy()

    def fingertip_height(self, arm: Arm) -> float:
        """Height of the lower fingertip (m): what meets the board first when pressing."""
        s = self._sim
        return float(s.data.site_xpos[s._tip_sites[s._arm_index(arm)], 2].min())

    def eraser_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Eraser position (m) and orientation quaternion (w, x, y, z)."""
        s = self._sim
        if s._eraser_body < 0:
            raise RuntimeError("this scene has no eraser")
        return s.data.xpos[s._eraser_body].copy(), s.data.xquat[s._eraser_body].copy()

    def _contacts(self) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
        """(geom1, geom2, world force on geom2 from geom1 (N), contact point (m)) per contact."""
        s = self._sim
        m, d = s.model, s.data
        out = []
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            frame = np.asarray(c.frame).reshape(3, 3)
            out.append((int(c.geom1), int(c.geom2), frame.T @ f6[:3], np.array(c.pos)))
        return out

    def eraser_board_contact(self) -> bool:
        """Whether the eraser touches the board (MuJoCo's contact sensor found a contact)."""
        s = self._sim
        return bool(s.data.sensordata[s._contact_sensor] > 0)

    def eraser_board_force(self) -> float:
        """Net normal force between the eraser and the board (N), from MuJoCo's contact sensor."""
        s = self._sim
        return abs(float(s.data.sensordata[s._contact_sensor + 3]))

    def eraser_felt_gap(self) -> float:
        """Height of the felt's lowest bottom corner above the board surface (m); < 0 pressed in.

        Above zero the whole felt is off the board: what a person sees as the eraser lifted.
        """
        s = self._sim
        b = s._eraser_body
        corner_z = s.data.xpos[b, 2] + s.data.xmat[b, 6:9] @ s._felt_corners_local
        return float(corner_z.min() - s._board_top_m)

    def eraser_tilt_rad(self) -> float:
        """Angle between the eraser's up axis and the world's vertical (rad)."""
        s = self._sim
        return float(np.arccos(np.clip(s.data.xmat[s._eraser_body, 8], -1.0, 1.0)))

    def eraser_handle_top(self) -> np.ndarray:
        """World position of the centre of the eraser handle's top face (m)."""
        s = self._sim
        b = s._eraser_body
        return s.data.xpos[b] + s.data.xmat[b].reshape(3, 3) @ s._handle_top_local

    def palm_on_handle(self, arm: Arm) -> np.ndarray:
        """The arm's palm (tool point) relative to the centre of the handle's top face, in the
        eraser's own frame (x across the handle, y along it, z up) (m)."""
        s = self._sim
        b = s._eraser_body
        rotation = s.data.xmat[b].reshape(3, 3)
        tool = s.data.site_xpos[s._tool_site[s._arm_index(arm)]]
        return rotation.T @ (tool - s.data.xpos[b]) - s._handle_top_local

    def board_force_by(self, arm: Arm) -> np.ndarray:
        """Total world force (N) the arm's geoms exert on the board and the eraser."""
        s = self._sim
        bodies = s._arm_bodies[s._arm_index(arm)]
        targets = {s._board_geom, s._eraser_geom, s._eraser_handle_geom}
        total = np.zeros(3)
        for g1, g2, force, _ in self._contacts():
            b1, b2 = s.model.geom_bodyid[g1], s.model.geom_bodyid[g2]
            if b1 in bodies and g2 in targets:
                total += force
            elif b2 in bodies and g1 in targets:
                total -= force
        return total

    def external_torques(self, arm: Arm) -> np.ndarray:
        """True external torque on each controlled joint (N·m): applied loads plus contacts.

        The reaction force observer estimates the opposite sign: the torque the joint exerts
        on its surroundings.
        """
        s = self._sim
        i = s._arm_index(arm)
        m, d = s.model, s.data
        generalized = d.qfrc_applied.copy()
        body = s._hand_body[i]
        jacp = self._jac
        jacr = np.zeros((3, m.nv))
        mujoco.mj_jacBodyCom(m, d, jacp, jacr, body)
        generalized += jacp.T @ d.xfrc_applied[body, :3] + jacr.T @ d.xfrc_applied[body, 3:]
        bodies = s._arm_bodies[i]
        for g1, g2, force, pos in self._contacts():
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            for b, sign in ((b2, 1.0), (b1, -1.0)):
                if b in bodies:
                    mujoco.mj_jac(m, d, jacp, None, pos, b)
                    generalized += sign * (jacp.T @ force)
        tau = generalized[s._dofadr[i]]
        # Finger b's load reaches the gripper motor through the mimic constraint.
        tau[-1] += generalized[s._finger_b_dof[i]]
        return tau
