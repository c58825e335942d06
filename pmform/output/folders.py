"""Output folders: where pmform may write, and how it replaces its own earlier output.

pmform never deletes what it did not write. Every folder it writes (a run folder, the
``frames/`` of a render, a sweep folder and its ``runs/``, the figures of
``scripts/reproduce_paper.py``) carries a marker file, :data:`MARKER`, that lists the entries
pmform put there. A folder is **pmform's own** when it has a marker and holds nothing but the
entries the marker lists and subfolders that are pmform's own in turn.

An output target is accepted when it

- does not exist yet (its parents are created), or is an empty folder, or is pmform's own
  folder of the same kind;
- is not ``/``, the home folder, the working folder or one of its ancestors, however it is
  spelled (relative paths, ``..``, trailing slashes, symbolic links);
- is not a symbolic link, a file, or a path under a file, and can be written.

Anything else is refused with an :class:`~pmform.errors.OutputError` before any work starts.
A folder is written complete under a temporary sibling name (``.NAME.tmp-*``) and renamed into
place; an earlier folder it replaces is first renamed aside, then its listed entries removed.

Examples
--------
>>> import tempfile, pathlib
>>> base = pathlib.Path(tempfile.mkdtemp())
>>> (base / "mine").mkdir(); _ = (base / "mine" / "notes.txt").write_text("keep me")
>>> try:
...     check_target(base / "mine", "run")
... except OutputError as error:
...     print(error.hint.split(" holds ")[1])
notes.txt, which pmform did not write
>>> check_target(base / "new" / "run", "run")
'new'
>>> safe_name("..."), safe_name("my run!"), safe_name("paper")
('scenario', 'my_run_', 'paper')
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..errors import OutputError
from ..version import __version__

MARKER = ".pmform.json"
"""The marker file of every folder pmform writes: JSON with ``kind``, ``files`` (the entries
pmform wrote) and the pmform ``version``; a run folder also has the ``scenario`` digest."""

KINDS = ("run", "frames", "sweep", "sweep-runs", "figures")
_NEWEST_SUFFIX = 10_000


def read_marker(folder: str | Path) -> dict | None:
    """The marker of ``folder``, or None when it has none (or an unreadable one)."""
    path = Path(folder) / MARKER
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    ok = (isinstance(marker, dict) and marker.get("kind") in KINDS
          and isinstance(marker.get("files"), list))
    return marker if ok else None


def foreign_entry(folder: str | Path) -> str | None:
    """The first entry of ``folder`` (a relative path) that pmform did not write, or None
    when the folder is pmform's own (see the module docstring)."""
    folder = Path(folder)
    marker = read_marker(folder)
    if marker is None:
        return "(no pmform marker)"
    listed = set(marker["files"])
    for entry in sorted(os.scandir(folder), key=lambda e: e.name):
        if entry.name == MARKER:
            continue
        if entry.is_symlink():
            return entry.name
        if entry.is_dir():
            inner = foreign_entry(entry.path)
            if inner is not None:
                return entry.name if inner == "(no pmform marker)" else f"{entry.name}/{inner}"
        elif entry.name not in listed:
            return entry.name
    return None


def write_marker(folder: Path, kind: str, **info: Any) -> None:
    """Write the marker of ``folder``, listing the entries it holds now."""
    files = [name for name in os.listdir(folder) if name != MARKER]
    write_file_atomic(folder / MARKER, marker_bytes(kind, files, **info))


def marker_bytes(kind: str, files: Iterable[str], **info: Any) -> bytes:
    """The content of a marker of ``kind`` listing ``files``."""
    marker = {"kind": kind, "version": __version__, "files": sorted(files), **info}
    return (json.dumps(marker, indent=1) + "\n").encode()


