"""lccfw plugin: a PD layer 1 with a learned feed-forward on the gravity torque (``pdgrav``).

The family is registered lazily, so ``lccfw plugins`` does not import Pinocchio.
"""

import lccfw

__version__ = "0.1.0"


@lccfw.hookimpl
def lccfw_register_controllers() -> dict[str, str]:
    return {"pdgrav": "lccfw_pdgrav.layer:PDGravityLayer"}
