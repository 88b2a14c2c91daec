"""Checkpoints: the whole learning state of a run, saved after every learner iteration.

A run directory's ``checkpoint/`` folder holds data only (JSON and ``.npz``, see
:mod:`lccfw.core.datafile`; never a pickle, so that resuming a run directory from anyone never runs
code from it)::

    state.json       the state after the last complete iteration: stage, iteration, the learner's
                     :meth:`~lccfw.learners.base.Learner.state_dict` (its parameters, its own state and
                     its random generator's state), the stopping counters, the number of history
                     rows and the hashes of the config, the robot files and the history log.
                     Written atomically.
    history.log      the history rows, one JSON line per iteration, appended; rows past the count
                     in state.json (an iteration cut short by a kill) are dropped on resume.
    stage-<k>.json   each finished learning stage (its selected parameters and recorded episode),
    stage-<k>.npz    the episode's arrays beside it; written once, atomically, the .npz first.

Every file carries a format version and a content hash (the log's hash is in state.json): a
truncated, zeroed or edited piece is reported as damaged, never half-read.

The history is an append-only log, not part of ``state.json``, so that a checkpoint costs the same
at iteration 10 and at iteration 10,000. The per-iteration writes survive the process being
killed at any instant (Ctrl-C, SIGKILL, a crash), but are not fsynced: after an operating-system
crash or power loss the last iterations may be gone, and a log and state that no longer match are
reported as such. An fsync costs 4 to 8 ms on these virtual disks, several per cent of a MuJoCo
iteration; finished stages are fsynced. A checkpoint is for resuming the same run with the same
lccfw; it is not an archive format (``history.csv`` and ``result.json`` are). The folder is
removed once ``result.json`` is written.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lccfw.core.datafile import DataError, decode_document, encode_document, from_data, to_data
from lccfw.core.exceptions import CheckpointError
from lccfw.core.io import atomic_write_bytes
from lccfw.core.records import EpisodeResult, Evaluation, StageResult

if TYPE_CHECKING:
    from lccfw.learners.base import Learner

__all__ = ["Checkpoint", "RunState", "SavedLearner", "CHECKPOINT_DIR", "STATE_FILE"]

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.json"
_STATE_KIND = "checkpoint-state"
_STAGE_KIND = "checkpoint-stage"


@dataclass(frozen=True)
class SavedLearner:
    """A learner's :meth:`~lccfw.learners.base.Learner.state_dict` as read from a checkpoint; the runner
    builds the learner again and loads it."""

    state: dict[str, Any]

    @property
    def iteration(self) -> int:
        return int(self.state["iteration"])


@dataclass
class RunState:
    """Where a run is: everything needed to continue it exactly."""

    config_hash: str
    stage_index: int = 0  # index into the protocol's list of learning stages
    learner: Learner | SavedLearner | None = None  # None: the stage has not started
    iteration: int = 0  # iterations of the current stage completed
    stage_evaluations: int = 0
    initial_cost: float | None = None
    best_cost: float = float("inf")
    stalled: int = 0  # iterations since the stage's best cost last improved
    stop_reason: str | None = None  # set once the stage has decided to stop (before its selected episode)
    history_rows: int = 0
    history_bytes: int = 0
    history_sha256: str = hashlib.sha256(b"").hexdigest()  # of the log's first history_bytes
    robot_hash: str = ""  # of the robot's files ("" : not checked)
    wall_time_s: float = 0.0
    #: results of the iteration being evaluated when the run stopped (job index -> result), with
    #: the candidates they belong to; reused on resume if the learner asks for the same ones
    partial: dict[int, EpisodeResult] = field(default_factory=dict)
    partial_candidates: list[Any] = field(default_factory=list)


_TYPES: dict[str, tuple[type, ...]] = {
    "config_hash": (str,),
    "stage_index": (int,),
    "iteration": (int,),
    "stage_evaluations": (int,),
    "initial_cost": (float, int, type(None)),
    "best_cost": (float, int),
    "stalled": (int,),
    "stop_reason": (str, type(None)),
    "history_rows": (int,),
    "history_bytes": (int,),
    "history_sha256": (str,),
    "robot_hash": (str,),
    "wall_time_s": (float, int),
}


def _state_tree(state: RunState) -> dict[str, Any]:
    learner = state.learner
    doc: dict[str, Any] = {name: getattr(state, name) for name in _TYPES}
    doc["learner"] = (
        None if learner is None else (learner.state if isinstance(learner, SavedLearner) else learner.state_dict())
    )
    doc["partial"] = [[k, r] for k, r in sorted(state.partial.items())]
    doc["partial_candidates"] = list(state.partial_candidates)
    return doc


def _state_from_tree(doc: Any) -> RunState:
    expected = set(_TYPES) | {"learner", "partial", "partial_candidates"}
    if not isinstance(doc, dict) or set(doc) != expected:
        keys = sorted(doc) if isinstance(doc, dict) else type(doc).__name__
        raise DataError(f"it has keys {keys}, not those of a run state")
    for name, types in _TYPES.items():
        value = doc[name]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise DataError(f"'{name}' is {value!r}")
        if isinstance(value, int) and not isinstance(value, bool) and int in types and value < 0:
            raise DataError(f"'{name}' is negative ({value})")
    learner = doc["learner"]
    if learner is not None and not (isinstance(learner, dict) and isinstance(learner.get("iteration"), int)):
        raise DataError("'learner' is not a learner state")
    partial = doc["partial"]
    if not isinstance(partial, list) or not all(
        isinstance(p, list) and len(p) == 2 and isinstance(p[0], int) and isinstance(p[1], EpisodeResult)
        for p in partial
    ):
        raise DataError("'partial' is not a list of (index, episode result)")
    values = {name: doc[name] for name in _TYPES}
    values["initial_cost"] = None if values["initial_cost"] is None else float(values["initial_cost"])
    values["best_cost"] = float(values["best_cost"])
    values["wall_time_s"] = float(values["wall_time_s"])
    return RunState(
        **values,
        learner=None if learner is None else SavedLearner(learner),
        partial={k: r for k, r in partial},
        partial_candidates=list(doc["partial_candidates"]),
    )


class Checkpoint:
    """The ``checkpoint/`` folder of one run directory."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.dir = self.run_dir / CHECKPOINT_DIR
        self._log: Any = None
        self._log_hash = hashlib.sha256()
        self.saved_rows = 0  #: history rows of the last state saved or loaded

    # -- writing ------------------------------------------------------------------------------
    def create(self) -> None:
        self.dir.mkdir(exist_ok=False)
        (self.dir / "history.log").touch()
        self._log_hash = hashlib.sha256()

    def append_history(self, rows: list[Evaluation]) -> int:
        """Append rows; return the log's size in bytes after them (:attr:`history_sha256`: its hash)."""
        if self._log is None:
            self._log = open(self.dir / "history.log", "ab")  # noqa: SIM115 - kept open for the run
        line = json.dumps(to_data(rows), allow_nan=False, separators=(",", ":")).encode() + b"\n"
        self._log.write(line)
        self._log.flush()  # in the kernel: survives this process being killed
        self._log_hash.update(line)
        return self._log.tell()

    @property
    def history_sha256(self) -> str:
        """SHA-256 of the history log as appended so far."""
        return self._log_hash.hexdigest()

    def save_state(self, state: RunState) -> None:
        data, _ = encode_document(_STATE_KIND, _state_tree(state))
        atomic_write_bytes(self.dir / STATE_FILE, data, durable=False)
        self.saved_rows = state.history_rows

    def save_stage(self, index: int, result: StageResult) -> None:
        data, npz = encode_document(_STAGE_KIND, result, with_npz=True)
        assert npz is not None
        atomic_write_bytes(self.dir / f"stage-{index}.npz", npz)
        atomic_write_bytes(self.dir / f"stage-{index}.json", data)

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def remove(self) -> None:
        self.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    # -- reading ------------------------------------------------------------------------------
    def exists(self) -> bool:
        return (self.dir / STATE_FILE).is_file()

    def _read(self, name: str) -> bytes:
        path = self.dir / name
        try:
            return path.read_bytes()
        except OSError as exc:
            raise CheckpointError(
                f"the checkpoint in '{self.dir}' cannot be read: {name}: {exc.strerror or exc}"
            ) from None

    def read_state(self) -> RunState:
        """The saved state (its format and hash checked; :meth:`load` also checks the config and log)."""
        if not (self.dir / STATE_FILE).is_file():
            if (self.dir / "state.pkl").exists():
                raise CheckpointError(
                    f"the checkpoint in '{self.dir}' is a pickle (state.pkl) of an older lccfw; it is not read, since "
                    "loading a pickle can run code: start the run again"
                )
            raise CheckpointError(f"'{self.run_dir}' has no checkpoint ({self.dir / STATE_FILE} is missing)")
        try:
            return _state_from_tree(decode_document(self._read(STATE_FILE), _STATE_KIND))
        except DataError as exc:
            raise CheckpointError(f"the checkpoint in '{self.dir}' is damaged: {STATE_FILE}: {exc}") from None

    def load(
        self, config_hash: str, robot_hash: str | None = None
    ) -> tuple[RunState, list[Evaluation], list[StageResult]]:
        """The saved state, its history rows and finished stages; the log is cut back to the state.

        ``robot_hash`` (of the robot's files) is checked against the one the run started with."""
        state, history, stages, prefix = self._read_all(config_hash, robot_hash)
        with open(self.dir / "history.log", "r+b") as f:
            f.truncate(state.history_bytes)  # drop an iteration cut short after its rows were written
        self._log_hash = hashlib.sha256(prefix)
        self.saved_rows = state.history_rows
        return state, history, stages

    def verify(self, config_hash: str, robot_hash: str | None = None) -> RunState:
        """Every check of :meth:`load`, changing nothing (before a resumed run says it resumes)."""
        return self._read_all(config_hash, robot_hash)[0]

    def _read_all(
        self, config_hash: str, robot_hash: str | None
    ) -> tuple[RunState, list[Evaluation], list[StageResult], bytes]:
        state = self.read_state()
        if state.config_hash != config_hash:
            raise CheckpointError(
                f"'{self.run_dir / 'config.toml'}' is not the config the run started with "
                f"(config hash {config_hash[:12]}, checkpoint {state.config_hash[:12]}); "
                "restore it, or start a new run with --config. The hash covers every resolved default too: "
                "an lccfw with options the run's did not have (a newer version) counts as a change, so resume "
                "with the lccfw that started the run"
            )
        if robot_hash is not None and state.robot_hash and state.robot_hash != robot_hash:
            raise CheckpointError(
                f"the robot files changed since the run in '{self.run_dir}' started (robot hash {robot_hash[:12]}, "
                f"checkpoint {state.robot_hash[:12]}); restore them, or start a new run"
            )
        log = self.dir / "history.log"
        try:
            size = log.stat().st_size
        except OSError as exc:
            raise CheckpointError(
                f"the checkpoint in '{self.dir}' cannot be read: history.log: {exc.strerror or exc}"
            ) from None
        if size < state.history_bytes:
            raise CheckpointError(
                f"the checkpoint in '{self.dir}' is damaged: history.log has {size} bytes, the state expects at least "
                f"{state.history_bytes} (the log was truncated)"
            )
        with open(log, "rb") as f:
            prefix = f.read(state.history_bytes)
        if hashlib.sha256(prefix).hexdigest() != state.history_sha256:
            raise CheckpointError(
                f"the checkpoint in '{self.dir}' is damaged: history.log does not match its hash in {STATE_FILE}"
            )
        history: list[Evaluation] = []
        try:
            for line in prefix.splitlines():
                rows = from_data(json.loads(line))
                if not isinstance(rows, list) or not all(isinstance(r, Evaluation) for r in rows):
                    raise DataError("a line is not a list of history rows")
                history.extend(rows)
        except (DataError, ValueError, RecursionError) as exc:
            raise CheckpointError(f"the checkpoint in '{self.dir}' is damaged: history.log: {exc}") from None
        if len(history) != state.history_rows:
            raise CheckpointError(
                f"the history log in '{self.dir}' has {len(history)} rows, the state expects {state.history_rows}"
            )
        stages = []
        for k in range(state.stage_index):
            name = f"stage-{k}.json"
            if not (self.dir / name).is_file():
                raise CheckpointError(f"the checkpoint in '{self.dir}' lacks finished stage {k} ({name})")
            try:
                stage = decode_document(self._read(name), _STAGE_KIND, npz=self._read(f"stage-{k}.npz"))
                if not isinstance(stage, StageResult):
                    raise DataError("it does not hold a stage result")
            except DataError as exc:
                raise CheckpointError(f"the checkpoint in '{self.dir}' is damaged: {name}: {exc}") from None
            stages.append(stage)
        return state, history, stages, prefix
