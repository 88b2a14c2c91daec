"""Checkpoints: the whole learning state of a run, saved after every learner iteration.

A run directory's ``checkpoint/`` folder holds::

    state.pkl        the state after the last complete iteration: stage, iteration, the learner
                     (its parameters, its own state and its random generator), the stopping
                     counters, the number of history rows and the config hash. Written atomically.
    history.log      the history rows, appended one iteration at a time; rows past the count in
                     state.pkl (an iteration cut short by a kill) are dropped on resume.
    stage-<k>.pkl    each finished learning stage (its selected parameters and recorded episode),
                     written once, atomically.

The history is an append-only log, not part of ``state.pkl``, so that a checkpoint costs the same
at iteration 10 and at iteration 10,000. The per-iteration writes survive the process being
killed at any instant (Ctrl-C, SIGKILL, a crash), but are not fsynced: after an operating-system
crash or power loss the last iterations may be gone, and a log and state that no longer match are
reported as such. An fsync costs 4 to 8 ms on these virtual disks, several per cent of a MuJoCo
iteration; finished stages are fsynced. Everything is pickled: learners (including plugin
learners) must be picklable, which ``lccfw.testing`` checks. A checkpoint is for resuming the
same run with the same lccfw; it is not an archive format (``history.csv`` and ``result.json``
are). The folder is removed once ``result.json`` is written.
"""

from __future__ import annotations

import pickle
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lccfw.exceptions import CheckpointError
from lccfw.io import atomic_write_bytes

if TYPE_CHECKING:
    from lccfw.episode import EpisodeResult
    from lccfw.learner import Learner
    from lccfw.protocol import Evaluation, StageResult

__all__ = ["Checkpoint", "RunState", "CHECKPOINT_DIR"]

CHECKPOINT_DIR = "checkpoint"
FORMAT = 1


@dataclass
class RunState:
    """Where a run is: everything needed to continue it exactly."""

    config_hash: str
    stage_index: int = 0  # index into the protocol's list of learning stages
    learner: Learner | None = None  # None: the stage has not started
    iteration: int = 0  # iterations of the current stage completed
    stage_evaluations: int = 0
    initial_cost: float | None = None
    best_cost: float = float("inf")
    stalled: int = 0  # iterations since the stage's best cost last improved
    stop_reason: str | None = None  # set once the stage has decided to stop (before its selected episode)
    history_rows: int = 0
    history_bytes: int = 0
    wall_time_s: float = 0.0
    #: results of the iteration being evaluated when the run stopped (job index -> result), with
    #: the candidates they belong to; reused on resume if the learner asks for the same ones
    partial: dict[int, EpisodeResult] = field(default_factory=dict)
    partial_candidates: list[Any] = field(default_factory=list)


class Checkpoint:
    """The ``checkpoint/`` folder of one run directory."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.dir = self.run_dir / CHECKPOINT_DIR
        self._log: Any = None
        self.saved_rows = 0  #: history rows of the last state saved or loaded

    # -- writing ------------------------------------------------------------------------------
    def create(self) -> None:
        self.dir.mkdir(exist_ok=False)
        (self.dir / "history.log").touch()

    def append_history(self, rows: list[Evaluation]) -> int:
        """Append rows; return the log's size in bytes after them."""
        if self._log is None:
            self._log = open(self.dir / "history.log", "ab")  # noqa: SIM115 - kept open for the run
        self._log.write(pickle.dumps(rows, protocol=pickle.HIGHEST_PROTOCOL))
        self._log.flush()  # in the kernel: survives this process being killed
        return self._log.tell()

    def save_state(self, state: RunState) -> None:
        doc = pickle.dumps({"format": FORMAT, "state": state}, protocol=pickle.HIGHEST_PROTOCOL)
        atomic_write_bytes(self.dir / "state.pkl", doc, durable=False)
        self.saved_rows = state.history_rows

    def save_stage(self, index: int, result: StageResult) -> None:
        atomic_write_bytes(self.dir / f"stage-{index}.pkl", pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def remove(self) -> None:
        self.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    # -- reading ------------------------------------------------------------------------------
    def exists(self) -> bool:
        return (self.dir / "state.pkl").is_file()

    def read_state(self) -> RunState:
        """The saved state (its format checked; :meth:`load` also checks the config and log)."""
        try:
            doc = pickle.loads((self.dir / "state.pkl").read_bytes())
        except FileNotFoundError:
            raise CheckpointError(f"'{self.run_dir}' has no checkpoint ({self.dir / 'state.pkl'} is missing)") from None
        except Exception as exc:
            raise CheckpointError(f"the checkpoint in '{self.dir}' cannot be read: {type(exc).__name__}: {exc}") from None
        found = doc.get("format") if isinstance(doc, dict) else None
        if found != FORMAT:
            raise CheckpointError(f"the checkpoint in '{self.dir}' has format {found!r}; this lccfw reads format {FORMAT}")
        return doc["state"]

    def load(self, config_hash: str) -> tuple[RunState, list[Evaluation], list[StageResult]]:
        """The saved state, its history rows and finished stages; the log is cut back to the state."""
        state = self.read_state()
        if state.config_hash != config_hash:
            raise CheckpointError(
                f"'{self.run_dir / 'config.toml'}' is not the config the run started with "
                f"(config hash {config_hash[:12]}, checkpoint {state.config_hash[:12]}); "
                "restore it, or start a new run with --config"
            )
        log = self.dir / "history.log"
        with open(log, "r+b") as f:
            f.truncate(state.history_bytes)  # drop an iteration cut short after its rows were written
            f.seek(0)
            history: list[Evaluation] = []
            while f.tell() < state.history_bytes:
                history.extend(pickle.load(f))
        if len(history) != state.history_rows:
            raise CheckpointError(f"the history log in '{self.dir}' has {len(history)} rows, the state expects {state.history_rows}")
        stages = []
        for k in range(state.stage_index):
            try:
                stages.append(pickle.loads((self.dir / f"stage-{k}.pkl").read_bytes()))
            except FileNotFoundError:
                raise CheckpointError(f"the checkpoint in '{self.dir}' lacks finished stage {k} (stage-{k}.pkl)") from None
        self.saved_rows = state.history_rows
        return state, history, stages
