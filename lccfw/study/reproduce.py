"""``lccfw reproduce``: the paper's claims C1 to C5, measured over seeds on every engine.

It is a built-in study (:class:`lccfw.study.spec.Study`, run by :func:`lccfw.study.runner.run_study` like any
other): the default ``lccfw run`` config (stage 1 learns each joint's PID, stage 2 learns W, stage 2
stops at the goal), the grid ``backend.name`` x ``seed`` (seeds 0 to N-1), and every learned
controller evaluated on every engine (``lccfw evaluate``) with every episode simulated to its end
(``task.end_on_fall = false``: the back joint after a fall is part of Figure 6b). The report is
then built from the study directory alone (:func:`~lccfw.study.report.write_report`; ``lccfw reproduce --report``)::

    DIR/study.toml, DIR/runs/<cell>/, DIR/summary.*   as lccfw study writes them
    DIR/REPORT.md        each claim: the paper's statement, the criterion, the measured value and
                         verdict per engine and seed, the figures
    DIR/REPORT.html      the same, the figures embedded (base64 PNG)
    DIR/report.json      every claim's measured values and verdicts, for machines
    DIR/figures/*.png    the figures, redrawn like the paper's Figures 3 to 6

The claims and their criteria are :mod:`lccfw.study.claims`; the evidence read from the runs,
:mod:`lccfw.study.evidence`; the figures, :mod:`lccfw.study.figures`; the documents,
:mod:`lccfw.study.report`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from lccfw.core.config_load import parse_set
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry
from lccfw.study.spec import Study, _flatten, _nest, _toml

__all__ = ["DESCRIPTION", "EVALUATE_SET", "reproduce_study", "is_reproduce_study", "study_overrides"]

DESCRIPTION = "lccfw reproduce: the claims C1 to C5 of 'Collaborative control in a humanoid dynamic task'"
#: the overrides of every evaluation: simulated to the end of the episode, falls included
EVALUATE_SET = ("task.end_on_fall=false",)


# -- the study -------------------------------------------------------------------------------------
def reproduce_study(
    *,
    seeds: int = 5,
    backends: Sequence[str] | None = None,
    evaluate_on: Sequence[str] | None = None,
    overrides: Sequence[str] = (),
) -> Any:
    """The study ``lccfw reproduce`` runs: seeds 0 to ``seeds`` - 1 on each of ``backends``
    (default: every registered backend), each learned controller evaluated on the engines it
    learned on and on ``evaluate_on`` (default: every registered backend), with every evaluation's
    episodes simulated to the end. ``overrides`` (``key=value``) change every run's config: the
    report then says that it is not the paper's protocol."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise InvalidConfig(f"--seeds must be a whole number of seeds >= 1 (seeds 0 to N-1), got {seeds!r}")
    registry = get_registry()
    registered = sorted(registry.names("backend"))
    train = _names(backends, "--backends") or registered
    others = _names(evaluate_on, "--evaluate-on") or registered
    for name in (*train, *others):
        registry.get("backend", name)  # the registry's message, with did-you-mean
    base: dict[str, Any] = {}
    for item in overrides:
        keys, value = parse_set(item)
        key = ".".join(keys)
        if key == "seed" or key in ("backend", "backend.name"):
            what = "--seeds" if key == "seed" else "--backends"
            raise InvalidConfig(f"--set {item}: lccfw reproduce sets {key} itself; give {what} instead")
        if key == "execution" or key.startswith("execution."):
            raise InvalidConfig(
                f"--set {item}: how the runs are executed is given with --workers/--executor/--ray-address"
            )
        base[key] = value
    doc = {
        "study": {"description": DESCRIPTION},
        "base": _nest(base),
        "grid": {"backend.name": list(train), "seed": list(range(seeds))},
        "evaluate": {"backends": list(dict.fromkeys([*train, *others])), "set": list(EVALUATE_SET)},
    }
    return Study.from_document(doc, source="lccfw reproduce")


def _names(values: Sequence[str] | None, option: str) -> list[str]:
    """Backend names from a repeatable option whose values may also be comma-separated."""
    out: list[str] = []
    for value in values or ():
        for name in (v.strip() for v in value.split(",")):
            if not name:
                raise InvalidConfig(f"{option} has an empty backend name in '{value}'")
            if name in out:
                raise InvalidConfig(f"{option} names '{name}' twice")
            out.append(name)
    return out


def is_reproduce_study(study: Any) -> bool:
    return (
        study.description == DESCRIPTION
        and list(study.grid) == ["backend.name", "seed"]
        and study.evaluate_set == EVALUATE_SET
    )


def study_overrides(study: Any) -> list[str]:
    """The ``key=value`` overrides of the paper's protocol in a reproduce study's [base]."""
    return [f"{k}={_toml(v)}" for k, v in _flatten(study.base).items()]
