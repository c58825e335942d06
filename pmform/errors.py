"""The errors pmform raises on purpose, each with the exit code the CLI gives it.

``PmformError`` is the root. Below it:

- :class:`InputError` (exit code 2): bad input of any kind, said in one line naming the
  source, the field, the value and what was expected; the kinds below are its subclasses.
- :class:`ScenarioError` (exit code 2): bad scenario input, in a scenario file, a dict, a
  ``--set`` value or a swept value; its message names the file, the field's dotted path, the
  bad value and what was expected.
- :class:`OutputError` (exit code 2, a ``ScenarioError``): an output place pmform refuses to
  write, such as a folder holding files pmform did not write (see :mod:`pmform.output.folders`).
- :class:`RunFolderError` (exit code 2, a ``ScenarioError``): a run folder that cannot be read
  back (missing, truncated or corrupt files).
- :class:`SweepError` (exit code 2): bad input to a sweep that is not a scenario's: its spec
  (a sweep file, ``--grid``, ``--zip``, ``--random``, ``--seeds``), its options
  (``--workers``, ``--dask``), an output folder another sweep is writing, or attached code
  that worker processes cannot receive; its message has the same shape.
- :class:`ScriptError` (exit code 3): code in a Python scenario file raised (at import, in
  ``scenario()``, or in one of its hooks, events or controllers during the run); its message
  names the file, the line and the exception.

This module imports nothing of pmform's, so every layer may use it.
"""

from __future__ import annotations

import reprlib
import traceback
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_USER_CODE = 0, 1, 2, 3
"""Exit codes of the CLI: success, diverged / stalled / refused as unstable, bad input, an
error raised by the user's own code."""

_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxstring, _SHORT.maxother = 3, 40, 40
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = 6


def short(value: Any, width: int = 60) -> str:
    """A repr of ``value`` of at most ``width`` characters, safe for values nested
    arbitrarily deep (it never recurses past a few levels)."""
    text = _SHORT.repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


class PmformError(Exception):
    """Root of the errors pmform raises on purpose; ``exit_code`` is the CLI's."""

    exit_code = EXIT_FAILED


class InputError(PmformError):
    """Bad input, said in one line: ``"source: where = value: expected ... (hint)"``.

    Parameters
    ----------
    source : str
        Where the input came from: a file, ``"command line"``, an output folder.
    path : str
        The field's dotted path, or the option: ``"agents.count"``, ``"--workers"``.
    value : object
        The bad value (shown shortened).
    expected : str
        What would have been accepted, with the reason when it is not obvious.
    hint : str, optional
        A guess at what was meant, shown in parentheses.
    """

    exit_code = EXIT_BAD_INPUT

    def __init__(self, source: str, path: str, value: Any, expected: str,
                 hint: str = "") -> None:
        self.source, self.path, self.value, self.expected = source, path, value, expected
        self.hint = hint
        super().__init__(f"{source}: {path} = {short(value)}: expected {expected}"
                         + (f" ({hint})" if hint else ""))

    def __reduce__(self) -> tuple[type[InputError], tuple[str, str, Any, str, str]]:
        # keeps the error picklable across worker processes
        return type(self), (self.source, self.path, self.value, self.expected, self.hint)


class ScenarioError(InputError, ValueError):
    """Invalid scenario input: names the file, the field's dotted path, the value and what
    was expected (and, for a misspelled key, what was probably meant)."""


class OutputError(ScenarioError):
    """An output place pmform refuses to write (it would replace what pmform did not
    write, or it cannot be written)."""


class RunFolderError(ScenarioError):
    """A run folder that cannot be read back."""


class SweepError(InputError):
    """Bad input to a sweep, other than a scenario's own: one line naming what and why, in
    the shape of a :class:`ScenarioError`'s, ``"source: what = value: expected ..."``, e.g.
    ``"command line: --workers = 0: expected an integer >= 1"``.

    A value a sweep gives a scenario key (``--grid control.beta=-1``) is scenario input and
    raises :class:`ScenarioError`; this is for the sweep's own input: its spec (empty lists,
    zipped lists of different lengths, bad ranges, samples or seeds, a path swept twice, a
    malformed sweep file), its options (``--workers``, ``--dask``), an output folder that
    another sweep is writing to, or a scenario whose attached code cannot be sent to worker
    processes.
    """

    @property
    def what(self) -> str:
        """The sweep's field or option (``path``): ``"[grid] control.alpha"``, ``"--out"``."""
        return self.path


class ScriptError(PmformError):
    """The user's own code (a Python scenario file, or a script it attaches) raised.

    Parameters
    ----------
    file : str
        The scenario file.
    error : BaseException
        What the code raised; its traceback gives the line reported (the innermost frame in
        ``file``, else the innermost frame).
    when : str
        Where it happened, e.g. "at import" or "in scenario()".
    """

    exit_code = EXIT_USER_CODE

    def __init__(self, file: str, error: BaseException, when: str) -> None:
        self.file, self.error, self.when = file, error, when
        self.line = _line_in(file, error)
        where = f"{file}, line {self.line}" if self.line else file
        text = " ".join(str(error).split()) or "(no message)"
        text = text if len(text) <= 160 else text[:157] + "..."
        super().__init__(f"{where}: {type(error).__name__} {when}: {text}")

    def __reduce__(self) -> tuple[type[ScriptError], tuple[str, BaseException, str]]:
        return type(self), (self.file, self.error, self.when)


def _line_in(file: str, error: BaseException) -> int | None:
    """The line of ``file`` where ``error`` was raised (a syntax error's own line), or the
    innermost line of its traceback."""
    if isinstance(error, SyntaxError) and error.lineno:
        return error.lineno
    frames = traceback.extract_tb(error.__traceback__)
    target = Path(file).resolve()
    own = [f for f in frames if Path(f.filename).resolve() == target]
    chosen = own or frames
    return chosen[-1].lineno if chosen else None
