"""Run a sweep chunk by chunk: resumable on disk, in-process or on a Dask cluster.

Layout of the output folder ``DIR``::

    manifest.json              input hash, chunk size, chunk count (written first)
    chunks/metrics_000123.parquet   one finished chunk (written atomically: temp + os.replace)
    trajectories/chunk_000123.npz   selected signals of that chunk (written before its metrics)
    metrics.parquet, metrics.csv    the assembled table (once every chunk is there)
    summary.png                     nadir over the two main axes

A chunk counts as done when its metrics file exists, so killing the process at any moment
loses at most the chunks in flight; re-running the same command computes only the missing ones.
Only the client process writes files (workers return tables), so a remote cluster needs no
shared file system.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .. import __version__
from ..io.files import FILE_MODE, atomic_write
from ..params import ScenarioError
from .plan import SweepPlan, build_plan, chunk_bounds, compute_chunk, n_chunks
from .spec import SweepSpec, load_sweep

MANIFEST = "manifest.json"
FORMAT = "dcffr-sweep/1"
CHUNK_WORK_STEPS = 2.5e7          # scenario-steps per chunk (~2-5 s of kernel time)
RECORD_BYTES_PER_CHUNK = 256e6    # trajectory memory per chunk while it runs
_KERNEL_LOCK = threading.Lock()


def auto_chunk_size(plan: SweepPlan, workers: int | None) -> int:
    """Scenarios per chunk: ~2.5e7 scenario-steps, trajectory memory <= 256 MB, >= 8 chunks per worker."""
    n_steps = max(1, plan.base.simulation.n_steps())
    cap = max(16, int(CHUNK_WORK_STEPS // n_steps))
    if plan.spec.signals:
        n_rec = n_steps // plan.base.simulation.record_every + 1
        per = 8.0 * n_rec * max(1, len(plan.signal_names))
        cap = min(cap, max(1, int(RECORD_BYTES_PER_CHUNK // per)))
    want = math.ceil(plan.n / (8 * max(1, workers or 1)))
    return max(1, min(cap, max(64, want)))


def _chunk_path(out: Path, cid: int) -> Path:
    return out / "chunks" / f"metrics_{cid:06d}.parquet"


def _traj_path(out: Path, cid: int) -> Path:
    return out / "trajectories" / f"chunk_{cid:06d}.npz"


def _open_manifest(out: Path, plan: SweepPlan, chunk_size: int | None, workers: int | None) -> dict:
    path = out / MANIFEST
    if path.is_file():
        try:
            man = json.loads(path.read_text())
        except json.JSONDecodeError:
            raise ScenarioError(f"{path}: unreadable manifest; use another --out folder") from None
        if man.get("input_hash") != plan.input_hash:
            raise ScenarioError(
                f"--out {str(out)!r} holds a different sweep (its sweep file or base scenario "
                f"changed: input hash {str(man.get('input_hash'))[:12]}..., now "
                f"{plan.input_hash[:12]}...); use a new --out folder or delete the old one")
        if chunk_size is not None and chunk_size != man["chunk_size"]:
            raise ScenarioError(f"--chunk-size {chunk_size}: this folder was started with "
                                f"{man['chunk_size']}; resume without --chunk-size or with the same value")
        return man
    if out.exists() and any(not p.name.startswith(".") for p in out.iterdir()):
        raise ScenarioError(f"--out {str(out)!r}: folder is not empty and holds no sweep "
                            f"({MANIFEST} missing); use a new folder")
    size = chunk_size if chunk_size is not None else auto_chunk_size(plan, workers)
    man = {"format": FORMAT, "dcffr_version": __version__, "input_hash": plan.input_hash,
           "sweep_file": str(plan.spec.sweep_path), "base_scenario": str(plan.spec.base_path),
           "method": plan.spec.method, "n_scenarios": plan.n, "chunk_size": size,
           "n_chunks": n_chunks(plan.n, size), "axes": [a.name for a in plan.spec.axes],
           "columns": [a.name for a in plan.spec.axes] + ["status"] + plan.metric_columns,
           "fast_path": plan.fast, "complete": False}
    atomic_write(path, lambda fh: fh.write(json.dumps(man, indent=2) + "\n"), binary=False)
    return man


def _worker_chunk(plan: SweepPlan, cid: int, chunk_size: int, n_threads: int | None,
                  hook: Callable[[int], None] | None):
    """Compute one chunk (runs in a worker or in-process)."""
    if hook is not None:
        hook(cid)
    lo, hi = chunk_bounds(plan.n, chunk_size, cid)
    with _KERNEL_LOCK:
        if n_threads:
            import numba

            numba.set_num_threads(max(1, min(n_threads, numba.config.NUMBA_NUM_THREADS)))
        table, traj = compute_chunk(plan, lo, hi)
    return cid, table, traj


def _write_chunk(out: Path, cid: int, table: pd.DataFrame, traj: dict | None) -> None:
    if traj is not None:
        atomic_write(_traj_path(out, cid), lambda fh: np.savez_compressed(fh, **traj))
    atomic_write(_chunk_path(out, cid), lambda fh: table.to_parquet(fh, index=False))


def _assemble(out: Path, man: dict) -> pd.DataFrame:
    """Stream all chunks into metrics.parquet and metrics.csv (memory: one chunk).

    Returns the axis columns, status and nadir of the whole table (for the summary plot)."""
    import pyarrow.parquet as pq

    n_ch = man["n_chunks"]
    tmp_pq = out / ".metrics.parquet.tmp"
    tmp_csv = out / ".metrics.csv.tmp"
    writer = None
    schema = None
    rows = 0
    try:
        with open(tmp_csv, "w", newline="") as csv:
            for cid in range(n_ch):
                table = pq.read_table(_chunk_path(out, cid))
                if writer is None:
                    schema = table.schema
                    writer = pq.ParquetWriter(tmp_pq, schema)
                table = table.cast(schema)
                writer.write_table(table)
                table.to_pandas().to_csv(csv, index=False, header=(cid == 0))
                rows += table.num_rows
        writer.close()
        writer = None
        if rows != man["n_scenarios"]:
            raise RuntimeError(f"assembled {rows} rows, expected {man['n_scenarios']}")
        for t in (tmp_pq, tmp_csv):
            os.chmod(t, FILE_MODE)
        os.replace(tmp_pq, out / "metrics.parquet")
        os.replace(tmp_csv, out / "metrics.csv")
    finally:
        if writer is not None:
            writer.close()
        for t in (tmp_pq, tmp_csv):
            if t.exists():
                t.unlink()
    # what the summary and the plot need (not the whole table: keeps the peak memory low)
    cols = man["axes"] + ["status", "nadir_hz"]
    return pd.read_parquet(out / "metrics.parquet", columns=[c for c in cols if c in schema.names])


def _clean_temp(out: Path) -> None:
    for sub in (out, out / "chunks", out / "trajectories"):
        if sub.is_dir():
            for p in sub.glob(".*.tmp"):
                p.unlink(missing_ok=True)


def run_sweep(spec: SweepSpec, out_dir: str | Path, scheduler: str | None = None,
              workers: int | None = None, chunk_size: int | None = None, progress: bool = True,
              verbose: bool = True, _chunk_hook: Callable[[int], None] | None = None) -> dict:
    """Run (or resume) a sweep into ``out_dir``; returns a summary dict.

    scheduler: address of a running Dask scheduler (``tcp://HOST:PORT``); workers: start a
    loopback LocalCluster with that many worker processes; neither: run in this process.
    """
    if scheduler is not None and workers is not None:
        raise ScenarioError("--scheduler and --workers: give one or the other")
    if workers is not None and workers < 1:
        raise ScenarioError(f"--workers {workers}: must be >= 1")
    if chunk_size is not None and chunk_size < 1:
        raise ScenarioError(f"--chunk-size {chunk_size}: must be >= 1")
    plan = build_plan(spec)                       # every input is checked here
    out = Path(out_dir)
    man = _open_manifest(out, plan, chunk_size, workers)
    _clean_temp(out)
    size, n_ch = man["chunk_size"], man["n_chunks"]
    done = [cid for cid in range(n_ch) if _chunk_path(out, cid).is_file()]
    todo = [cid for cid in range(n_ch) if not _chunk_path(out, cid).is_file()]
    n_done = sum(chunk_bounds(plan.n, size, c)[1] - chunk_bounds(plan.n, size, c)[0] for c in done)
    from tqdm.auto import tqdm

    bar = tqdm(total=plan.n, initial=n_done, unit="scn", desc="sweep", disable=not progress,
               file=sys.stderr, smoothing=0.1)
    try:
        if todo:
            if scheduler is None and workers is None:
                for cid in todo:
                    _, table, traj = _worker_chunk(plan, cid, size, None, _chunk_hook)
                    _write_chunk(out, cid, table, traj)
                    bar.update(len(table))
            else:
                _run_dask(plan, out, todo, size, scheduler, workers, bar, _chunk_hook)
    finally:
        bar.close()
    finished = (not todo and man.get("complete") and (out / "metrics.parquet").is_file()
                and (out / "metrics.csv").is_file())
    if finished:                                  # nothing to do: keep the assembled files
        table = pd.read_parquet(out / "metrics.parquet", columns=man["axes"] + ["status", "nadir_hz"])
    else:
        table = _assemble(out, man)
    if spec.plot and not (finished and (out / "summary.png").is_file()):
        from .plotting import plot_summary

        plot_summary(table, spec, out / "summary.png")
    man["complete"] = True
    atomic_write(out / MANIFEST, lambda fh: fh.write(json.dumps(man, indent=2) + "\n"), binary=False)
    summary = {"n_scenarios": plan.n, "n_chunks": n_ch, "chunks_done_before": len(done),
               "chunks_computed": len(todo), "failed": int((table["status"] != "ok").sum()),
               "out_dir": str(out), "fast_path": plan.fast}
    if verbose:
        print(f"dcffr sweep: {plan.n} scenarios in {n_ch} chunks ({len(done)} already done, "
              f"{len(todo)} computed), {summary['failed']} not ok -> {out / 'metrics.parquet'}",
              file=sys.stderr)
    return summary


def _run_dask(plan, out, todo, size, scheduler, workers, bar, hook) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    n_threads = None
    if workers is not None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        n_threads = max(1, (os.cpu_count() or 1) // workers)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ScenarioError(f"--scheduler {scheduler!r}: cannot connect to a Dask scheduler "
                                f"({exc}); finished chunks are kept, re-run to resume") from None
    try:
        plan_f = client.scatter(plan, broadcast=True, hash=False)
        futures = [client.submit(_worker_chunk, plan_f, cid, size, n_threads, hook,
                                 key=f"dcffr-chunk-{plan.input_hash[:12]}-{cid}", retries=2,
                                 pure=False) for cid in todo]
        for fut in as_completed(futures):
            cid, table, traj = fut.result()
            _write_chunk(out, cid, table, traj)
            bar.update(len(table))
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep_file(sweep_path: str | Path, out_dir: str | Path, scheduler: str | None = None,
                   workers: int | None = None, chunk_size: int | None = None,
                   progress: bool = True) -> dict:
    """``dcffr sweep SWEEP.toml --out DIR``: load the sweep file and run or resume it."""
    return run_sweep(load_sweep(sweep_path), out_dir, scheduler=scheduler, workers=workers,
                     chunk_size=chunk_size, progress=progress)
