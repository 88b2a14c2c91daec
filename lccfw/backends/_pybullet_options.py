"""The PyBullet backend's import of pybullet (its C banner kept out of lccfw's output), its
constants and its options (``backend.*`` for ``--backend pybullet``, documented with their
measurements in robots/humanoid25/README.md)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any, Literal

from pydantic import Field, model_validator

from lccfw.sim.robot import BackendOptions

#: pybullet and its BulletClient are imported from here by the backend's other modules
__all__ = ["PyBulletOptions", "GRAVITY", "DANTZIG_CFM", "pybullet", "BulletClient"]


@contextlib.contextmanager
def _silence_c_output() -> Iterator[None]:
    """PyBullet's C code prints its build time on import and 'argv[0]=' on connect, straight to
    the process's stdout/stderr; keep that noise out of lccfw's output."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with _silence_c_output():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

GRAVITY = -9.81  # [m/s^2]
#: the dantzig solver's default globalCFM (PyBulletOptions.global_cfm)
DANTZIG_CFM = 1e-6


class PyBulletOptions(BackendOptions):
    solver: Literal["dantzig", "si"] = Field(
        "dantzig",
        description="Bullet's constraint solver (constraintSolverType). 'dantzig': the mixed LCP of every joint motor, "
        "limit and contact row solved exactly by Dantzig's pivoting method (btMultiBodyMLCPConstraintSolver): held "
        "and commanded joints hold to 1e-8 rad under load, at a third of si's CPU (robot README). 'si': PyBullet's "
        "default, the iterative sequential-impulse solver, solver_iterations sweeps per physics step",
    )
    solver_iterations: int = Field(
        150,
        ge=1,
        description="sequential-impulse iterations per physics step (PyBullet's default is 50): the si "
        "solver's sweeps, and the dantzig solver's fallback where its pivoting fails. Given without solver, it selects "
        "si. With si, fewer leave the solver unconverged and the held joints give: on one leg, 30 let the base tilt "
        "51 mrad over 12 s, 150 3 mrad",
    )
    global_cfm: float | None = Field(
        None,
        ge=0,
        le=1,
        description="constraint force mixing added to every constraint row (globalCFM). Unset: 1e-6 with the dantzig "
        "solver (the regularisation that keeps its LCP well-posed with four coplanar sole corners per foot), 0 "
        "(PyBullet's default) with si",
    )
    servo_position_gain: float = Field(
        0.5,
        gt=0,
        le=1,
        description="PyBullet's positionGain of the task joints' servo: the fraction of the reference error corrected "
        "per physics step (PyBullet's default 0.1 lets a hip flexing against a planted foot lag 30 % behind 0.5 rad/s)",
    )
    cone_friction: bool = Field(
        True,
        description="Coulomb's circular friction cone (PyBullet's default, enableConeFriction) in the sequential-impulse "
        "iterations: all of the si solver's, and the dantzig solver's fallback steps where its pivoting fails (its own "
        "solution bounds each friction direction separately, a pyramid); false: Bullet's pyramid approximation",
    )
    servo_windup: float | None = Field(
        None,
        gt=0,
        description="largest lead of a task joint's integrated reference over its angle [rad] (anti-windup). Unset: "
        "MuJoCo's, each joint's effort / kp of the robot's servo (robot.toml [actuator]; 0.01 rad on humanoid25)",
    )

    @model_validator(mode="before")
    @classmethod
    def _iterations_select_si(cls, data: Any) -> Any:
        # solver_iterations counts the si solver's sweeps: given without a solver it means si. Every
        # PyBullet run recorded before backend.solver existed (17 Dec 2026) wrote its solver_iterations
        # and ran si, so its config.toml keeps repeating it exactly
        if isinstance(data, dict) and "solver_iterations" in data and "solver" not in data:
            return {**data, "solver": "si"}
        return data

    @property
    def cfm(self) -> float:
        """The globalCFM applied: ``global_cfm``, else the solver's default."""
        if self.global_cfm is not None:
            return self.global_cfm
        return DANTZIG_CFM if self.solver == "dantzig" else 0.0
