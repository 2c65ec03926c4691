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
from ..io.files import (FILE_MODE, atomic_write, check_budget, check_output_dir,
                        remove_output_dir)
from ..kernels.datacenter import OUTPUT_NAMES
from ..kernels.metrics import DC_METRICS, GRID_METRICS
from ..models.grid import AggregateGrid
from ..params import ScenarioError
from ..scenario import Scenario, scenario_from_dict
from ..io.toml import read_toml
from .plan import FAST_GROUPS, SweepPlan, build_plan, chunk_bounds, compute_chunk, n_chunks, path_group
from .spec import SweepSpec, parse_sweep

MANIFEST = "manifest.json"
FORMAT = "dcffr-sweep/1"
CHUNK_WORK_STEPS = 2.5e7          # scenario-steps per chunk (~2-5 s of kernel time)
RECORD_BYTES_PER_CHUNK = 256e6    # trajectory memory per chunk while it runs
CHUNK_BYTES = 256e6               # and the rest of a chunk's memory (inputs, tables)
#: memory of one scenario in a chunk besides its trajectories [bytes], with room for the table
#: rows and kernel outputs: measured (tracemalloc, paper Scenario A case 3) 0.7 kB of packed rows
#: on the fast path, 4.5 kB for a built Scenario and its TOML copy on the full path
SCENARIO_BYTES = {"fast": 2048, "full": 16384}
SCHEDULER_TIMEOUT_S = 20.0        # connect + handshake with a Dask scheduler
#: throughput for the time estimates [scenario-steps/s], from the slower 2-core host of
#: 2026-12-16 (README "Performance"): batched sweeps, and one scenario alone; "prescribed":
#: the open-loop kernel (README "A year of real frequency"), rounded down
BATCH_STEPS_PER_S = {"aggregate": 1.0e7, "network": 2.3e5, "prescribed": 5.0e6}
SINGLE_STEPS_PER_S = {"aggregate": 4.0e5, "network": 1.9e5, "prescribed": 1.0e6}
VALIDATE_S = 5e-4                 # build + validate one scenario (full path)
CSV_BYTES_PER_VALUE = 16
_KERNEL_LOCK = threading.Lock()
_SWEEP_ENTRIES = {MANIFEST, "chunks", "trajectories", "metrics.parquet", "metrics.csv", "summary.png"}


def _n_signals(s: Scenario) -> int:
    """Trajectories a run of ``s`` records (grid signals, data-center outputs, metered buses)."""
    return 5 + len(OUTPUT_NAMES) * max(1, len(s.datacenters)) + len(s.output.buses)


def _n_written(s: Scenario) -> int:
    """Trajectories a run of ``s`` keeps and writes: a fleet's sites become its totals."""
    n_sites = sum(f.count for f in s.fleets)
    n_dc = len(s.datacenters) - n_sites + len(s.fleets)
    return 5 + len(OUTPUT_NAMES) * max(1, n_dc) + len(s.output.buses)


def estimate_run(scenario: Scenario, out: Path, allow_large: bool = False) -> str:
    """Memory, disk and time of ``dcffr run`` (all trajectories kept, written as CSV);
    refuses what cannot fit (:func:`dcffr.io.files.check_budget`)."""
    sim = scenario.simulation
    n_steps = sim.n_steps()
    n_rec = n_steps // sim.record_every + 1
    n_sig = _n_written(scenario)
    n_kernel = _n_signals(scenario)    # with fleets the kernel records every site's outputs
    memory = n_rec * (n_kernel * 8 + n_sig * (2 * 8 + CSV_BYTES_PER_VALUE))  # kernel, table, CSV
    disk = n_rec * (n_sig + 1) * CSV_BYTES_PER_VALUE
    time_s = n_steps * max(1, len(scenario.datacenters)) / SINGLE_STEPS_PER_S[scenario.grid.model]
    return check_budget(f"dcffr run ({n_steps:,} steps of {sim.step_s:g} s, {n_sig} signals)",
                        memory, disk, time_s, out, allow_large)


