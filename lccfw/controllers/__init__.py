"""Built-in controller layer families, registered through the same hook a plugin uses."""

from lccfw.core.plugins import hookimpl


@hookimpl
def lccfw_register_controllers() -> dict[str, str]:
    return {
        "pid": "lccfw.controllers.pid:PIDLayer",
        "linear": "lccfw.controllers.linear:LinearLayer",
        "mlp": "lccfw.controllers.mlp:MLPLayer",
    }
