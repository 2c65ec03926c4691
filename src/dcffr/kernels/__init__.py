"""Compiled (numba) kernels.

numba's on-disk cache (``cache=True``) is keyed by the source file of each compiled function
only, not by the functions it calls or inlines from other modules: editing ``datacenter.py``
would leave a stale ``aggregate.py`` kernel in the cache. On import we therefore drop the cache
files of this package whenever the combined source of the kernels changes (no library offers
this; it is a few lines). The cache folder is the one numba itself picks: ``NUMBA_CACHE_DIR``
if set, else ``__pycache__`` beside the sources (or numba's user-wide fallback).
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _cache_dir(here: Path) -> Path:
    """The folder numba caches this package's kernels in (its own locator classes, in order)."""
    from numba.core.caching import CacheImpl   # the locators numba tries, in its order

    source = str(here / "aggregate.py")
    for locator_class in CacheImpl._locator_classes:
        locator = locator_class.from_function(_cache_dir, source)   # any function: path only
        if locator is not None:
            return Path(locator.get_cache_path())
    return here / "__pycache__"


def _drop_stale_cache() -> None:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    try:
        cache = _cache_dir(here)
        stamp = cache / "dcffr-kernels.sha256"
        if stamp.is_file() and stamp.read_text() == digest.hexdigest():
            return
        for pattern in ("*.nbi", "*.nbc"):
            for stale in cache.glob(pattern):
                stale.unlink()
        cache.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # read-only install and no writable cache: numba compiles in memory
        pass


_drop_stale_cache()