def _chunk_limits(spec: SweepSpec, base: Scenario, fast: bool,
                  n_signals: int | None = None) -> tuple[int, float]:
    """Largest chunk size under the memory caps, and the bytes of one scenario in a chunk.

    n_signals: trajectories the kernel records (default: an upper bound from the scenario)."""
    sim = base.simulation
    traj = 0.0
    if spec.signals:
        n_sig = _n_signals(base) if n_signals is None else n_signals
        traj = 8.0 * (max(1, sim.n_steps()) // sim.record_every + 1) * max(1, n_sig)
    other = SCENARIO_BYTES["fast" if fast else "full"]
    limit = int(CHUNK_BYTES // other)
    if traj:
        limit = min(limit, int(RECORD_BYTES_PER_CHUNK // traj))
    return max(1, limit), traj + other


def check_chunk_size(plan: SweepPlan, chunk_size: int) -> None:
    """An explicit ``--chunk-size`` must keep a chunk within the memory caps."""
    limit, per = _chunk_limits(plan.spec, plan.base, plan.fast, len(plan.signal_names))
    if chunk_size > limit:
        raise ScenarioError(f"--chunk-size {chunk_size}: a chunk would need "
                            f"{chunk_size * per / 2 ** 20:,.0f} MiB, above the "
                            f"{CHUNK_BYTES / 2 ** 20:.0f} MiB cap; at most {limit} for this sweep")


def _is_fast(spec: SweepSpec, base: Scenario) -> bool:
    aggregate = isinstance(base.grid, AggregateGrid)
    return spec.method == "grid" and all(path_group(p, aggregate) is not None
                                         for a in spec.axes for p in a.paths) and \
        all(len({path_group(p, aggregate) for p in a.paths}) == 1 for a in spec.axes)


def estimate_sweep(spec: SweepSpec, out: Path, chunk_size: int | None, workers: int | None,
                   allow_large: bool = False) -> str:
    """Check the size of a sweep before anything is validated or allocated: an explicit
    ``chunk_size`` within the memory caps, and memory, disk and time that fit
    (:func:`dcffr.io.files.check_budget`). Returns the estimate."""
    try:
        base = scenario_from_dict(spec.base_data, spec.base_dir, name=spec.base_name)
    except ScenarioError as exc:
        raise ScenarioError(f"sweep base scenario {str(spec.base_path)!r}: {exc}") from None
    n, fast = spec.n_scenarios, _is_fast(spec, base)
    limit, per_scenario = _chunk_limits(spec, base, fast)
    work_cap = max(16, int(CHUNK_WORK_STEPS // max(1, base.simulation.n_steps())))
    size = min(chunk_size or min(limit, work_cap), n)      # as auto_chunk_size, at most
    sim = base.simulation
    n_cols = len(spec.axes) + 1 + len(GRID_METRICS) + len(DC_METRICS) * max(1, len(base.datacenters))
    in_flight = 2 * max(1, workers or 1)          # chunks computed and being written at once
    memory = size * per_scenario * min(in_flight, n_chunks(n, size))
    if spec.method != "grid":
        memory += 32.0 * n * len(spec.axes)       # sampled values and their temporaries
    aggregate = isinstance(base.grid, AggregateGrid)
    if fast:
        validations = 0
        for g in FAST_GROUPS:
            lens = [len(a.values) for a in spec.axes if path_group(a.paths[0], aggregate) == g]
            validations += math.prod(lens) if lens else 0
        memory += validations * SCENARIO_BYTES["fast"]
    else:
        validations = 2 * n if spec.method == "grid" else n
    disk = n * n_cols * (2 * 8 + CSV_BYTES_PER_VALUE)   # chunk + final parquet, csv
    if spec.signals:
        item = 4 if spec.dtype == "float32" else 8
        disk += n * (sim.n_steps() // sim.record_every + 1) * len(spec.signals) * item
    time_s = n * sim.n_steps() / BATCH_STEPS_PER_S[base.grid.model] + validations * VALIDATE_S
    return check_budget(f"dcffr sweep ({n:,} scenarios of {sim.n_steps():,} steps)",
                        memory, disk, time_s, out, allow_large)


def is_sweep_output(folder: Path) -> bool:
    """Whether ``folder`` holds a sweep (its manifest) and nothing but what a sweep writes."""
    try:
        man = json.loads((folder / MANIFEST).read_text())
        ok = isinstance(man, dict) and man.get("format") == FORMAT
    except (OSError, ValueError):
        return False
    return ok and all(p.name in _SWEEP_ENTRIES or (p.name.startswith(".") and p.name.endswith(".tmp"))
                      for p in folder.iterdir())


def auto_chunk_size(plan: SweepPlan, workers: int | None) -> int:
    """Scenarios per chunk: ~2.5e7 scenario-steps, memory within the caps, >= 8 chunks per worker."""
    n_steps = max(1, plan.base.simulation.n_steps())
    cap = max(16, int(CHUNK_WORK_STEPS // n_steps))
    cap = min(cap, _chunk_limits(plan.spec, plan.base, plan.fast, len(plan.signal_names))[0])
    want = math.ceil(plan.n / (8 * max(1, workers or 1)))
    return max(1, min(cap, max(64, want)))


def _chunk_path(out: Path, cid: int) -> Path:
    return out / "chunks" / f"metrics_{cid:06d}.parquet"


def _traj_path(out: Path, cid: int) -> Path:
    return out / "trajectories" / f"chunk_{cid:06d}.npz"


def _new_manifest(plan: SweepPlan, size: int) -> dict:
    return {"format": FORMAT, "dcffr_version": __version__, "input_hash": plan.input_hash,
            "sweep_file": str(plan.spec.sweep_path), "base_scenario": str(plan.spec.base_path),
            "method": plan.spec.method, "n_scenarios": plan.n, "chunk_size": size,
            "n_chunks": n_chunks(plan.n, size), "axes": [a.name for a in plan.spec.axes],
            "columns": [a.name for a in plan.spec.axes] + ["status"] + plan.metric_columns,
            "fast_path": plan.fast, "complete": False}


class ScenarioJob:
    """How a scenario sweep is cut into chunks: contiguous runs of ``chunk_size`` scenarios.

    The runner's core (:func:`run_chunks`) works with any object with these methods (the
    replay sweep's is :class:`dcffr.sweep.replay.ReplayPlan`)."""

    def __init__(self, plan: SweepPlan):
        self.plan = plan
        self.n = plan.n
        self.input_hash = plan.input_hash

    def new_manifest(self, chunk_size: int) -> dict:
        return _new_manifest(self.plan, chunk_size)

    def auto_chunk_size(self, workers: int | None) -> int:
        return auto_chunk_size(self.plan, workers)

    def check_chunk_size(self, chunk_size: int) -> None:
        check_chunk_size(self.plan, chunk_size)

    def chunk_size_limit(self) -> int:
        return _chunk_limits(self.plan.spec, self.plan.base, self.plan.fast,
                             len(self.plan.signal_names))[0]

    def n_chunks(self, chunk_size: int) -> int:
        return n_chunks(self.plan.n, chunk_size)

    def chunk_rows(self, cid: int, chunk_size: int) -> int:
        lo, hi = chunk_bounds(self.plan.n, chunk_size, cid)
        return hi - lo

    def compute(self, cid: int, chunk_size: int):
        lo, hi = chunk_bounds(self.plan.n, chunk_size, cid)
        return compute_chunk(self.plan, lo, hi)


def _plan_manifest(out: Path, job, chunk_size: int | None, workers: int | None,
                   force: bool) -> tuple[dict, bool, bool]:
    """The manifest this run works with, whether to write it, whether to clear ``out`` first.

    Reads only (nothing is written before the cluster is reached). A folder holding another
    sweep is refused unless ``force`` (then cleared); a different ``chunk_size`` is accepted
    while no chunk is finished (the manifest never locks a folder).
    """
    if chunk_size is not None:
        job.check_chunk_size(chunk_size)
    path = out / MANIFEST
    fresh = job.new_manifest(chunk_size if chunk_size is not None else job.auto_chunk_size(workers))
    if not path.is_file():
        return fresh, True, out.exists() and any(out.iterdir())   # (check_output_dir: force)
    try:
        man = json.loads(path.read_text())
        man["input_hash"], man["chunk_size"], man["n_chunks"]
    except (ValueError, KeyError, TypeError):
        if force:
            return fresh, True, True
        raise ScenarioError(f"{path}: unreadable manifest; use another --out folder, or --force "
                            "to replace it as a whole") from None
    if man["input_hash"] != job.input_hash:
        if force:
            return fresh, True, True
        raise ScenarioError(
            f"--out {str(out)!r} holds a different sweep (its sweep file or its inputs - base "
            f"scenario, site, traces - changed: input hash {str(man.get('input_hash'))[:12]}..., "
            f"now {job.input_hash[:12]}...); use a new --out folder, or --force to replace it")
    started = any(_chunk_path(out, cid).is_file() for cid in range(man["n_chunks"]))
    if chunk_size is not None and chunk_size != man["chunk_size"]:
        if not started:                          # nothing finished: start afresh
            return fresh, True, True
        raise ScenarioError(f"--chunk-size {chunk_size}: this folder was started with "
                            f"{man['chunk_size']} and holds finished chunks; resume without "
                            "--chunk-size or with the same value")
    if not started and man["chunk_size"] > job.chunk_size_limit():
        return fresh, True, True                 # an unusable size never sticks
    return man, False, False


def _worker_chunk(job, cid: int, chunk_size: int, n_threads: int | None,
                  hook: Callable[[int], None] | None):
    """Compute one chunk (runs in a worker or in-process)."""
    if hook is not None:
        hook(cid)
    with _KERNEL_LOCK:
        if n_threads:
            import numba

            numba.set_num_threads(max(1, min(n_threads, numba.config.NUMBA_NUM_THREADS)))
        table, traj = job.compute(cid, chunk_size)
    return cid, table, traj


def _job_itself(job):
    """The job, as the result of a Dask task that can be recomputed (see ``_run_dask``)."""
    return job


def _write_chunk(out: Path, cid: int, table: pd.DataFrame, traj: dict | None) -> None:
    if traj is not None:
        atomic_write(_traj_path(out, cid), lambda fh: np.savez_compressed(fh, **traj))
    atomic_write(_chunk_path(out, cid), lambda fh: table.to_parquet(fh, index=False))


def _table_schema(out: Path, n_ch: int):
    """Schema of the assembled table: the first chunk's, then any column that only later
    chunks have (a replay sweep's variants may report different figures), in order of first
    appearance; chunks without a column get nulls there."""
    import pyarrow.parquet as pq

    schema = pq.read_schema(_chunk_path(out, 0))
    names = set(schema.names)
    extra = []
    for cid in range(1, n_ch):
        for fld in pq.read_schema(_chunk_path(out, cid)):
            if fld.name not in names:
                names.add(fld.name)
                extra.append(fld)
    if not extra:
        return schema
    for fld in extra:
        schema = schema.append(fld)
    return schema.remove_metadata()


def _conform(table, schema):
    """``table`` with the columns of ``schema`` (nulls for the missing ones), cast to it."""
    import pyarrow as pa

    if table.schema.names == schema.names:
        return table.cast(schema)
    cols = [table.column(f.name) if f.name in table.schema.names
            else pa.nulls(table.num_rows, f.type) for f in schema]
    return pa.Table.from_arrays(cols, schema=schema.remove_metadata()).cast(schema)


def summary_columns(man: dict, names) -> list[str]:
    """What the summary and the plot need (not the whole table: keeps the peak memory low)."""
    return [c for c in man["axes"] + ["status", "nadir_hz"] if c in names]


def _assemble(out: Path, man: dict) -> pd.DataFrame:
    """Stream all chunks into metrics.parquet and metrics.csv (memory: one chunk).

    Returns the axis columns, status and nadir of the whole table (for the summary plot)."""
    import pyarrow.parquet as pq

    n_ch = man["n_chunks"]
    tmp_pq = out / ".metrics.parquet.tmp"
    tmp_csv = out / ".metrics.csv.tmp"
    writer = None
    schema = _table_schema(out, n_ch)
    rows = 0
    try:
        with open(tmp_csv, "w", newline="") as csv:
            for cid in range(n_ch):
                table = _conform(pq.read_table(_chunk_path(out, cid)), schema)
                if writer is None:
                    writer = pq.ParquetWriter(tmp_pq, schema)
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
    return pd.read_parquet(out / "metrics.parquet", columns=summary_columns(man, schema.names))


def _clean_temp(out: Path) -> None:
    for sub in (out, out / "chunks", out / "trajectories"):
        if sub.is_dir():
            for p in sub.glob(".*.tmp"):
                p.unlink(missing_ok=True)


def check_run_options(scheduler: str | None, workers: int | None, chunk_size: int | None) -> None:
    if scheduler is not None and workers is not None:
        raise ScenarioError("--scheduler and --workers: give one or the other")
    if workers is not None and workers < 1:
        raise ScenarioError(f"--workers {workers}: must be >= 1")
    if chunk_size is not None and chunk_size < 1:
        raise ScenarioError(f"--chunk-size {chunk_size}: must be >= 1")


def run_chunks(job, out: Path, *, scheduler: str | None, workers: int | None,
               chunk_size: int | None, progress: bool, force: bool,
               hook: Callable[[int], None] | None,
               plot: Callable[[pd.DataFrame, Path], None] | None = None,
               unit: str = "scn") -> dict:
    """Compute the missing chunks of ``job`` into ``out`` (resuming), assemble the table.

    ``job`` cuts the sweep into chunks and computes one (:class:`ScenarioJob`); every input
    must be checked before this is called. Returns the counts for the summary."""
    man, write, clear = _plan_manifest(out, job, chunk_size, workers, force)
    size, n_ch = man["chunk_size"], man["n_chunks"]
    done = [] if clear else [cid for cid in range(n_ch) if _chunk_path(out, cid).is_file()]
    done_set = set(done)
    todo = [cid for cid in range(n_ch) if cid not in done_set]
    client = cluster = None
    if todo and (scheduler is not None or workers is not None):
        client, cluster = _connect(scheduler, workers)   # before anything is written
    try:
        if clear:
            remove_output_dir(out)
        if write:
            atomic_write(out / MANIFEST, lambda fh: fh.write(json.dumps(man, indent=2) + "\n"),
                         binary=False)
        _clean_temp(out)
        n_done = sum(job.chunk_rows(c, size) for c in done)
        from tqdm.auto import tqdm

        bar = tqdm(total=job.n, initial=n_done, unit=unit, desc="sweep", disable=not progress,
                   file=sys.stderr, smoothing=0.1)
        try:
            if todo and client is None:
                for cid in todo:
                    _, table, traj = _worker_chunk(job, cid, size, None, hook)
                    _write_chunk(out, cid, table, traj)
                    bar.update(len(table))
            elif todo:
                n_threads = max(1, (os.cpu_count() or 1) // workers) if workers else None
                _run_dask(job, out, todo, size, client, n_threads, bar, hook)
        finally:
            bar.close()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    finished = (not todo and man.get("complete") and (out / "metrics.parquet").is_file()
                and (out / "metrics.csv").is_file())
    if finished:                                  # nothing to do: keep the assembled files
        import pyarrow.parquet as pq

        names = pq.read_schema(out / "metrics.parquet").names
        table = pd.read_parquet(out / "metrics.parquet", columns=summary_columns(man, names))
    else:
        table = _assemble(out, man)
    if plot is not None and not (finished and (out / "summary.png").is_file()):
        plot(table, out / "summary.png")
    man["complete"] = True
    atomic_write(out / MANIFEST, lambda fh: fh.write(json.dumps(man, indent=2) + "\n"), binary=False)
    return {"n_scenarios": job.n, "n_chunks": n_ch, "chunks_done_before": len(done),
            "chunks_computed": len(todo), "failed": int((table["status"] != "ok").sum()),
            "out_dir": str(out)}


def run_sweep(spec: SweepSpec, out_dir: str | Path, scheduler: str | None = None,
              workers: int | None = None, chunk_size: int | None = None, progress: bool = True,
              verbose: bool = True, _chunk_hook: Callable[[int], None] | None = None,
              force: bool = False, allow_large: bool = False) -> dict:
    """Run (or resume) a sweep into ``out_dir``; returns a summary dict.

    scheduler: address of a running Dask scheduler (``tcp://HOST:PORT``); workers: start a
    loopback LocalCluster with that many worker processes; neither: run in this process.
    force: replace a folder holding anything but this sweep; allow_large: run a sweep above
    the size limits of :func:`dcffr.io.files.check_budget`.
    """
    check_run_options(scheduler, workers, chunk_size)
    out = check_output_dir(out_dir, "sweep", is_sweep_output, force)
    estimate = estimate_sweep(spec, out, chunk_size, workers, allow_large)
    if verbose:
        print(estimate, file=sys.stderr)
    plan = build_plan(spec)                       # every input is checked here
    if verbose:
        for note in plan.base.notes:
            print(f"note: base scenario: {note}", file=sys.stderr)
    if spec.plot:
        from .plotting import plot_summary

        def plot(table, path):
            plot_summary(table, spec, path)
    else:
        plot = None
    summary = run_chunks(ScenarioJob(plan), out, scheduler=scheduler, workers=workers,
                         chunk_size=chunk_size, progress=progress, force=force,
                         hook=_chunk_hook, plot=plot)
    summary["fast_path"] = plan.fast
    if verbose:
        print(f"dcffr sweep: {plan.n} scenarios in {summary['n_chunks']} chunks "
              f"({summary['chunks_done_before']} already done, {summary['chunks_computed']} "
              f"computed), {summary['failed']} not ok -> {out / 'metrics.parquet'}",
              file=sys.stderr)
    return summary


def _probe_scheduler(address: str, timeout_s: float) -> None:
    """Connect to ``address`` and ask for its identity, all within ``timeout_s``: a peer that
    accepts TCP but never answers makes ``Client()`` wait forever (its timeout covers the
    connection, not the handshake)."""
    import asyncio

    from distributed.comm import connect

    async def identity():
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            reply = await comm.read()
        finally:
            comm.abort()
        if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
            raise OSError(f"the peer is not a Dask scheduler (it answered {str(reply)[:60]!r})")

    asyncio.run(asyncio.wait_for(identity(), timeout_s))


def _connect(scheduler: str | None, workers: int | None):
    """A Dask client (and the LocalCluster it owns, if ``workers``)."""
    from dask.distributed import Client, LocalCluster

    if workers is not None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        return Client(cluster), cluster
    try:
        _probe_scheduler(scheduler, SCHEDULER_TIMEOUT_S)
        return Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s"), None
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        why = str(exc) or f"no answer within {SCHEDULER_TIMEOUT_S:g} s"
        raise ScenarioError(f"--scheduler {scheduler!r}: cannot reach a Dask scheduler ({why}); "
                            "nothing was written") from None


def _run_dask(job, out, todo, size, client, n_threads, bar, hook) -> None:
    from dask.distributed import as_completed

    # the job is a task, not scattered data: the scheduler can recompute a task whose worker
    # died, but scattered data it cannot, and its Active Memory Manager keeps one replica of a
    # broadcast (the killed-worker test once lost the job that way)
    job_f = client.submit(_job_itself, job, key=f"dcffr-job-{job.input_hash[:12]}", pure=False)
    futures = [client.submit(_worker_chunk, job_f, cid, size, n_threads, hook,
                             key=f"dcffr-chunk-{job.input_hash[:12]}-{cid}", retries=2,
                             pure=False) for cid in todo]
    for fut in as_completed(futures):
        cid, table, traj = fut.result()
        _write_chunk(out, cid, table, traj)
        bar.update(len(table))
        fut.release()


def run_sweep_file(sweep_path: str | Path, out_dir: str | Path, scheduler: str | None = None,
                   workers: int | None = None, chunk_size: int | None = None,
                   progress: bool = True, force: bool = False, allow_large: bool = False) -> dict:
    """``dcffr sweep SWEEP.toml --out DIR``: load the sweep file (a scenario sweep, or a replay
    sweep with ``site`` and ``[replay]``) and run or resume it."""
    from .replay import is_replay_sweep, parse_replay_sweep, run_replay_sweep

    sweep_path = Path(sweep_path)
    data = read_toml(sweep_path, "sweep")
    if is_replay_sweep(data):
        return run_replay_sweep(parse_replay_sweep(data, sweep_path), out_dir,
                                scheduler=scheduler, workers=workers, chunk_size=chunk_size,
                                progress=progress, force=force, allow_large=allow_large)
    return run_sweep(parse_sweep(data, sweep_path), out_dir, scheduler=scheduler,
                     workers=workers, chunk_size=chunk_size, progress=progress, force=force,
                     allow_large=allow_large)
