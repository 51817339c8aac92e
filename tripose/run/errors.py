"""A failed command says why in one line, and a failed training leaves no empty run folder behind.

Every command (``tripose-train``, ``-preview``, ``-evaluate``, ``-diagnose``) ends an error with
one line on stderr, ``<prog>: <what went wrong>``, exit status 1 (130 for Ctrl-C: ``<prog>:
interrupted``), instead of Hydra's "Error executing job" and a stack. The traceback is there on
request: ``--verbose`` on the command line, ``TRIPOSE_VERBOSE=1`` or Hydra's own
``HYDRA_FULL_ERROR=1``.

A training that fails leaves its run folder as follows (:func:`settle_failed_run`): a new run's
folder that holds no checkpoint is removed (otherwise "the latest run" is mostly one that cannot
be evaluated); one that holds a checkpoint (Ctrl-C after an epoch) is kept and gets a ``FAILED``
file with the error line, which :func:`warn_if_failed` reports whenever the run's checkpoint is
looked up (``tripose-evaluate``, ``Predictor.from_run``).

Nothing here imports torch, Hydra or the rest of tripose at import time: the run-folder lookup
(:mod:`tripose.run.folders`) imports this module.
"""
from __future__ import annotations

import os
import shutil
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

#: The command-line flag that keeps tracebacks; taken off ``sys.argv`` before Hydra parses it.
VERBOSE_FLAG = "--verbose"
#: What an unexpected error's line adds (a user error's message says all there is).
HINT = "(--verbose or HYDRA_FULL_ERROR=1 for the traceback)"
#: The marker a failed run that kept its checkpoint carries; it holds the error line.
FAILED = "FAILED"
#: Exit status of an interrupted command, as a shell reports a SIGINT.
INTERRUPTED_STATUS = 130

#: Errors whose message is the whole story: a bad config value or run folder (ConfigError and
#: RunDirError are ValueErrors), a missing or unwritable file. No type name, no hint.
USER_ERRORS = (ValueError, FileNotFoundError, PermissionError)


class UnfinishedRunWarning(UserWarning):
    """A run's checkpoint is used, but the run did not finish (it carries a ``FAILED`` marker)."""


class _Reported(SystemExit):
    """An exit whose line is already on stderr: outer handlers let it pass as it is."""


def verbose() -> bool:
    """Whether errors keep their traceback: ``TRIPOSE_VERBOSE=1`` (set by ``--verbose``), else
    ``HYDRA_FULL_ERROR=1``.

    ``TRIPOSE_VERBOSE`` wins when set, either way: :func:`hydra_raises` sets ``HYDRA_FULL_ERROR=1``
    itself (with ``TRIPOSE_VERBOSE=0``) so that Hydra hands its errors on instead of printing them.
    """
    own = os.environ.get("TRIPOSE_VERBOSE")
    if own is not None:
        return own == "1"
    return os.environ.get("HYDRA_FULL_ERROR") == "1"


def take_verbose_flag(argv: list[str] | None = None) -> bool:
    """Removes ``--verbose`` from ``argv`` (default ``sys.argv``, in place; Hydra and the run
    commands would refuse it) and sets ``TRIPOSE_VERBOSE=1`` for it (child processes, such as DDP
    ranks started again from ``sys.argv``, inherit it). Returns :func:`verbose`."""
    argv = sys.argv if argv is None else argv
    if VERBOSE_FLAG in argv[1:]:
        argv[1:] = [a for a in argv[1:] if a != VERBOSE_FLAG]
        os.environ["TRIPOSE_VERBOSE"] = "1"
    return verbose()


def _one_line(text: str) -> str:
    return " ".join(line.strip() for line in text.splitlines() if line.strip())


def describe(exc: BaseException) -> tuple[str, bool]:
    """The error's message on one line, and whether it is a user error (:data:`USER_ERRORS`,
    Ctrl-C) rather than a fault that needs its traceback: ``("data.batch_size must be >= 1, got
    0", True)``, ``("RuntimeError: boom", False)``, ``("interrupted", True)``."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", True
    cause = exc.__cause__
    if type(exc).__name__ == "InstantiationException" and isinstance(cause, Exception):
        # Hydra wraps what a constructor raised ("Error in call to target ..."): the cause is the news.
        msg, known = describe(cause)
        key = next((line.split(":", 1)[1].strip() for line in str(exc).splitlines() if line.startswith("full_key:")), "")
        return (f"{msg} (instantiating {key})" if key else msg), known
    msg = _one_line(str(exc))
    if isinstance(exc, USER_ERRORS):
        return msg or type(exc).__name__, True
    return (f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__), False


def error_line(prog: str, exc: BaseException, note: str = "") -> str:
    """``<prog>: <message><note>``, the hint to ``--verbose`` after an unexpected error's."""
    msg, known = describe(exc)
    return f"{prog}: {msg}{note}" + ("" if known else f"  {HINT}")


