"""One writer per run directory: an advisory lock on ``RUN_DIR/.lccfw.lock``.

``lccfw run`` and ``lccfw run --resume`` hold it for as long as they may write the directory. The
lock is the kernel's (``fcntl.flock``): it is released when its holder exits however it exits
(SIGKILL included), so a killed run never leaves a stale lock; the file itself, holding the
holder's pid, is removed by a holder that ends normally. A second process gets a
:class:`~lccfw.core.exceptions.RunDirectoryError` naming the holder's pid. (On a system without
``fcntl`` the lock is not enforced.)
"""

from __future__ import annotations

import os
from pathlib import Path

from lccfw.core.exceptions import RunDirectoryError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]

__all__ = ["RunDirectoryLock", "LOCK_FILE"]

LOCK_FILE = ".lccfw.lock"


class RunDirectoryLock:
    """The lock of one run directory; :meth:`acquire` it, :meth:`release` it (idempotent)."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> RunDirectoryLock:
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as exc:
                raise RunDirectoryError(f"cannot lock run directory '{self.run_dir}': {exc.strerror}") from None
            if fcntl is None:
                break
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                raise RunDirectoryError(
                    f"run directory '{self.run_dir}' is being written by another lccfw process (pid {holder}); "
                    "wait for it to end or stop it, then try again"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed the file after we opened it: lock the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunDirectoryLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
