"""Compiled (numba) kernels.

numba's on-disk cache (``cache=True``) is keyed by the source file of each compiled function
only, not by the functions it inlines from other modules: editing ``datacenter.py`` would
leave a stale ``aggregate.py`` kernel in the cache. On import we therefore drop the cache
files of this package whenever the combined source of the kernels changes (no library offers
this; it is a few lines).
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _drop_stale_cache() -> None:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "dcffr-kernels.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == digest.hexdigest():
            return
        for pattern in ("*.nbi", "*.nbc"):
            for stale in cache.glob(pattern):
                stale.unlink()
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # read-only install: numba then caches elsewhere, keyed by file stamps
        pass


_drop_stale_cache()
