"""The core: what every other layer builds on, and nothing of lccfw's above it.

Errors (:mod:`.exceptions`), atomic writes (:mod:`.io`), run-directory locks (:mod:`.lock`),
data-only files (:mod:`.datafile`) and the records they hold (:mod:`.records`), the robot
description read from a robot folder (:mod:`.description`), the validated config
(:mod:`.config`), and the plugin machinery (:mod:`.hookspecs`, :mod:`.plugins`,
:mod:`.registry`), which names plugins by ``"module:Class"`` strings and imports them on first use.
No simulator is imported here.
"""

__version__ = "0.1.0"
