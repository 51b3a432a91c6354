"""What ``mtc_sac.py`` shows on the console, kept in the run folder's ``mtc_sac.log``."""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tqdm import tqdm

from torchrl_mtc.recipes.run_config import CONFIG_ERROR_STATUS

LOG_FILE = "mtc_sac.log"
log = logging.getLogger("mtc_sac")


class _ConsoleHandler(logging.StreamHandler):
    """A stream handler that writes around tqdm's progress bar (``tqdm.write``)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=self.stream)
            self.flush()
        except Exception:
            self.handleError(record)


@contextmanager
def run_log(run_dir: Path) -> Iterator[None]:
    """Inside, log records (``log``'s lines, Python's warnings, other libraries' records of level
    INFO and above) go to the console as they are, information on stdout and warnings and errors
    on stderr, and with their time and level to ``run_dir/mtc_sac.log``, appended: each resume
    adds its lines to the run's. The root logger's handlers and level are restored on leaving."""
    to_file = logging.FileHandler(run_dir / LOG_FILE, encoding="utf-8")
    to_file.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    to_stdout = _ConsoleHandler(sys.stdout)
    to_stdout.addFilter(lambda record: record.levelno < logging.WARNING)
    to_stderr = _ConsoleHandler(sys.stderr)
    to_stderr.setLevel(logging.WARNING)
    root = logging.getLogger()
    handlers, level = root.handlers, root.level
    root.handlers, root.level = [to_stdout, to_stderr, to_file], logging.INFO
    log.setLevel(logging.INFO)
    logging.captureWarnings(True)
    try:
        yield
    finally:
        logging.captureWarnings(False)
        root.handlers, root.level = handlers, level
        to_file.close()


@contextmanager
def run_errors() -> Iterator[None]:
    """Logs the error that ends a run, on the console and in ``mtc_sac.log``: a ``ValueError``
    (a value that does not fit the run folder) as its one line, with exit status 2, any other
    error with its traceback, with status 1. With ``HYDRA_FULL_ERROR=1`` it propagates."""
    try:
        yield
    except ValueError as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        log.error(str(error))
        raise SystemExit(CONFIG_ERROR_STATUS) from None
    except Exception as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        log.exception(f"the run stopped on {type(error).__name__}")
        raise SystemExit(1) from None
