"""lccfw plugin: CMA-ES (pycma) as the learner ``cma``. Registered lazily: listing does not import cma."""

import lccfw

__version__ = "0.1.0"


@lccfw.hookimpl
def lccfw_register_learners() -> dict[str, str]:
    return {"cma": "lccfw_cma.learner:CMAES"}
