"""Perturbed conditions of an episode: what ``lccfw robustness`` and ``protocol.conditions``
draw (mass, friction, initial joint noise, delay, sensor noise, a push), each from its own stream
of the sample's seed, so that adding one perturbation leaves the draws of the others unchanged."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lccfw.core.exceptions import InvalidConfig
from lccfw.sim.robot import Push

__all__ = ["PUSH_DURATION_S", "PUSH_LINK", "RobustnessOptions", "Condition", "draw_conditions", "draw_condition"]

#: how long a push lasts [s]: a shove, about what a hand on the shoulder gives
PUSH_DURATION_S = 0.1
#: the link that is pushed
PUSH_LINK = "torso"


@dataclass(frozen=True)
class RobustnessOptions:
    """What ``lccfw robustness`` draws: how many samples, from which seed, how much of each."""

    samples: int = 20
    seed: int = 0
    mass: float = 0.0  # FRAC
    friction: float = 0.0  # FRAC
    joint_noise: float = 0.0  # [rad]
    delay: int = 0  # [control steps]
    sensor_noise: float = 0.0  # [rad]
    push: float = 0.0  # [N]

    def check(self, *, n_steps: int | None = None) -> None:
        """:class:`InvalidConfig` naming the first bad value and what is valid."""
        if not isinstance(self.samples, int) or self.samples < 1:
            raise InvalidConfig(f"--samples must be an integer >= 1, got {self.samples}")
        if self.samples > 100_000:
            raise InvalidConfig(f"--samples must be at most 100000, got {self.samples}")
        if not isinstance(self.seed, int) or not 0 <= self.seed <= 2**63 - 1:
            raise InvalidConfig(f"--seed must be an integer in 0 .. 2**63 - 1, got {self.seed}")
        for option, value, upper, what in (
            ("--mass", self.mass, 1.0, "a fraction in [0, 1): every mass stays > 0"),
            ("--friction", self.friction, 1.0, "a fraction in [0, 1): friction stays > 0"),
            ("--joint-noise", self.joint_noise, math.pi, "an angle in [0, pi) rad"),
            ("--sensor-noise", self.sensor_noise, math.inf, "a standard deviation >= 0 rad"),
            ("--push", self.push, math.inf, "a force >= 0 N"),
        ):
            if not (math.isfinite(value) and 0.0 <= value < upper):
                raise InvalidConfig(f"{option} must be {what}, got {value}")
        if not isinstance(self.delay, int) or self.delay < 0:
            raise InvalidConfig(f"--delay must be a whole number of control steps >= 0, got {self.delay}")
        if n_steps is not None and self.delay > n_steps:
            raise InvalidConfig(f"--delay must be at most the episode's {n_steps} control steps, got {self.delay}")

    @property
    def used(self) -> dict[str, float]:
        """The perturbations asked for (non-zero), by option name."""
        names = {
            "mass": self.mass,
            "friction": self.friction,
            "joint-noise": self.joint_noise,
            "delay": self.delay,
            "sensor-noise": self.sensor_noise,
            "push": self.push,
        }
        return {k: v for k, v in names.items() if v}

    def default_name(self) -> str:
        parts = [f"{k}{v:g}" for k, v in self.used.items()] or ["nominal"]
        return "-".join([*parts, f"n{self.samples}", f"seed{self.seed}"])


@dataclass(frozen=True)
class Condition:
    """The perturbation of one sample (small and picklable: it travels to the workers)."""

    sample: int
    mass_scale: tuple[tuple[str, float], ...] = ()  # (link, factor), every link when --mass
    friction_scale: float = 1.0
    joint_noise: tuple[float, ...] = ()  # per robot joint, URDF order [rad]; () = none
    delay_steps: int = 0
    sensor_noise_rad: float = 0.0
    sensor_seed: int = 0
    push: Push | None = None

    @property
    def nominal(self) -> bool:
        return self == Condition(self.sample)

    def document(self, joint_names: Sequence[str]) -> dict[str, Any]:
        push = None
        if self.push is not None:
            push = {
                "link": self.push.link,
                "force_n": list(self.push.force),
                "start_s": self.push.start_s,
                "duration_s": self.push.duration_s,
            }
        return {
            "nominal": self.nominal,
            "mass_scale": dict(self.mass_scale),
            "friction_scale": self.friction_scale,
            "joint_noise_rad": dict(zip(joint_names, self.joint_noise)),
            "delay_steps": self.delay_steps,
            "sensor_noise_rad": self.sensor_noise_rad,
            "sensor_seed": self.sensor_seed if self.sensor_noise_rad else None,
            "push": push,
        }


def draw_conditions(
    options: RobustnessOptions, *, links: Sequence[str], joints: Sequence[str], duration: float
) -> list[Condition]:
    """``options.samples`` conditions, sample 0 nominal; each sample's perturbations from its own
    child of ``SeedSequence(options.seed)`` (:func:`draw_condition`)."""
    seqs = np.random.SeedSequence(options.seed).spawn(options.samples)
    return [Condition(0)] + [
        draw_condition(options, seqs[k], sample=k, links=links, joints=joints, duration=duration)
        for k in range(1, options.samples)
    ]


def draw_condition(
    options: RobustnessOptions,
    seq: np.random.SeedSequence,
    *,
    sample: int = 0,
    links: Sequence[str],
    joints: Sequence[str],
    duration: float,
) -> Condition:
    """One condition drawn from ``seq``: one stream per kind (mass, friction, joint noise, push,
    sensor noise), so that the draws of one kind do not depend on which others are on.
    (``options.samples`` and ``options.seed`` are not used: ``seq`` is the sample's seed.)"""
    mass_rng, friction_rng, joint_rng, push_rng, sensor_rng = (np.random.default_rng(s) for s in seq.spawn(5))
    c = Condition(sample, delay_steps=options.delay, sensor_noise_rad=options.sensor_noise)
    if options.mass:
        factors = 1.0 + options.mass * mass_rng.uniform(-1.0, 1.0, len(links))
        c = replace(c, mass_scale=tuple(zip(links, factors.tolist())))
    if options.friction:
        c = replace(c, friction_scale=float(1.0 + options.friction * friction_rng.uniform(-1.0, 1.0)))
    if options.joint_noise:
        c = replace(
            c, joint_noise=tuple(joint_rng.uniform(-options.joint_noise, options.joint_noise, len(joints)).tolist())
        )
    if options.push:
        angle = push_rng.uniform(0.0, 2.0 * math.pi)
        start = push_rng.uniform(0.0, max(0.0, duration - PUSH_DURATION_S))
        force = (options.push * math.cos(angle), options.push * math.sin(angle), 0.0)
        c = replace(c, push=Push(PUSH_LINK, force, float(start), PUSH_DURATION_S))
    if options.sensor_noise:
        c = replace(c, sensor_seed=int(sensor_rng.integers(2**63 - 1)))
    return c
