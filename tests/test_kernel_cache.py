"""The stale-cache guard of ``dcffr.kernels`` works in the folder numba really caches in,
including a ``NUMBA_CACHE_DIR`` set by the user."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _import_kernels(cache_dir: Path) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir),
               PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    code = ("from pathlib import Path; import dcffr.kernels as k; "
            "print(k._cache_dir(Path(k.__file__).parent))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    return out.stdout.strip().splitlines()[-1]


def test_stale_kernels_are_dropped_from_numba_cache_dir(tmp_path):
    folder = Path(_import_kernels(tmp_path))
    assert folder.parent == tmp_path                     # numba's own subfolder of the cache dir
    stamp = folder / "dcffr-kernels.sha256"
    assert stamp.is_file()
    stale = folder / "aggregate.simulate_block-1.py311.nbi"
    stale.write_bytes(b"compiled from other sources")
    _import_kernels(tmp_path)
    assert stale.exists()                                # same sources: cache kept
    stamp.write_text("sources of an older version")
    _import_kernels(tmp_path)
    assert not stale.exists()                            # sources changed: cache dropped
    assert stamp.read_text() != "sources of an older version"
