"""Can an engine hold the goal posture on one leg at all, and with how much margin?

No learning: the task joints are driven slowly along ramps through the backend's velocity servo
(the back to its set point over 3 s, then the hip and knee together over 8 s, smoothstep), and held
there for ``--hold`` seconds. Every other joint is held by its servo at the standing angle, as in
every lccfw episode. Printed per setting: whether the robot stood to the end, the support margin of
the CoM (Pinocchio, from the engine's state) at 12 s, its minimum over the hold and at the end, the
largest deflection of a held joint, the base's tilt from the vertical and its yaw at the end, and
the wall time of the lift and hold; and, first, whether 12 s of standing on both feet with every
joint held is still (the fastest joint after the first second, how far the base moved): a servo
too stiff for the step chatters against the contact there.

A PID layer with an invertible W rests only at the exact set points, so the margin at the end of
the hold bounds what any learned controller of this class keeps on that engine (docs/modelling.md,
"The goal is a stand that holds"). The rigid bound is the posture's static margin by Pinocchio
(about 3.0 mm on humanoid25).

    python benchmarks/goal_posture_hold.py [--backend mujoco] [--hold 30] [--set backend.servo_kp=500 ...]
    python benchmarks/goal_posture_hold.py --table   # the rows of robots/humanoid25/README.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.learning.experiment import Experiment
from lccfw.sim.falls import FallChecker
from lccfw.sim.robot import InitialState

#: the settings of the robot README's table: (backend, physics_dt, overrides)
TABLE = (
    ("pybullet", 0.004, {}),
    ("mujoco", 0.004, {"backend.contact_timeconst": 0.02, "backend.servo_kp": 500.0, "backend.servo_kv": 2.0}),
    ("mujoco", 0.004, {"backend.servo_kp": 500.0, "backend.servo_kv": 2.0}),
    ("mujoco", 0.004, {"backend.contact_timeconst": 0.02}),
    ("mujoco", 0.004, {}),
    ("mujoco", 0.004, {"backend.servo_kp": 2000.0, "backend.servo_kv": 5.0}),
    ("mujoco", 0.002, {"backend.servo_kp": 5000.0, "backend.servo_kv": 20.0}),
    ("mujoco", 0.001, {"backend.servo_kp": 5000.0, "backend.servo_kv": 20.0}),
)


def ramp(t: float, goal: np.ndarray) -> np.ndarray:
    """The reference of the task joints at time t [s]: back first, then hip and knee together."""
    back = goal[0] * min(1.0, t / 3.0)
    s = min(1.0, max(0.0, (t - 3.5) / 8.0))
    s = s * s * (3.0 - 2.0 * s)
    return np.array([back, goal[1] * s, goal[2] * s])


def standing(robot, exp: Experiment) -> str:
    """12 s standing on both feet with every joint held: does a servo chatter against the contact?"""
    d = exp.description
    robot.reset(
        InitialState(d.standing_base_position.copy(), np.array([0, 0, 0, 1.0]), d.standing_q()),
        velocity_joints=exp.task.joints,
    )
    speeds = []
    for _ in range(int(round(12.0 / robot.control_dt))):
        robot.apply(np.zeros(len(exp.task.joints)))
        robot.step()
        obs = robot.observe()
        speeds.append(np.abs(obs.dq).max())
    settled = np.array(speeds[int(round(1.0 / robot.control_dt)) :])
    moved = np.linalg.norm(obs.base_position[:2] - d.standing_base_position[:2])
    return f"standing: fastest joint after 1 s {settled.max():.4f} rad/s, base moved {moved * 1e3:.2f} mm"


def hold(backend: str, physics_dt: float, overrides: dict[str, object], seconds: float) -> str:
    sets = [f"backend.name={backend}", f"task.physics_dt={physics_dt}"] + [f"{k}={v}" for k, v in overrides.items()]
    config = load_config(None, sets)
    exp = Experiment(config, learner=False)
    task = exp.task
    robot = exp.make_robot()
    still = standing(robot, exp)
    checker = FallChecker(exp.description, robot.joint_names)
    goal = task.targets
    d = exp.description
    obs = robot.reset(
        InitialState(d.standing_base_position.copy(), np.array([0, 0, 0, 1.0]), d.standing_q()),
        velocity_joints=task.joints,
    )
    idx = robot.joint_indices(task.joints)
    held_idx = np.setdiff1d(np.arange(len(robot.joint_names)), idx)
    dt = robot.control_dt
    n = int(round((12.0 + seconds) / dt))
    given = " ".join(f"{k.split('.')[-1]}={float(v):g}" for k, v in overrides.items()) or "(defaults)"
    label = f"{backend:<8} dt {physics_dt * 1e3:.0f} ms {given}"
    started = time.perf_counter()
    margins, fell = [], None
    for t in range(n + 1):
        s = checker(obs)
        margins.append((obs.time, s.support_margin))
        if s.on_ground:
            fell = obs.time
            break
        if t == n:
            break
        ref_now, ref_next = ramp(obs.time, goal), ramp(obs.time + dt, goal)
        robot.apply((ref_next - ref_now) / dt + 2.0 * (ref_next - obs.q[idx]))
        robot.step()
        obs = robot.observe()
    wall = time.perf_counter() - started
    robot.close()
    m = np.array(margins)
    if fell is not None:
        return f"{label:<62} falls at {fell:5.2f} s (q = {np.round(obs.q[idx], 3).tolist()})  wall {wall:.2f} s\n    {still}"
    hold_rows = m[m[:, 0] >= 12.0 - 1e-9, 1]
    x, y, z, w = obs.base_quat_xyzw
    tilt = np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))  # the base's z axis from the vertical
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    deflection = np.abs(obs.q[held_idx] - d.standing_q()[held_idx]).max()
    return (
        f"{label:<62} stands; margin at 12 s {hold_rows[0] * 1e3:5.2f} mm, min {hold_rows.min() * 1e3:5.2f}, "
        f"end {hold_rows[-1] * 1e3:5.2f}; held joints {deflection * 1e3:4.2f} mrad, base tilt {tilt * 1e3:5.2f} mrad, yaw {yaw * 1e3:+6.1f} mrad; wall {wall:.2f} s\n    {still}"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--backend", default="mujoco")
    p.add_argument("--physics-dt", type=float, default=0.004)
    p.add_argument("--hold", type=float, default=30.0, help="seconds held after the 12 s of ramps")
    p.add_argument("--set", dest="sets", action="append", default=[], help="KEY=VALUE, e.g. backend.servo_kp=500")
    p.add_argument("--table", action="store_true", help="every row of the robot README's table")
    a = p.parse_args()
    rows = TABLE if a.table else ((a.backend, a.physics_dt, dict(s.split("=", 1) for s in a.sets)),)
    for backend, physics_dt, overrides in rows:
        print(hold(backend, physics_dt, overrides, a.hold), flush=True)


if __name__ == "__main__":
    main()
