"""Same robot, proven: what Pinocchio and every backend made of one robot description, side by side.

Each engine loads the URDF itself; the checks compare its own report (:meth:`Robot.model_info`,
after a reset to the standing pose) with Pinocchio's, quantity by quantity, against stated
tolerances. Any disagreement beyond a tolerance fails the check. What the engines do with the
robot (``robots check --behaviour``) is :mod:`lccfw.analysis.behaviour`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lccfw.analysis.collisions import TASK_MOTION_SAMPLES, task_poses
from lccfw.core.description import RobotDescription, urdf_problems
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry
from lccfw.sim.kinematics import CenterOfMassModel, pinocchio_model_info, pose_problems
from lccfw.sim.robot import InitialState, ModelInfo

__all__ = [
    "TASK_MOTION_SAMPLES",
    "TOLERANCES",
    "ParityCheck",
    "model_infos",
    "model_problems",
    "parity_checks",
    "format_report",
]

#: quantity -> tolerance (absolute, in the quantity's unit)
TOLERANCES = {
    "total mass [kg]": 1e-6,
    "per-link masses [kg]": 1e-6,
    "CoM standing [m]": 1e-6,
    "per-link CoMs standing [m]": 1e-6,
    "joint names and order": 0.0,
    "joint limits [rad]": 1e-9,
    "joint axes (world) [-]": 1e-6,
    "actuator torque limits [N m]": 1e-9,
}


@dataclass(frozen=True)
class ParityCheck:
    quantity: str
    values: dict[str, str]  # engine -> printable value
    max_diff: float  # largest difference to Pinocchio over the engines
    tolerance: float

    @property
    def ok(self) -> bool:
        return self.max_diff <= self.tolerance


def model_infos(
    description: RobotDescription, backends: Sequence[str], *, physics_dt: float = 0.004, control_dt: float = 0.032
) -> dict[str, ModelInfo]:
    """Pinocchio's and each backend's model information in the standing pose."""
    base, quat, q = description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q()
    infos = {"pinocchio": pinocchio_model_info(CenterOfMassModel(description), base, quat, q)}
    registry = get_registry()
    for name in backends:
        cls = registry.load("backend", name)
        with cls(description, physics_dt=physics_dt, control_dt=control_dt) as robot:
            robot.reset(InitialState(base.copy(), quat.copy(), q.copy()), velocity_joints=[])
            infos[name] = robot.model_info()
    return infos


def model_problems(
    description: RobotDescription, task_joints: Sequence[str] = (), setpoints: Sequence[float] = ()
) -> list[str]:
    """Everything wrong with the robot files before any engine runs, one line each
    (:func:`lccfw.core.description.urdf_problems`, :func:`lccfw.sim.kinematics.pose_problems`): the collision check covers
    the poses of :func:`lccfw.analysis.collisions.task_poses`, the standing pose and the task motion (the task
    joints moved from standing to their set points in :data:`TASK_MOTION_SAMPLES` equal steps, when the robot
    has every task joint)."""
    problems = urdf_problems(description)
    poses = task_poses(description, task_joints, setpoints)
    try:
        model = CenterOfMassModel(description)
    except InvalidConfig as exc:
        return problems + [str(exc)]
    return problems + pose_problems(model, poses)


def _by_name(info: ModelInfo) -> dict[str, tuple[float, np.ndarray]]:
    return {n: (m, c) for n, m, c in zip(info.link_names, info.link_masses, info.link_coms_world)}


def parity_checks(infos: dict[str, ModelInfo]) -> list[ParityCheck]:
    ref = infos["pinocchio"]
    ref_links = _by_name(ref)
    checks = []

    def add(quantity: str, value, diff) -> None:
        values = {engine: value(info) for engine, info in infos.items()}
        worst = max((diff(info) for engine, info in infos.items() if engine != "pinocchio"), default=0.0)
        checks.append(ParityCheck(quantity, values, float(worst), TOLERANCES[quantity]))

    def link_diff(info: ModelInfo, k: int) -> float:
        links = _by_name(info)
        if set(links) != set(ref_links):
            return np.inf
        return max(float(np.max(np.abs(np.asarray(links[n][k]) - ref_links[n][k]))) for n in ref_links)

    add("total mass [kg]", lambda i: f"{i.total_mass:.6f}", lambda i: abs(i.total_mass - ref.total_mass))
    add("per-link masses [kg]", lambda i: f"{len(i.link_names)} links", lambda i: link_diff(i, 0))
    add(
        "CoM standing [m]",
        lambda i: "(" + ", ".join(f"{v:.5f}" for v in i.com) + ")",
        lambda i: float(np.max(np.abs(i.com - ref.com))),
    )
    add("per-link CoMs standing [m]", lambda i: f"{len(i.link_names)} links", lambda i: link_diff(i, 1))
    add(
        "joint names and order",
        lambda i: f"{len(i.joint_names)} joints" + ("" if i.joint_names == ref.joint_names else " (differ)"),
        lambda i: 0.0 if i.joint_names == ref.joint_names else np.inf,
    )

    def same_order(i: ModelInfo, field: str) -> float:
        if i.joint_names != ref.joint_names:
            return np.inf
        return float(np.max(np.abs(getattr(i, field) - getattr(ref, field))))

    add(
        "joint limits [rad]",
        lambda i: f"[{i.joint_lower.min():.2f}, {i.joint_upper.max():.2f}]",
        lambda i: max(same_order(i, "joint_lower"), same_order(i, "joint_upper")),
    )
    add(
        "joint axes (world) [-]",
        lambda i: f"{len(i.joint_axes_world)} axes",
        lambda i: same_order(i, "joint_axes_world"),
    )
    add(
        "actuator torque limits [N m]",
        lambda i: f"{i.joint_effort.min():g}..{i.joint_effort.max():g}",
        lambda i: same_order(i, "joint_effort"),
    )
    return checks


def format_report(checks: list[ParityCheck], infos: dict[str, ModelInfo], *, verbose: bool = False) -> str:
    engines = list(infos)
    header = ["quantity", *engines, "max diff", "tolerance", ""]
    rows = [header]
    for c in checks:
        rows.append(
            [
                c.quantity,
                *[c.values[e] for e in engines],
                f"{c.max_diff:.2e}",
                f"{c.tolerance:.0e}",
                "ok" if c.ok else "FAIL",
            ]
        )
    if verbose:
        for link in infos["pinocchio"].link_names:
            row = [f"  mass {link}"]
            for e in engines:
                m = _by_name(infos[e]).get(link)
                row.append("missing" if m is None else f"{m[0]:.4f}")
            rows.append(row + ["", "", ""])
        for k, joint in enumerate(infos["pinocchio"].joint_names):
            rows.append(
                [
                    f"  axis {joint}",
                    *[
                        "(" + ", ".join(f"{v + 0.0:+.2f}" for v in infos[e].joint_axes_world[k]) + ")"
                        if k < len(infos[e].joint_axes_world)
                        else "-"
                        for e in engines
                    ],
                    "",
                    "",
                    "",
                ]
            )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows)
