"""Gymnasium environments of lccfw (optional extra: ``pip install 'lccfw[gym]'``).

Importing this package registers the environments with Gymnasium::

    import gymnasium as gym
    import lccfw.gym  # noqa: F401  (registers lccfw/OneLegEquilibrium-v0)

    env = gym.make("lccfw/OneLegEquilibrium-v0", backend="mujoco")

or, without the import, ``gym.make("lccfw.gym:lccfw/OneLegEquilibrium-v0")``. (Gymnasium 1.x
has no entry-point discovery of third-party environments: a module has to be imported.)
"""

from __future__ import annotations

from lccfw.core.exceptions import PluginImportError

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise PluginImportError(
        "lccfw.gym needs gymnasium, which is not installed. Install it with: pip install 'lccfw[gym]'"
    ) from exc

__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "OneLegEquilibriumEnv", "LCCPolicy"]

#: every environment id this package registers
ENV_IDS = ("lccfw/OneLegEquilibrium-v0",)

#: steps of the default task and its hold (12 s and 10 s at 32 ms: 375 + 313): the TimeLimit
#: ``gym.make`` applies. The env truncates itself after ``task.duration``, or after the hold that
#: follows a goal at rest at T; for a longer task pass ``max_episode_steps`` to ``gym.make``.
MAX_EPISODE_STEPS = 375 + 313

if ENV_IDS[0] not in gymnasium.registry:
    gymnasium.register(
        id=ENV_IDS[0], entry_point="lccfw.gym.env:OneLegEquilibriumEnv", max_episode_steps=MAX_EPISODE_STEPS
    )


def __getattr__(name: str):  # the classes import Pinocchio; load them on first use
    if name == "OneLegEquilibriumEnv":
        from lccfw.gym.env import OneLegEquilibriumEnv

        return OneLegEquilibriumEnv
    if name == "LCCPolicy":
        from lccfw.gym.policy import LCCPolicy

        return LCCPolicy
    raise AttributeError(f"module 'lccfw.gym' has no attribute '{name}'")
