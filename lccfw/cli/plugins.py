"""``lccfw plugins``: every registered backend, controller and learner, and who provides it."""

from __future__ import annotations

import typer

from lccfw.cli._errors import reports_errors
from lccfw.core.plugins import get_registry


@reports_errors
def plugins() -> None:
    """List every registered name, its kind, the package providing it and where it lives.

    Lazy registrations are not imported, so listing never starts a simulator. Plugins that could
    not be loaded are listed after the table with the reason they were skipped.
    """
    registry = get_registry()
    rows = [("KIND", "NAME", "PACKAGE", "OBJECT")]
    rows += [(r.kind, r.name, r.package, r.reference) for r in registry.all()]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for row in rows:
        typer.echo("  ".join(cell.ljust(w) for cell, w in zip(row[:3], widths)) + "  " + row[3])
    if registry.skipped:
        typer.echo("")
        typer.echo("Skipped (none of their names is registered; every other plugin works):")
        for skip in registry.skipped:
            typer.echo(f"  {skip}")