# A SIGINT is noted where Lightning turns it into sys.exit(1) (after its graceful shutdown): that
# exit is then reported as an interruption, not as a failure of its own.
_sigint_seen = False


def _on_sigint(signum, frame) -> None:
    global _sigint_seen
    _sigint_seen = True
    raise KeyboardInterrupt


@contextmanager
def _noting_sigint() -> Iterator[None]:
    global _sigint_seen
    ours = threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if ours:
        _sigint_seen = False
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        if ours and signal.getsignal(signal.SIGINT) in (_on_sigint, signal.SIG_IGN):
            signal.signal(signal.SIGINT, signal.default_int_handler)


def _failed(exc: BaseException) -> bool:
    """Whether ``exc`` ends the command unsuccessfully (a SystemExit of status 0 does not)."""
    return not (isinstance(exc, SystemExit) and exc.code in (None, 0))


def _interrupted(exc: BaseException) -> bool:
    return isinstance(exc, KeyboardInterrupt) or (isinstance(exc, SystemExit) and not isinstance(exc, _Reported)
                                                   and isinstance(exc.code, int) and _sigint_seen)


@contextmanager
def one_line_errors(prog: str, on_failure: Callable[[str], str] | None = None, keep_exceptions: bool = False) -> Iterator[None]:
    """Turns an error in the block into one line on stderr and exit status 1 (``<prog>:
    interrupted`` and 130 for Ctrl-C), unless :func:`verbose`, when it is raised on.

    An exit the block raises itself passes: one of status 0, or one with its message
    (``SystemExit("tripose.x: ...")``, which gets ``on_failure``'s note).

    Args:
        prog: the command's name, the line's first word.
        on_failure: called with the error's message on any failure (verbose too) before the line is
            written; returns a note for the line (e.g. `` (run folder X removed: ...)``).
        keep_exceptions: an error's line is written, then the error is raised on as it is (Hydra's
            multirun records a failed job and goes on with the next); Ctrl-C still exits.
    """
    with _noting_sigint():
        try:
            yield
        except BaseException as e:
            if isinstance(e, _Reported) or not _failed(e):
                raise
            interrupted = _interrupted(e)
            if isinstance(e, SystemExit) and not interrupted:
                # Its own message, or a status after the error was printed (Hydra, verbose).
                note = on_failure(str(e.code)) if on_failure is not None else ""
                if not note:
                    raise
                if isinstance(e.code, str):
                    raise SystemExit(e.code + note) from None
                print(f"{prog}:{note}", file=sys.stderr)
                raise
            reason = "interrupted" if interrupted else describe(e)[0]
            note = on_failure(reason) if on_failure is not None else ""
            if verbose():
                if note and isinstance(e, Exception):
                    e.add_note(f"{prog}:{note}")  # printed under the traceback
                elif note:
                    print(f"{prog}:{note}", file=sys.stderr)
                raise
            if interrupted:
                print(f"{prog}: interrupted{note}", file=sys.stderr)
                raise _Reported(INTERRUPTED_STATUS) from None
            if getattr(e, "_tripose_line", None):
                # A sweep job's error, raised on by Hydra at the sweep's end ("Error executing job
                # with overrides: [...]" before it): the job has written its line.
                raise _Reported(1) from None
            line = error_line(prog, e, note)
            if keep_exceptions:
                print(line, file=sys.stderr)
                e._tripose_line = line
                raise
            raise _Reported(line) from None


def _in_job_setup(exc: BaseException) -> bool:
    """Whether Hydra raised ``exc`` while setting up a job (making its run folder, its log file,
    ``.hydra/``), not the task function: no tripose frame follows Hydra's ``run_job``."""
    frames = []
    tb = exc.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame.f_code)
        tb = tb.tb_next
    at = [i for i, code in enumerate(frames) if code.co_name == "run_job" and "hydra" in code.co_filename]
    package = str(Path(__file__).resolve().parents[1])
    return bool(at) and not any(code.co_filename.startswith(package) for code in frames[at[-1] + 1:])


