"""Nominal arm dynamics for the observers: gravity torque from the published parameter table.

The reaction force observer subtracts modelled gravity and friction from the disturbance. A lab
would identify these on its arm; here they come from the same parameter table the simulator is
built from (optionally with a mass error, to mimic an imperfect identification).
"""

from __future__ import annotations

import mujoco
import numpy as np

from vfil import jit
from vfil.robot import kernels, mujoco_c
from vfil.robot.crane_x7 import CONTROLLED_JOINTS, N_CONTROLLED, ArmParameters
from vfil.robot.scene import single_arm_mjcf


class GravityModel:
    """Gravity-holding torque (N·m) of the controlled joints as a function of their angles (rad).

    ``rows`` copies of the arm are evaluated in one pass, so a bilateral pair costs one call.
    """

    def __init__(
        self, arm: ArmParameters | None = None, mass_scale: float = 1.0, rows: int = 2
    ) -> None:
        arm = arm or ArmParameters()
        if rows < 1:
            raise ValueError(f"GravityModel rows={rows}: must be >= 1")
        self.rows = rows
        self._model = mujoco.MjModel.from_xml_string(single_arm_mjcf(arm, copies=rows))
        if mass_scale != 1.0:
            self._model.body_mass[:] *= mass_scale
        self._data = mujoco.MjData(self._model)
        m = self._model
        prefixes = [""] if rows == 1 else [f"arm{i}_" for i in range(rows)]

        def qpos(name: str) -> int:
            return int(m.jnt_qposadr[m.joint(name).id])

        def dof(name: str) -> int:
            return int(m.jnt_dofadr[m.joint(name).id])

        self._qadr = np.array([[qpos(p + j) for j in CONTROLLED_JOINTS] for p in prefixes])
        self._dofadr = np.array([[dof(p + j) for j in CONTROLLED_JOINTS] for p in prefixes])
        self._finger_b_q = np.array([qpos(p + "finger_b") for p in prefixes])
        self._finger_b_dof = np.array([dof(p + "finger_b") for p in prefixes])
        self._bias = np.zeros(m.nv)
        # Per row count k, made once: the joints' and finger b's qpos and dof addresses packed
        # in one (4, k, 7) array, the one-call kernel's argument (vfil.robot.kernels.
        # gravity_bias), the same arrays as views of it, and a buffer for finger b's load.
        self._index_by_rows = []
        self._by_rows = []
        for k in range(rows + 1):
            index = np.zeros((4, k, N_CONTROLLED), dtype=np.int64)
            index[0], index[2] = self._qadr[:k], self._dofadr[:k]
            index[1, :, 0], index[3, :, 0] = self._finger_b_q[:k], self._finger_b_dof[:k]
            self._index_by_rows.append(index)
            self._by_rows.append((index[0], index[1, :, 0], index[2], index[3, :, 0], np.zeros(k)))
        self._bind()

    def _bind(self) -> None:
        """The views and addresses the 500 Hz path uses, taken from this object's own MuJoCo
        model, data and RNE buffer (again after unpickling: addresses belong to a process)."""
        self._qpos = self._data.qpos  # a view of MjData's buffer, fetched once
        addresses = mujoco_c.ADDRESSES
        self._handles = (
            None
            if addresses is None
            else np.array(
                [
                    addresses["mj_kinematics"],
                    addresses["mj_comPos"],
                    addresses["mj_rne"],
                    self._model._address,
                    self._data._address,
                    self._bias.ctypes.data,
                ],
                dtype=np.int64,
            )
        )

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        del state["_qpos"], state["_handles"]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind()

    def into(self, theta_rad: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Gravity torques (N·m) for angles (rad) of shape (k, 7), k <= rows, written to ``out``.

        The same numbers as calling the model, without allocating: the 500 Hz path.
        """
        k = theta_rad.shape[0]
        if k > self.rows:
            raise ValueError(f"GravityModel built for {self.rows} arm(s), got {k}")
        if jit.ENABLED and self._handles is not None:
            # One call: the scatter, MuJoCo's three functions and the gather (the same work).
            kernels.gravity_bias(
                theta_rad, self._qpos, self._bias, self._index_by_rows[k], self._handles, out
            )
            return out
        qadr, finger_q, dofadr, finger_dof, finger_load = self._by_rows[k]
        m, d, bias = self._model, self._data, self._bias
        qpos = self._qpos
        if jit.ENABLED:
            kernels.gravity_scatter(theta_rad, qpos, qadr, finger_q)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_rne(m, d, 0, bias)
            kernels.gravity_gather(bias, dofadr, finger_dof, out)
            return out
        qpos[qadr] = theta_rad
        qpos[finger_q] = theta_rad[:, -1]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_rne(m, d, 0, bias)
        bias.take(dofadr, out=out)
        bias.take(finger_dof, out=finger_load)
        out[:, -1] += finger_load
        return out

    def __call__(self, theta_rad: np.ndarray) -> np.ndarray:
        """Gravity torques for angles of shape (7,) or (k, 7) with k <= rows (N·m).

        The load of the passive finger b is added to the gripper, as the mimic coupling does.
        """
        theta = np.asarray(theta_rad, dtype=float)
        rows = theta.reshape(-1, N_CONTROLLED)
        return self.into(rows, np.empty(rows.shape)).reshape(theta.shape)


class Kinematics:
    """Forward kinematics of the tool point (palm centre) in the arm's base frame, from angles.

    Used by whoever holds the leader (the operator model) to know where its hand is from the
    leader's own encoders, as a person feels their own hand; no simulator state is read.
    """

    def __init__(self, arm: ArmParameters | None = None) -> None:
        arm = arm or ArmParameters()
        self._model = mujoco.MjModel.from_xml_string(single_arm_mjcf(arm))
        self._data = mujoco.MjData(self._model)
        m = self._model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in CONTROLLED_JOINTS])
        self._dofadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in CONTROLLED_JOINTS])
        self._finger_b_q = m.jnt_qposadr[m.joint("finger_b").id]
        self._site = m.site("tool").id
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    def tool_pose(self, theta_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position (m) and rotation matrix (3×3, columns = tool axes) for angles (rad)."""
        d = self._data
        d.qpos[self._qadr] = theta_rad
        d.qpos[self._finger_b_q] = theta_rad[-1]
        mujoco.mj_kinematics(self._model, d)
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()

    def tool_jacobian(self, theta_rad: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6×7: linear m/rad then angular rad/rad) of the tool point."""
        self.tool_pose(theta_rad)
        mujoco.mj_comPos(self._model, self._data)
        mujoco.mj_jacSite(self._model, self._data, self._jacp, self._jacr, self._site)
        return np.vstack([self._jacp[:, self._dofadr], self._jacr[:, self._dofadr]])
