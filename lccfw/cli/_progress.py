"""The live progress displays of ``lccfw run`` and ``lccfw study`` (rich, on stderr, only when stderr is a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lccfw.learning.runner import StageProgress
    from lccfw.study.runner import StudyStatus

__all__ = ["LiveProgress", "StudyLiveProgress", "wants_live_display", "format_progress", "format_study_status"]


def wants_live_display(quiet: bool) -> bool:
    """A live display replaces the progress lines when stderr is a terminal and not ``--quiet``."""
    return not quiet and sys.stderr.isatty()


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def format_progress(p: StageProgress, *, stop_on_goal: bool) -> str:
    """One line: stage, evaluations done and budget, best J with its time on one leg, elapsed, ETA."""
    done = p.evaluations
    rate = p.stage_elapsed_s / done if done else 0.0
    left = max(0, p.budget - done) * rate
    # stage 2 stops at the goal: the budget's end is the latest it can finish
    eta = f"ETA {'<= ' if stop_on_goal and p.label.startswith('stage 2') else ''}{_clock(left)}"
    goal = "  held goal reached" if p.goal else ""
    return (
        f"{p.label} [{p.stage_index + 1}/{p.stages}]  {done}/{p.budget} evaluations  best J {p.best_cost:.2f} "
        f"(on one leg {p.best_one_leg_s:.2f} s){goal}  elapsed {_clock(p.elapsed_s)}  {eta}"
    )


class LiveProgress:
    """A rich live line on stderr, redrawn after each learner iteration; messages print above it."""

    def __init__(self, *, stop_on_goal: bool) -> None:
        from rich.console import Console
        from rich.live import Live
        from rich.text import Text

        self._text = Text
        self._stop_on_goal = stop_on_goal
        self._console = Console(stderr=True)
        self._live = Live(Text(""), console=self._console, refresh_per_second=4, transient=True)
        self._started = time.perf_counter()

    def __enter__(self) -> LiveProgress:
        self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.stop()

    def __call__(self, p: StageProgress) -> None:
        self._live.update(self._text(format_progress(p, stop_on_goal=self._stop_on_goal)))

    def message(self, text: str) -> None:
        self._console.print(f"[{time.perf_counter() - self._started:7.1f} s] {text}", markup=False, highlight=False)


def format_study_status(s: StudyStatus) -> str:
    """One line: cells finished, failed, running and pending, elapsed and ETA."""
    eta = "ETA ?" if s.eta_s is None else f"ETA ~{_clock(s.eta_s)}"
    busy = f", {s.busy} run by another process" if s.busy else ""
    return (
        f"study: {s.finished}/{s.total} finished, {s.failed} failed, {len(s.running)} running, {s.pending} pending{busy}  "
        f"elapsed {_clock(s.elapsed_s)}  {eta}"
    )


class StudyLiveProgress:
    """The live display of ``lccfw study`` on stderr: the study's line, then one per running
    cell with its stage and evaluations; messages print above it."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.live import Live
        from rich.text import Text

        self._text = Text
        self._console = Console(stderr=True)
        self._live = Live(Text(""), console=self._console, refresh_per_second=4, transient=True)
        self._started = time.perf_counter()

    def __enter__(self) -> StudyLiveProgress:
        self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.stop()

    def __call__(self, s: StudyStatus) -> None:
        lines = [format_study_status(s)]
        for name, cell in s.running.items():
            lines.append(
                f"  {name}: {'starting' if cell.stage is None else format_progress(cell.stage, stop_on_goal=cell.stop_on_goal)}"
            )
        self._live.update(self._text("\n".join(lines)))

    def message(self, text: str) -> None:
        self._console.print(f"[{time.perf_counter() - self._started:7.1f} s] {text}", markup=False, highlight=False)
