"""Where scenarios come from: TOML files (data, read with ``tomllib``), Python files defining
``scenario()`` (code: loading one runs it), ``--set key=value`` overrides, and the scenario
library shipped in the package.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib.resources
import importlib.util
import sys
import tomllib
from pathlib import Path
from typing import Any

from ..errors import ScenarioError, ScriptError
from .model import Scenario
from .schema import MAX_DEPTH, check_depth, did_you_mean

SCENARIO_SUFFIXES = (".toml", ".py")


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario from a TOML file or a Python file defining ``scenario()``, or one of
    the library by its name (``"crossing"``, see :func:`library_file`).

    The Python function may return a :class:`Scenario` or a raw dict. A Python scenario is
    code: loading it runs it.

    Raises
    ------
    ScenarioError
        When the file is missing, not ``.toml`` or ``.py``, not valid TOML, or not a valid
        scenario.
    ScriptError
        When the code of a Python scenario raises (at import or in ``scenario()``).
    """
    path = library_file(path)
    source = str(path)
    if not path.is_file():
        raise ScenarioError(source, "(file)", str(path), "an existing .toml or .py file")
    if path.suffix not in SCENARIO_SUFFIXES:
        raise ScenarioError(source, "(file)", path.name, "a .toml or .py scenario file",
                            f"pmform reads no {path.suffix or 'suffix-less'} files; write the "
                            "scenario as TOML (see docs/scenarios.md)")
    if path.suffix == ".py":
        return _load_python(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError, int too long
        raise ScenarioError(source, "(file)", path.name, f"valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(source, "(file)", path.name, f"TOML with arrays and tables nested "
                            f"at most {MAX_DEPTH} levels deep") from None
    except OSError as exc:
        raise ScenarioError(source, "(file)", path.name, f"a readable file ({exc})") from None
    return Scenario.from_dict(raw, source)


def _load_python(path: Path) -> Scenario:
    """Run the file's ``scenario()``; errors raised inside it without a file name (a
    ``Scenario.from_dict`` call in the file) are reported as the file's, and anything else
    the code raises (or a ``sys.exit``) is a :class:`~pmform.errors.ScriptError`.

    The file's folder is put at the front of ``sys.path`` first (as ``python file.py``
    does), so that the file can import the modules beside it, in this process and in the
    sweep's workers forked from it."""
    source = str(path)
    folder = str(path.resolve().parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    spec = importlib.util.spec_from_file_location(f"pmform_scenario_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ScenarioError as exc:
        raise _as_file_error(exc, source) from None
    except (Exception, SystemExit) as exc:
        raise ScriptError(source, exc, "at import") from None
    build = getattr(module, "scenario", None)
    if not callable(build):
        raise ScenarioError(source, "scenario", build, "a function scenario() in the file")
    try:
        made = build()
    except ScenarioError as exc:
        raise _as_file_error(exc, source) from None
    except (Exception, SystemExit) as exc:
        raise ScriptError(source, exc, "in scenario()") from None
    if isinstance(made, Scenario):
        return made if made.source != Scenario.source else dataclasses.replace(made,
                                                                               source=source)
    if isinstance(made, dict):
        return Scenario.from_dict(made, source)
    raise ScenarioError(source, "scenario()", type(made).__name__, "a Scenario or a dict")


def _as_file_error(exc: ScenarioError, source: str) -> ScenarioError:
    """An error of a ``from_dict`` call without a source, as the file's own."""
    if exc.source != Scenario.source:
        return exc
    return type(exc)(source, exc.path, exc.value, exc.expected, exc.hint)


LIBRARY = Path(str(importlib.resources.files("pmform") / "library"))
"""The scenario library, shipped inside the package (``scenarios/`` in a source checkout is
a link to it), so that an installed wheel has it too."""


PAPER_SCENARIO = LIBRARY / "paper.toml"
"""The report's case (``pmform run`` with no scenario runs it)."""


def describe_file(path: str | Path, width: int = 100) -> str:
    """The one-line description of a scenario file, read without running it: the first
    sentence of a Python file's docstring or of a TOML file's leading comment block,
    shortened to ``width`` characters."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        return f"(unreadable: {exc.strerror})"
    if path.suffix == ".py":
        try:
            words = (ast.get_docstring(ast.parse(text)) or "").split("\n\n")[0]
        except (SyntaxError, ValueError, RecursionError, MemoryError):  # not Python
            words = ""
    else:
        block = []
        for line in text.splitlines():
            if not line.startswith("#"):
                break
            block.append(line.lstrip("#").strip())
        words = " ".join(block)
    words = " ".join(words.split())
    end = words.find(". ")
    sentence = words if end < 0 else words[:end + 1]
    return sentence if len(sentence) <= width else sentence[:width - 3].rstrip() + "..."


def library_file(name: str | Path) -> Path:
    """``name`` as a path, or the library's scenario of that name when no such file exists
    and the name has no folder part: ``"crossing"`` or ``"crossing.py"`` is
    ``pmform/library/crossing.py`` from any working folder (a file of that name in the
    working folder comes first).

    Raises
    ------
    ScenarioError
        For a bare name that is neither a file nor a library scenario, naming the library's
        scenarios and the nearest one.
    """
    path = Path(name)
    if path.exists() or path.parent != Path("."):
        return path
    stems = {p.stem: p for p in sorted(LIBRARY.iterdir()) if p.suffix in SCENARIO_SUFFIXES}
    found = [p for p in stems.values() if path.name in (p.name, p.stem)]
    if found:
        return found[0]
    if path.suffix and path.suffix not in SCENARIO_SUFFIXES:
        return path                              # refused for its suffix by the caller
    raise ScenarioError(str(path), "(file)", str(path),
                        "an existing .toml or .py file, or a library scenario: "
                        + ", ".join(stems), did_you_mean(path.stem, list(stems)))


def library(folder: str | Path = LIBRARY) -> list[tuple[Path, str]]:
    """The ``.toml`` and ``.py`` scenario files of ``folder`` with their descriptions, by name."""
    files = sorted(p for p in Path(folder).glob("*") if p.suffix in (".toml", ".py")
                   and not p.name.startswith(("_", ".")))
    return [(p, describe_file(p)) for p in files]


def parse_override(text: str, source: str = "--set") -> tuple[str, Any]:
    """Split ``key=value`` and read the value as a TOML value (``2``, ``1.5``, ``true``,
    ``[1, 2]``, ``"line"``); anything that is not TOML is taken as a plain string."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(source, text, text, "key=value, e.g. control.beta=2.0")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except ValueError:  # not TOML: a plain string
        parsed = value.strip()
    except RecursionError:
        raise ScenarioError(source, key.strip(), value, f"a TOML value nested at most "
                            f"{MAX_DEPTH} levels deep") from None
    check_depth(parsed, source, key.strip())
    return key.strip(), parsed
