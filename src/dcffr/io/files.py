"""The one atomic file writer of the package, and the rule for output folders.

Every output file is written to a temporary file in its folder and renamed over the target
(``os.replace``), so a reader never sees a half-written file and an interrupted run leaves
the previous file intact. Files get the permissions ``open()`` would give (``0o666 & ~umask``),
not ``mkstemp``'s 0600.

An output folder (``--out DIR``) holds one complete output, never a mix of two: it is checked
before anything runs (:func:`check_output_dir`), written in a temporary sibling folder and
renamed into place when complete (:func:`staged_output_dir`). README "Exit codes and safety".
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from importlib.util import find_spec
from pathlib import Path
from typing import IO, Callable, Iterator

# the process umask, read once at import (reading it means setting it; not thread-safe later)
_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK
DIR_MODE = 0o777 & ~_UMASK


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], binary: bool = True) -> None:
    """Call ``write(fh)`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w", encoding=None if binary else "utf-8") as fh:
            write(fh)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write(path, lambda fh: fh.write(text), binary=False)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    atomic_write(path, lambda fh: fh.write(data))


# -- output folders (``--out DIR`` of every command) ---------------------------------------

STAGING_PREFIX = ".dcffr-partial-"    # a folder being written beside DIR (safe to delete)
_OLD_PREFIX = ".dcffr-old-"           # DIR's previous content, for the instant of the swap


def _out_error(out: Path, text: str):
    from ..params import ScenarioError    # same layer; imported late to keep this module small

    return ScenarioError(f"--out {str(out)!r}: {text}")


def _probe_writable(folder: Path) -> None:
    """Create and remove a temporary folder in ``folder`` (raises OSError if it cannot)."""
    os.rmdir(tempfile.mkdtemp(dir=folder, prefix=STAGING_PREFIX))


def holds_only(folder: str | os.PathLike, marker: str, names, keys=("dcffr_version",)) -> bool:
    """Whether ``folder`` looks like one command's output: its JSON ``marker`` file parses to a
    table with every key in ``keys``, and every entry of the folder is in ``names``."""
    folder = Path(folder)
    try:
        doc = json.loads((folder / marker).read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(doc, dict) and all(k in doc for k in keys)
            and all(p.name in names for p in folder.iterdir()))


def check_output_dir(out: str | os.PathLike, command: str, is_own_output: Callable[[Path], bool],
                     force: bool = False) -> Path:
    """Check ``--out DIR`` before anything runs; returns it as a Path.

    DIR may be absent, empty, or hold an earlier output of the same command
    (``is_own_output(DIR)``); anything else is refused unless ``force``. DIR and its parent
    must be writable folders and DIR's name valid. Raises :class:`~dcffr.params.ScenarioError`.
    """
    out = Path(out)
    try:
        if out.exists() or out.is_symlink():
            if not out.is_dir():
                raise _out_error(out, "exists and is not a folder")
            if any(out.iterdir()) and not is_own_output(out):
                if not force:
                    raise _out_error(out, f"holds files that are not the output of a `dcffr "
                                          f"{command}`; give a new or empty folder, or --force to "
                                          "replace it as a whole (its content is deleted)")
                if out.resolve() in _never_replaced():
                    raise _out_error(out, "--force never replaces the current folder, one of "
                                          "its parents or the home folder; give a subfolder")
            _probe_writable(out)
            _probe_writable(out.parent)
        else:                                 # nothing is created before the run writes
            missing = [out]
            while not missing[-1].parent.exists():
                missing.append(missing[-1].parent)
            ancestor = missing[-1].parent
            if not ancestor.is_dir():
                raise _out_error(out, f"{str(ancestor)!r} is a file, not a folder")
            name_max = os.pathconf(ancestor, "PC_NAME_MAX")
            for m in missing:
                if len(os.fsencode(m.name)) > name_max:
                    raise _out_error(out, f"the name {m.name[:20]!r}... is longer than "
                                          f"{name_max} bytes")
            _probe_writable(ancestor)
    except OSError as exc:
        raise _out_error(out, f"cannot write there ({exc.strerror or exc})") from None
    return out


def _never_replaced() -> set[Path]:
    """Folders --force must not replace: the current one, its parents, the home folder."""
    here = Path.cwd().resolve()
    folders = {here, *here.parents}
    try:
        folders.add(Path.home().resolve())
    except RuntimeError:                      # no HOME and no passwd entry
        pass
    return folders


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


