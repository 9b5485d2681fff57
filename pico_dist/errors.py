"""Command-line errors in one line: ``error: <file or argument>: <what is wrong>``, exit non-zero, no traceback.

Both entry points (``train.py`` and ``pico-dist``) run their work through `run_reporting_errors`. The Python
traceback is shown only with ``--debug`` or ``PICO_DEBUG=1``. Under ``accelerate launch`` / torchrun only the
main process of each machine (``LOCAL_RANK`` 0) prints the line, so an error every rank hits is printed once;
with debug, every rank prints its traceback. Every failing rank also writes the line to its torchrun error file
(``TORCHELASTIC_ERROR_FILE``), so the launcher's failure summary names it as the root cause, even when the
error is one rank's own or torchrun stopped the main process before it printed. A non-main rank waits
`NON_MAIN_GRACE_S` before it exits with its error, so that torchrun, which stops the job when the first rank exits,
does not cut short the main process's line.

Expected errors are those of bad input or environment: `OSError` (missing files, no network), `ValueError`
(``DataError``, ``ConfigError``, ``CheckpointError`` and the library's argument checks) and `KeyError`. Anything
else is a bug and keeps its traceback.

Exit codes: 1 bad input (a malformed or unsupported tracking URI included: `TrackingUriError`; credentials that
an MLflow server asks for and is not given or rejects: `TrackingAuthError`); 2 a usage error
(argparse) or, for ``train.py`` and the sweep scripts, a config error (``config error: …``); 3 the MLflow tracking
store that a valid URI names cannot be used (`TrackingUnavailable`: a server or database that does not answer within
5 s, a sqlite folder that is not writable, a store that does not exist where runs are read), checked before any work.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence

DEBUG_ENV = "PICO_DEBUG"

#: The exit code of `TrackingUnavailable`.
TRACKING_EXIT_CODE = 3


class TrackingUnavailable(RuntimeError):
    """The MLflow tracking store a valid URI names cannot be used: its server or database does not answer, its sqlite
    folder is not writable, or it does not exist where runs are read (raised before any work; exit code
    `TRACKING_EXIT_CODE`)."""


class TrackingUriError(ValueError):
    """A tracking URI that cannot name a store here: an unsupported scheme (MLflow 3's file store included), a relative
    sqlite path, a malformed URI. Bad input: exit code 1."""


class TrackingAuthError(TrackingUriError):
    """An MLflow server that does not let this environment's user in: a login it asks for and is not given (401,
    ``MLFLOW_TRACKING_USERNAME`` / ``MLFLOW_TRACKING_PASSWORD`` unset), credentials it rejects (401), or a user it
    does not let write (403). Bad input, as a `TrackingUriError`: exit code 1 (`pico_dist.tracking.auth`)."""


#: Exception types that are reported in one line (after the caller's own handlers).
USER_ERRORS: tuple[type[BaseException], ...] = (OSError, ValueError, KeyError)

#: (exception types, line prefix, exit code): ``(ConfigError, "config error", 2)`` prints ``config error: …``.
ErrorHandler = tuple[type[BaseException] | tuple[type[BaseException], ...], str, int]


def debug_requested(flag: bool = False) -> bool:
    """True when ``--debug`` was given or ``PICO_DEBUG`` is set to 1/true/yes/on."""
    return flag or os.environ.get(DEBUG_ENV, "").strip().lower() in {"1", "true", "yes", "on"}


def is_main_process() -> bool:
    """False only in a non-zero local rank of a torchrun / ``accelerate launch`` job (read from ``LOCAL_RANK``)."""
    rank = os.environ.get("LOCAL_RANK", "0").strip()
    return not rank.isdigit() or int(rank) == 0


def one_line(error: BaseException) -> str:
    """The error's message on one line (a KeyError's key without its quotes; the type name if there is none)."""
    if isinstance(error, KeyError) and len(error.args) == 1 and isinstance(error.args[0], str):
        text = error.args[0]
    else:
        text = str(error)
    parts = [line.strip() for line in text.splitlines() if line.strip()]
    return "; ".join(parts) if parts else type(error).__name__


def record_for_launcher(line: str, callstack: str | None = None) -> None:
    """Write ``line`` (and the traceback, if given) to this rank's torchrun error file, when there is one.

    torchrun's failure summary (printed by ``accelerate launch --multi_gpu``) then shows it under "Root Cause"
    instead of "To enable traceback see: …". Best effort: an unwritable file is ignored.
    """
    path = os.environ.get("TORCHELASTIC_ERROR_FILE")
    if not path:
        return
    data = {"message": line, "extraInfo": {"py_callstack": callstack or line, "timestamp": str(int(time.time()))}}
    try:
        with open(path, "w") as f:
            json.dump({"message": data}, f)
    except OSError:
        pass


#: Seconds a non-main rank waits before it exits with an expected error: an error every rank hits (a missing data
#: folder, found in a second by ``train.py``'s preflight) is then printed by the main process, not cut short by
#: torchrun stopping the job as soon as the first rank exits. A rank's own error ends the job this much later.
NON_MAIN_GRACE_S = 10.0


def run_reporting_errors(main: Callable[[], int], debug: bool, handlers: Sequence[ErrorHandler] = ()) -> int:
    """Run ``main()`` and return its exit code; an expected error becomes one line on stderr and a non-zero code.

    ``handlers`` are tried in order before the default ``(USER_ERRORS, "error", 1)``; an exception that none of
    them matches propagates with its traceback. With ``debug`` the traceback is printed too (every rank).
    """
    try:
        return main()
    except Exception as e:
        for types, prefix, code in (*handlers, (USER_ERRORS, "error", 1)):
            if isinstance(e, types):
                line = f"{prefix}: {one_line(e)}"
                callstack = traceback.format_exc() if debug else None
                if callstack:
                    print(callstack, file=sys.stderr, end="", flush=True)
                if is_main_process():
                    print(line, file=sys.stderr, flush=True)
                record_for_launcher(line, callstack)
                if not is_main_process():
                    time.sleep(NON_MAIN_GRACE_S)  # the main process prints an error every rank hits first
                return code
        raise
