"""How far inside the stance sole a run's final posture holds the CoM, and how often random link
masses keep it inside (a static measure, no simulation).

Under ``lccfw robustness --mass FRAC`` a controller that ends balanced reaches the goal exactly
when its CoM ends inside the support polygon (``final_support_margin_m`` > 0 in the samples).
This script computes, from the final state of each run's ``trajectory.npz``, the CoM's margin at
T with Pinocchio and the fraction of ``--draws`` mass draws (every link's mass scaled by an
independent factor in [1 - FRAC, 1 + FRAC], as ``lccfw robustness`` draws them) that leave the
CoM inside the sole of the feet in contact. ``--sweep JOINT=a,b,...`` also sets one joint of the
final posture to each value, with the stance foot (the foot down that is not the task's lifted
foot) kept where it is and the base moved with it, and reports the same two figures: which posture
would survive the perturbation. The robot and task are the run's own (its ``config.toml``).

    python benchmarks/margin_under_mass.py RUN_DIR [RUN_DIR ...] [--mass 0.1] [--draws 2000]
        [--sweep back_roll=0.40,0.45,0.50] [--seed 1]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pinocchio as pin

from lccfw.analysis.evaluate import load_run
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import LccfwError
from lccfw.learning.experiment import Experiment
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.support import support_margins


def margins(
    model: CenterOfMassModel,
    base: np.ndarray,
    quat: np.ndarray,
    q: np.ndarray,
    feet: list[str],
    frac: float,
    draws: int,
    seed: int,
) -> tuple[float, float]:
    """The CoM's margin [m] in the support polygon of ``feet`` and the fraction of mass draws inside."""
    com = model.com(base, quat, q)
    corners = np.concatenate([model.sole_corners(f)[:, :2] for f in feet])
    links = model.link_coms(base, quat, q)
    masses = np.array([m for m, _ in links.values()])
    coms = np.array([c for _, c in links.values()])
    rng = np.random.default_rng(seed)
    factors = rng.uniform(1.0 - frac, 1.0 + frac, (draws, len(masses))) * masses
    drawn = factors @ coms / factors.sum(axis=1, keepdims=True)
    inside = np.mean(support_margins(np.broadcast_to(corners, (draws, *corners.shape)), drawn[:, :2]) > 0)
    return float(support_margins(corners[None], com[None, :2])[0]), float(inside)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--mass", type=float, default=0.1)
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--sweep", default=None, help="JOINT=a,b,...: set one joint of the final posture to each value")
    args = parser.parse_args()
    if not 0 <= args.mass < 1:
        parser.error(f"--mass must be in [0, 1), got {args.mass}")
    if args.draws < 1:
        parser.error(f"--draws must be at least 1, got {args.draws}")
    sweep: tuple[str, list[float]] | None = None
    if args.sweep is not None:
        joint, _, values = args.sweep.partition("=")
        try:
            sweep = (joint, [float(v) for v in values.split(",")])
        except ValueError:
            parser.error(f"--sweep must be JOINT=a,b,... with numbers [rad], got '{args.sweep}'")
    for run in args.runs:
        try:
            load_run(run)
            exp = Experiment(load_config(run / "config.toml"))
        except LccfwError as exc:
            parser.error(str(exc))
        desc, lifted = exp.description, exp.task.lifted_foot
        if sweep is not None and sweep[0] not in desc.joint_names:
            parser.error(
                f"--sweep: '{sweep[0]}' is not a joint of {desc.name} (its joints: {', '.join(desc.joint_names)})"
            )
        model = CenterOfMassModel(desc)
        with np.load(run / "trajectory.npz") as tr:
            base, quat, q = tr["final/base_position"][-1], tr["final/base_quat_xyzw"][-1], tr["final/q"][-1]
            links, down = list(tr["final/contact_links"]), tr["final/contacts"][-1]
        feet = [f for f, c in zip(links, down) if c and f in desc.feet]
        if not feet:
            print(f"{run}: no foot on the floor at T")
            continue
        m, inside = margins(model, base, quat, q, feet, args.mass, args.draws, args.seed)
        print(
            f"{run}: CoM {m * 1000:+.2f} mm inside {'+'.join(feet)} at T; inside under +-{args.mass:.0%} link masses in {inside:.0%} of {args.draws} draws"
        )
        if sweep is None:
            continue
        stance = [f for f in feet if f != lifted]
        if feet != stance or not stance:
            print(f"  --sweep skipped: at T the feet down are {'+'.join(feet)}, not the stance foot alone")
            continue
        joint, values = sweep
        k = list(desc.joint_names).index(joint)
        foot = model.model.getFrameId(stance[0])
        pin.framesForwardKinematics(model.model, model.data, model.configuration(base, quat, q).copy())
        kept, b0 = model.data.oMf[foot].copy(), pin.XYZQUATToSE3(np.r_[base, quat])
        for value in values:
            qn = q.copy()
            qn[k] = value
            pin.framesForwardKinematics(model.model, model.data, model.configuration(base, quat, qn).copy())
            moved = kept * (model.data.oMf[foot].inverse() * b0)  # the base that keeps the stance foot in place
            xyzq = pin.SE3ToXYZQUAT(moved)
            m, inside = margins(model, xyzq[:3], xyzq[3:], qn, stance, args.mass, args.draws, args.seed)
            print(
                f"  {joint} = {value:+.3f} rad (final {q[k]:+.3f}): CoM {m * 1000:+.2f} mm inside; inside under the draws in {inside:.0%}"
            )


if __name__ == "__main__":
    main()