def write_file_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary sibling and a rename."""
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def safe_name(stem: str) -> str:
    """A folder name made from a scenario file's stem: letters, digits, ``.``, ``_`` and
    ``-`` kept, anything else ``_``, no leading dot; ``"scenario"`` when nothing is left."""
    name = re.sub(r"[^A-Za-z0-9._-]", "_", stem).lstrip(".")
    return name or "scenario"


def _forbidden(path: Path) -> str | None:
    """Why ``path`` (absolute, normalised) may never be an output folder, or None."""
    real = Path(os.path.realpath(path))
    cwd = Path(os.path.realpath(os.getcwd()))
    if real == Path(real.anchor):
        return "the root folder"
    if real == cwd:
        return "the working folder"
    if real in cwd.parents:
        return "an ancestor of the working folder"
    home = Path(os.path.realpath(os.path.expanduser("~")))
    if real == home:
        return "the home folder"
    return None


def check_target(target: str | Path, kind: str, *, source: str = "command line",
                 field: str = "--out") -> str:
    """Check that pmform may write a folder of ``kind`` at ``target``; say how.

    Returns
    -------
    str
        ``"new"`` (nothing there), ``"empty"`` (an empty folder), or ``"own"`` (pmform's own
        folder of that kind: a run folder to replace, a sweep folder to resume).

    Raises
    ------
    OutputError
        Naming the target and why it is refused.
    """
    text = str(target)
    path = Path(os.path.abspath(target))
    expected = {"sweep": "a new folder, an empty one or an earlier pmform sweep folder",
                "figures": "a new folder, an empty one or an earlier folder of these figures",
                }.get(kind, f"a new folder, an empty one or an earlier pmform {kind} folder")

    def refuse(why: str) -> OutputError:
        return OutputError(source, field, text, expected, why)

    why = _forbidden(path)
    if why:
        raise refuse(f"{text} is {why}; pmform never writes there")
    if os.path.islink(path) or os.path.islink(str(target).rstrip("/\\") or "/"):
        raise refuse(f"{text} is a symbolic link; give the folder itself")
    if path.is_dir():
        if not any(os.scandir(path)):
            state = "empty"
        else:
            marker = read_marker(path)
            if marker is None:
                first = min(os.listdir(path))
                raise refuse(f"{text} holds {first}, which pmform did not write")
            if marker["kind"] != kind:
                raise refuse(f"{text} is a pmform {marker['kind']} folder")
            if kind != "sweep":  # a sweep folder is resumed in place, never removed
                foreign = foreign_entry(path)
                if foreign is not None:
                    raise refuse(f"{text} holds {foreign}, which pmform did not write")
            state = "own"
        _check_writable(path.parent, refuse)
        return state
    if path.exists() or os.path.lexists(path):
        raise refuse(f"{text} is a file")
    _check_writable(path.parent, refuse)
    return "new"


def _check_writable(folder: Path, refuse: Callable[[str], OutputError]) -> None:
    """``folder`` (or its nearest existing ancestor, for the folders pmform would create)
    is a writable folder."""
    probe = folder
    while not os.path.lexists(probe):
        probe = probe.parent
    if not probe.is_dir():
        raise refuse(f"{probe} is a file, so nothing can be written under it")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise refuse(f"{probe} is not writable")
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        # root passes every permission check, yet cannot write everywhere (/proc, NFS with
        # root squashing): try it, with an empty folder removed at once
        try:
            os.rmdir(tempfile.mkdtemp(prefix=".pmform-probe-", dir=probe))
        except OSError as exc:
            raise refuse(f"{probe} cannot be written ({exc.strerror})") from None


def free_folder(parent: str | Path, stem: str, kind: str, accept: Callable[[dict], bool]) -> Path:
    """The default output folder ``parent/NAME`` for a scenario file's ``stem``: the first of
    ``NAME``, ``NAME-2``, ``NAME-3``... that is free, empty, or pmform's own folder of
    ``kind`` whose marker ``accept`` takes (the same run, to be replaced; a sweep, to be
    resumed)."""
    name = safe_name(stem)
    for k in range(1, _NEWEST_SUFFIX):
        candidate = Path(parent) / (name if k == 1 else f"{name}-{k}")
        try:
            state = check_target(candidate, kind)
        except OutputError:
            continue
        if state != "own" or accept(read_marker(candidate)):
            return candidate
    raise OutputError("command line", "--out", str(Path(parent) / name),
                      "a free default output folder", "give one with --out")


def write_folder(target: str | Path, kind: str, fill: Callable[[Path], None], *,
                 source: str = "command line", field: str = "--out", **info: Any) -> Path:
    """Write a folder of ``kind`` at ``target``: ``fill(tmp)`` writes its content into a
    temporary sibling, the marker is added, and the folder is renamed into place (replacing
    pmform's own earlier folder there). ``info`` goes into the marker.

    Raises
    ------
    OutputError
        When :func:`check_target` refuses ``target`` (checked before ``fill`` runs).
    """
    given = Path(target)
    state = check_target(target, kind, source=source, field=field)
    target = Path(os.path.abspath(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        fill(tmp)
        write_marker(tmp, kind, **info)
        if state == "new":
            os.rename(tmp, target)
        else:
            old = target.with_name(f".{target.name}.old-{uuid.uuid4().hex[:8]}")
            os.rename(target, old)
            try:
                os.rename(tmp, target)
            except BaseException:
                os.rename(old, target)
                raise
            remove_own(old)
    except BaseException:
        remove_own(tmp, unmarked_ok=True)
        raise
    return given


def make_folder(target: str | Path, kind: str, *, source: str = "command line",
                field: str = "--out") -> Path:
    """Create (or accept, when it is pmform's own) a folder of ``kind`` that pmform then
    writes into piece by piece, as a sweep does; returns it."""
    state = check_target(target, kind, source=source, field=field)
    if state != "own":
        Path(target).mkdir(parents=True, exist_ok=True)
        write_marker(Path(target), kind)
    return Path(target)


def remove_own(folder: Path, *, unmarked_ok: bool = False) -> None:
    """Remove the entries pmform wrote in ``folder``, then the folder if nothing else is
    left. ``unmarked_ok``: ``folder`` is a temporary folder pmform made itself, whose marker
    may not be written yet (everything in it is pmform's)."""
    marker = read_marker(folder)
    if marker is None and not unmarked_ok:
        return
    listed = None if marker is None else set(marker["files"])
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return
    for entry in entries:
        if entry.is_dir(follow_symlinks=False):
            remove_own(Path(entry.path), unmarked_ok=unmarked_ok and listed is None)
        elif listed is None or entry.name in listed or entry.name == MARKER:
            os.unlink(entry.path)
    try:
        os.rmdir(folder)
    except OSError:
        pass  # something pmform did not write is left, and so is its folder


def check_file(target: str | Path, *, owner: str | Path | None = None,
               source: str = "command line", field: str = "--video") -> None:
    """Check that pmform may write the single file ``target`` (a video, say).

    A new file is fine where its folder can be written; an existing one only when it is the
    very file pmform wrote there before, as recorded (by :func:`record_file`) in the marker
    of the run folder ``owner``.

    Raises
    ------
    OutputError
    """
    text = str(target)
    path = Path(os.path.abspath(target))
    expected = "a new file, or one pmform wrote from this run"

    def refuse(why: str) -> OutputError:
        return OutputError(source, field, text, expected, why)

    if os.path.islink(path):
        raise refuse(f"{text} is a symbolic link")
    if path.is_dir():
        raise refuse(f"{text} is a folder")
    if path.exists():
        marker = read_marker(owner) if owner is not None else None
        written = (marker or {}).get("outputs", {})
        if written.get(str(path)) != _sha256(path):
            raise refuse(f"{text} exists and pmform did not write it; remove it yourself "
                         "or choose another name")
    _check_writable(path.parent, refuse)


def record_file(owner: str | Path, target: str | Path) -> None:
    """Note in the marker of pmform's folder ``owner`` that pmform wrote the file
    ``target`` (its content hash), so that a later run of the same command may replace it."""
    owner = Path(owner)
    marker = read_marker(owner)
    if marker is None:
        return
    path = Path(os.path.abspath(target))
    outputs = dict(marker.get("outputs", {}))
    outputs[str(path)] = _sha256(path)
    info = {k: v for k, v in marker.items() if k not in ("kind", "version", "files")}
    write_marker(owner, marker["kind"], **{**info, "outputs": outputs})


def _sha256(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