def replace_dir(new: Path, out: Path) -> None:
    """Put folder ``new`` in the place of ``out`` (a sibling), replacing ``out`` as a whole."""
    if out.is_dir() and not out.is_symlink():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=_OLD_PREFIX))
        os.rmdir(old)
        os.rename(out, old)
        try:
            os.rename(new, out)
        except BaseException:
            os.rename(old, out)
            raise
        _remove_tree(old)
    else:
        if out.is_symlink():
            out.unlink()
        os.rename(new, out)


def remove_output_dir(out: Path) -> None:
    """Delete ``out`` as a whole (an earlier output the current run replaces by nothing)."""
    if out.is_dir():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=_OLD_PREFIX))
        os.rmdir(old)
        os.rename(out, old)
        _remove_tree(old)


@contextmanager
def staged_output_dir(out: str | os.PathLike) -> Iterator[Path]:
    """Yield a new temporary folder beside ``out``; when the block ends normally it replaces
    ``out`` as a whole (rename), when it raises it is deleted and ``out`` is left as it was.
    So ``out`` holds one complete output, never a mix of two."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=STAGING_PREFIX))
    try:
        os.chmod(tmp, DIR_MODE)
        yield tmp
        replace_dir(tmp, out)
    except BaseException:
        _remove_tree(tmp)
        raise


# -- numba's compiled-code cache -------------------------------------------------------------

def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            return True
    except OSError:
        return False


def ensure_numba_cache_dir() -> None:
    """Point numba's cache at a temporary folder when neither of its defaults is writable.

    numba caches compiled kernels in ``__pycache__`` beside the source, else in the user's cache
    folder (``$XDG_CACHE_HOME`` or ``~/.cache``, ``/numba``); with neither writable (a read-only
    install and no writable ``HOME``) every ``cache=True`` kernel fails at import. A
    ``NUMBA_CACHE_DIR`` set by the user is always kept. Must run before numba is imported.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    kernels = Path(find_spec("dcffr.kernels").submodule_search_locations[0]) / "__pycache__"
    user = Path(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")) / "numba"
    if _writable_dir(kernels) or _writable_dir(user):
        return
    fallback = Path(tempfile.gettempdir()) / f"dcffr-numba-cache-{os.getuid()}"
    fallback.mkdir(mode=0o700, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(fallback)
    import sys

    if "numba" in sys.modules:                # imported before dcffr: tell its config too
        sys.modules["numba"].config.CACHE_DIR = str(fallback)


# -- size of a run before it runs --------------------------------------------------------------

#: above these a command needs --allow-large (README "Exit codes and safety")
LARGE_BYTES = 2 ** 30                 # 1 GiB of memory or of disk
LARGE_TIME_S = 3600.0                 # one hour of estimated compute


def _gib(n: float) -> str:
    return f"{n / 2 ** 30:.3g} GiB" if n >= 2 ** 28 else f"{n / 2 ** 20:.3g} MiB"


def _duration(t: float) -> str:
    return f"{t / 3600:.3g} h" if t >= 3600 else (f"{t / 60:.3g} min" if t >= 60 else f"{t:.2g} s")


def check_budget(what: str, memory_bytes: float, disk_bytes: float, time_s: float,
                 out: str | os.PathLike, allow_large: bool = False) -> str:
    """Refuse a run that cannot fit, or a large one without ``allow_large``; returns the estimate.

    Refused always: more memory than is available now, or more disk than is free where ``out``
    goes. Refused without ``allow_large``: more than :data:`LARGE_BYTES` of memory or disk, or
    more than :data:`LARGE_TIME_S` of estimated compute. Raises :class:`~dcffr.params.ScenarioError`.
    """
    from ..params import ScenarioError
    import psutil

    estimate = (f"{what}: estimated {_gib(memory_bytes)} of memory, {_gib(disk_bytes)} on disk, "
                f"{_duration(time_s)} of compute")
    where = Path(out).absolute()
    while not where.exists():
        where = where.parent
    available = psutil.virtual_memory().available
    free = shutil.disk_usage(where).free
    if memory_bytes > available:
        raise ScenarioError(f"{estimate}; only {_gib(available)} of memory is available: "
                            "make the run smaller (duration_s, step_s, fewer scenarios or signals)")
    if disk_bytes > free:
        raise ScenarioError(f"{estimate}; only {_gib(free)} is free at {str(where)!r}: make the "
                            "run smaller or write elsewhere")
    if not allow_large and (memory_bytes > LARGE_BYTES or disk_bytes > LARGE_BYTES
                            or time_s > LARGE_TIME_S):
        raise ScenarioError(f"{estimate}; above {_gib(LARGE_BYTES)} of memory or disk or "
                            f"{_duration(LARGE_TIME_S)} of compute, pass --allow-large to run it")
    return estimate
