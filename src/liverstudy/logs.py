"""Logging to the console and to a rule's log file, and progress lines with rate and ETA."""
from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

LOGGER_NAME = "liverstudy"


def setup_logging(log_file: str | Path | None = None, level: int = logging.INFO) -> logging.Logger:
    """Send the package's log to stderr and, if given, to ``log_file`` (appended)."""
    logger = logging.getLogger(LOGGER_NAME)
    logger.setLevel(level)
    for h in list(logger.handlers):
        logger.removeHandler(h)
        h.close()
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S")
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file is not None:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        handlers.append(LogFile(log_file))
    for h in handlers:
        h.setFormatter(fmt)
        logger.addHandler(h)
    logger.propagate = False
    root = logging.getLogger()
    if not any(isinstance(f, _QuietRoot) for f in root.filters):
        root.addFilter(_QuietRoot())    # setuptools' INFO lines from FFCx/cffi JIT compilation
    return logger


class LogFile(logging.FileHandler):
    """A log file whose write failures (a full disk) are kept, once, for the caller to report, not printed."""

    def __init__(self, path: str | Path):
        super().__init__(path)
        self.failure: str | None = None

    def handleError(self, record: logging.LogRecord) -> None:
        if self.failure is None:
            exc = sys.exc_info()[1]
            self.failure = f"cannot write log file {self.baseFilename}: {exc}"


def log_failure() -> str | None:
    """Why the log file of setup_logging could not be written, if it could not."""
    for h in logging.getLogger(LOGGER_NAME).handlers:
        if isinstance(h, LogFile) and h.failure:
            return h.failure
    return None


class _QuietRoot(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING


def get_logger(name: str) -> logging.Logger:
    """Logger for a module, below the package logger (``liverstudy.<step>``)."""
    return logging.getLogger(f"{LOGGER_NAME}.{name.removeprefix(LOGGER_NAME + '.')}")


class Progress:
    """Periodic progress lines ``label: i/n (x%), rate/s, ETA`` on a logger.

    Logs at most every ``interval`` seconds, and once at the end.
    """

    def __init__(self, label: str, total: int, logger: logging.Logger | None = None,
                 interval: float = 5.0, unit: str = "it"):
        self.label, self.total, self.unit = label, max(int(total), 1), unit
        self.logger = logger or get_logger("progress")
        self.interval = interval
        self.start = self._last = time.perf_counter()
        self.done = 0

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if now - self._last >= self.interval or self.done >= self.total:
            self._last = now
            self.logger.info(self.line(now))

    def line(self, now: float | None = None) -> str:
        elapsed = (now or time.perf_counter()) - self.start
        rate = self.done / elapsed if elapsed > 0 else float("inf")
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        return (f"{self.label}: {self.done}/{self.total} ({100 * self.done / self.total:.0f}%), "
                f"{rate:.3g} {self.unit}/s, elapsed {elapsed:.1f} s, ETA {eta:.1f} s")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None and self.done < self.total:
            self.logger.info(self.line())


def quiet_other_ranks(comm) -> None:
    """Only MPI rank 0 logs below ERROR (every rank computes the same warnings)."""
    if comm.rank != 0:
        logging.getLogger(LOGGER_NAME).setLevel(logging.ERROR)
