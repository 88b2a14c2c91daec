"""Built-in learners, registered through the same hook a plugin uses."""

from lccfw.core.plugins import hookimpl


@hookimpl
def lccfw_register_learners() -> dict[str, str]:
    return {
        "wp": "lccfw.learners.weight_perturbation:WeightPerturbation",
        "fd": "lccfw.learners.finite_differences:FiniteDifferences",
    }
