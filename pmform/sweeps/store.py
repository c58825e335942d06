"""A sweep's folder on disk: run folders named by id, written under a temporary name and
renamed into place, the lock that keeps two sweeps out of one folder, and the table read
back from the run folders."""

from __future__ import annotations

import json
import os
import re
import shutil
import tomllib
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import SweepError
from ..output.folders import (
    write_file_atomic,
)
from ..scenario import (
    Scenario,
)
from .spec import SEED, Run

if TYPE_CHECKING:

    pass


def write_run_folder(folder: Path, files: dict[str, bytes]) -> None:
    """Write ``files`` into ``folder`` through a temporary name renamed into place."""
    tmp = folder.with_name(f".{folder.name}.tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # pmform's own temporary folder
        raise


def write_file(path: Path, data: bytes) -> None:
    write_file_atomic(path, data)


def base_reference(base: Scenario) -> str:
    """The base scenario as ``OUT/sweep.toml`` names it: ``base.toml`` (its resolved data,
    written beside), or for a scripted scenario its source file, since the script is code
    that ``base.toml`` cannot hold (the ``.py`` file that attaches it, when it came from
    one)."""
    return "base.toml" if base.script is None else str(Path(base.source).resolve())


def incomplete(runs: list[Run], folder: Path) -> list[Run]:
    """The runs without a folder (a run folder only ever appears complete)."""
    complete = set(os.listdir(folder)) if folder.is_dir() else set()
    return [run for run in runs if run.run_id not in complete]


@contextmanager
def exclusive(out: Path) -> Iterator[None]:
    """Hold a lock on ``out`` so that two sweeps never write one folder at once (the lock
    goes with the process, also when it is killed); a :class:`~pmform.errors.SweepError`
    when another sweep holds it."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(str(out), "--out", str(out),
                             "a folder no other sweep is writing to") from None
        yield


_STALE = re.compile(r"\..+\.tmp-[0-9a-f]{8}")


def remove_stale(folder: Path) -> None:
    """Remove the temporary run folders (``.ID.tmp-XXXXXXXX``) a killed sweep left behind."""
    for entry in folder.iterdir():
        if _STALE.fullmatch(entry.name) and entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)


def collect(runs: list[Run], folder: Path, paths: list[str]) -> list[dict]:
    """The table of ``runs`` read back from their folders under ``folder`` (runs without a
    folder are left out). Parameter values come from each run's own ``scenario.toml``."""
    columns = paths if SEED in paths else [*paths, SEED]
    rows = []
    for run in runs:
        where = folder / run.run_id
        try:
            metrics = json.loads((where / "metrics.json").read_text(encoding="utf-8"))
            data = tomllib.loads((where / "scenario.toml").read_text(encoding="utf-8"))
        except FileNotFoundError:
            continue
        rows.append({"run": run.run_id, **{p: _get_dotted(data, p) for p in columns},
                     **metrics})
    return rows


def _get_dotted(data: dict, path: str) -> Any:
    for part in path.split("."):
        data = data[int(part)] if isinstance(data, list) else data.get(part)
    return data