@contextmanager
def hydra_raises(prog: str) -> Iterator[None]:
    """Around a ``@hydra.main`` function: Hydra hands on what fails outside the task function (an
    output folder it cannot create, a failed multirun job) instead of printing its traceback,
    so that :func:`one_line_errors` outside can word it. Hydra does that under
    ``HYDRA_FULL_ERROR=1``; set here (with ``TRIPOSE_VERBOSE=0``, see :func:`verbose`) unless verbose."""
    if verbose():
        yield
        return
    saved = {k: os.environ.get(k) for k in ("HYDRA_FULL_ERROR", "TRIPOSE_VERBOSE")}
    os.environ.update(HYDRA_FULL_ERROR="1", TRIPOSE_VERBOSE="0")
    try:
        yield
    except Exception as e:
        from hydra.errors import CompactHydraException
        from omegaconf.errors import OmegaConfBaseException

        if isinstance(e, CompactHydraException) and not hasattr(e, "_tripose_line"):
            # Composition errors (a bad override's syntax, a missing option): Hydra's own short
            # text, as it prints them when it does not raise.
            text = str(e) + (f"\n{e.__cause__}" if isinstance(e.__cause__, OmegaConfBaseException) else "")
            raise _Reported(text) from None
        if isinstance(e, OSError) and _in_job_setup(e):
            raise _Reported(f"{prog}: cannot set up the run folder: "
                            f"{describe(e)[0]}") from None
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def hydra_multirun() -> bool:
    """Whether the ``@hydra.main`` task running now is a job of a multirun sweep."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _rank_zero() -> bool:
    # DDP ranks other than 0 run the task function too, in the same folder: one of them settles it.
    return all(os.environ.get(k, "0") == "0" for k in ("RANK", "LOCAL_RANK", "NODE_RANK"))


def _checkpoints(run_dir: Path) -> list[Path]:
    return list(run_dir.rglob("*.ckpt")) if run_dir.is_dir() else []


class RunFolderGuard:
    """What a training's run folder held when its task started, to settle it if the run fails.

    Args:
        run_dir: the run folder (``paths.output_dir``), made by Hydra before the task started.
        new: False for ``resume=``: the folder is an earlier run's, never removed.
    """

    #: What Hydra writes into a run folder before the task function starts.
    HYDRA_FILES = (".hydra",)

    def __init__(self, run_dir: str | Path, new: bool = True) -> None:
        self.run_dir = Path(run_dir)
        self.started = time.time()
        entries = list(self.run_dir.iterdir()) if self.run_dir.is_dir() else []
        # Only a folder holding nothing but Hydra's own files was made for this run: any other
        # folder (hydra.run.dir=. or an old run's) is never removed.
        self.fresh = new and all(p.name in self.HYDRA_FILES or (p.suffix == ".log" and p.is_file()) for p in entries)

    def settle(self, reason: str) -> str:
        """Removes the folder of a failed new run that holds no checkpoint, or marks ``FAILED`` one
        whose checkpoints this run wrote; returns the note for the error line (empty if neither)."""
        if not _rank_zero() or not self.run_dir.is_dir():
            return ""
        ckpts = _checkpoints(self.run_dir)
        if self.fresh and not ckpts:
            shutil.rmtree(self.run_dir, ignore_errors=True)
            if self.run_dir.exists():
                return f" (run folder {self.run_dir} held no checkpoint but could not be removed)"
            return f" (run folder {self.run_dir} removed: it held no checkpoint)"
        # A checkpoint older than this command (resume= that failed before it trained, a folder
        # reused by hydra.run.dir) says nothing about this failure: the folder stays as it was.
        if not any(p.stat().st_mtime >= self.started for p in ckpts):
            return ""
        try:
            mark_failed(self.run_dir, reason)
        except OSError as e:
            return f" (run folder {self.run_dir} kept: it holds a checkpoint; could not write its {FAILED}: {e})"
        return f" (run folder {self.run_dir} kept: it holds a checkpoint; marked {FAILED})"


def mark_failed(run_dir: str | Path, reason: str) -> None:
    """Writes ``<run_dir>/FAILED`` (atomically) with the reason the run did not finish."""
    from tripose.data.atomic import write_text_atomic

    write_text_atomic(Path(run_dir) / FAILED, reason.rstrip() + "\n")


def clear_failed(run_dir: str | Path) -> None:
    """Removes a run's ``FAILED`` marker: its training finished (a resumed run, for one)."""
    (Path(run_dir) / FAILED).unlink(missing_ok=True)


def failed_reason(run_dir: str | Path) -> str | None:
    """Why the run did not finish (its ``FAILED`` marker), or None for a run that did."""
    p = Path(run_dir) / FAILED
    if not p.is_file():
        return None
    try:
        return _one_line(p.read_text()) or "unknown reason"
    except OSError as e:
        return f"unknown reason ({p} unreadable: {e})"


def _epoch_of(ckpt: Path) -> str:
    import torch

    try:
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        return f"epoch {int(state['epoch'])} (step {int(state['global_step'])})"
    except Exception:  # noqa: BLE001  (unreadable: loading it will say so, naming the file)
        return "an unknown epoch"


def warn_if_failed(run_dir: str | Path, ckpt: str | Path) -> None:
    """Warns (:class:`UnfinishedRunWarning`) when ``run_dir`` carries a ``FAILED`` marker: ``run X
    did not finish: <reason>; its checkpoint is from epoch N (step S)``."""
    reason = failed_reason(run_dir)
    if reason is not None:
        warnings.warn(f"run {run_dir} did not finish: {reason}; its checkpoint {Path(ckpt).name} is from "
                      f"{_epoch_of(Path(ckpt))}", UnfinishedRunWarning, stacklevel=3)
