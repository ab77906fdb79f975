"""What one control period of physics costs, and what each physics setting would trade.

Run: python benchmarks/physics_cost.py [--seconds 4]
Replays the scripted bilateral demo (free-space bumps, then a press onto the board) once with
the shipped settings, records the torques, then replays the same torques open loop on copies of
the model with one option changed at a time, and prints µs per control period (2 ms), the
solver's mean iterations and the drift of the follower's joints from the shipped run. Nothing
here changes the library's settings: the variants are measurements of what could be traded.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from vfil.rig import Rig
from vfil.teleop.scripted import DemoScript, demo_rig_config


def _record(seconds: float) -> tuple[Rig, tuple, np.ndarray, tuple]:
    """Runs the scripted demo; returns the rig, start state, ctrl and applied forces per step."""
    rig = Rig(demo_rig_config(seed=0))
    sim, gt = rig.sim, rig.sim.ground_truth
    script = DemoScript()
    start = mujoco.MjData(sim.model)
    mujoco.mj_copyData(start, sim.model, sim.data)
    n = round(seconds / sim.control_period_s)
    ctrl = np.zeros((n, sim.model.nu))
    qfrc = np.zeros((n, sim.model.nv))
    xfrc = np.zeros((n, *sim.data.xfrc_applied.shape))
    for k in range(n):
        t = k * sim.control_period_s
        tau = script.joint_torques(t, gt.joint_angles(sim.leader), gt.joint_velocities(sim.leader))
        sim.apply_joint_torques(sim.leader, tau)
        sim.apply_tool_force(sim.leader, np.array([0.0, 0.0, -script.press_force(t)]))
        qfrc[k] = sim.data.qfrc_applied
        xfrc[k] = sim.data.xfrc_applied
        rig.bilateral_step()
        ctrl[k] = sim.data.ctrl
    return rig, (start.qpos.copy(), start.qvel.copy()), ctrl, (qfrc, xfrc)


def _replay(
    model: mujoco.MjModel, start, ctrl, forces, substeps: int
) -> tuple[float, float, float, np.ndarray]:
    """Open-loop replay: µs per period, mean solver iterations and contacts, final qpos."""
    d = mujoco.MjData(model)
    d.qpos[:] = start[0]
    d.qvel[:] = start[1]
    mujoco.mj_forward(model, d)
    qfrc, xfrc = forces
    iters = contacts = 0
    elapsed = 0.0
    for k in range(len(ctrl)):
        d.ctrl[:] = ctrl[k]
        d.qfrc_applied[:] = qfrc[k]
        d.xfrc_applied[:] = xfrc[k]
        t0 = time.perf_counter()
        mujoco.mj_step(model, d, nstep=substeps)
        elapsed += time.perf_counter() - t0
        iters += int(d.solver_niter[0])
        contacts += d.ncon
    n = len(ctrl)
    return elapsed / n * 1e6, iters / n, contacts / n, d.qpos.copy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=7.0, help="simulated s (press from 3.8)")
    args = parser.parse_args()
    seconds = args.seconds
    rig, start, ctrl, forces = _record(seconds)
    base = rig.sim.model
    substeps = rig.sim.config.substeps
    opt = base.opt
    print(
        f"shipped: timestep {opt.timestep * 1e3:g} ms x {substeps} substeps per 2 ms period, "
        f"integrator {mujoco.mjtIntegrator(opt.integrator).name}, solver "
        f"{mujoco.mjtSolver(opt.solver).name}, iterations <= {opt.iterations}, "
        f"cone {mujoco.mjtCone(opt.cone).name}, impratio {opt.impratio:g}; "
        f"nq {base.nq}, nv {base.nv}, ngeom {base.ngeom}, neq {base.neq}"
    )
    qadr = rig.sim._qadr[1]

    def variant(name: str, edit, steps: int = substeps) -> None:
        model = mujoco.MjModel.from_xml_string(rig.sim.mjcf)
        edit(model)
        us, iters, contacts, qpos = _replay(model, start, ctrl, forces, steps)
        drift = np.abs(qpos[qadr] - reference[qadr]).max()
        print(f"{name:36s}{us:9.1f}{iters:8.1f}{contacts:10.1f}{drift:16.2e}")

    reference = _replay(base, start, ctrl, forces, substeps)[3]
    print(f"\n{'variant (one change)':36s}{'us/2ms':>9s}{'iters':>8s}{'contacts':>10s}", end="")
    print(f"{'drift (rad)':>16s}")
    variant("shipped", lambda m: None)
    variant("timestep 2 ms, 1 substep", lambda m: setattr(m.opt, "timestep", 0.002), 1)
    variant("timestep 0.5 ms, 4 substeps", lambda m: setattr(m.opt, "timestep", 0.0005), 4)
    variant(
        "integrator Euler", lambda m: setattr(m.opt, "integrator", mujoco.mjtIntegrator.mjINT_EULER)
    )
    variant("solver CG", lambda m: setattr(m.opt, "solver", mujoco.mjtSolver.mjSOL_CG))
    variant("solver PGS", lambda m: setattr(m.opt, "solver", mujoco.mjtSolver.mjSOL_PGS))
    variant("cone pyramidal", lambda m: setattr(m.opt, "cone", mujoco.mjtCone.mjCONE_PYRAMIDAL))
    variant("iterations <= 10", lambda m: setattr(m.opt, "iterations", 10))
    variant("tolerance 1e-6", lambda m: setattr(m.opt, "tolerance", 1e-6))
    print(
        "\ndrift: max |follower joint angle| difference (rad) after the open-loop replay, "
        f"{seconds:g} s, against the shipped settings (closed loop would correct some of it)"
    )


if __name__ == "__main__":
    main()
