"""Sweeps on a real Dask LocalCluster (loopback): same table as in-process, even when a worker dies."""

from __future__ import annotations

import functools
import os
import signal
import sys
from pathlib import Path

import pandas as pd
import pytest

distributed = pytest.importorskip("distributed")
import cloudpickle  # noqa: E402  (installed with distributed)
import dask  # noqa: E402

from dcffr.sweep import load_sweep, run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "src" / "dcffr" / "cases" / "paper" / "scenario_a_case3_h2.toml"
BODY = """
[[axis]]
path = "grid.inertia_h_s"
values = [2.0, 3.0, 4.0]
[[axis]]
path = "datacenter.ups.k_mw_per_hz"
linspace = [5.0, 50.0, 6]
[[axis]]
path = "datacenter.control.strategy"
values = ["ups_only", "coordinated"]
"""

# the fault-injection hook below runs in the workers, which cannot import this test module
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def kill_worker_once(marker: str, target: int, cid: int) -> None:
    """Kill the worker process running chunk ``target`` the first time it is attempted."""
    if cid == target and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)


@pytest.fixture(scope="module")
def sweep_and_reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dask_sweep")
    sweep = tmp / "sweep.toml"
    sweep.write_text(f'base = "{BASE}"\n' + BODY)
    spec = load_sweep(sweep)
    run_sweep(spec, tmp / "ref", chunk_size=4, progress=False, verbose=False)   # warms the cache
    return spec, pd.read_parquet(tmp / "ref" / "metrics.parquet"), tmp


def sweep_with_a_killed_worker(spec, out: Path, n_workers: int, chunk: int) -> dict:
    """Run ``spec`` on a loopback LocalCluster of ``n_workers``, killing the worker of chunk
    ``chunk`` the first time it is attempted; the fault injection must have run."""
    from distributed import LocalCluster

    marker = out.with_suffix(".marker")
    # generous comm timeouts: on a loaded CI host (two test processes on two cores) the client
    # once lost the scheduler while the killed worker's nanny restarted it (default 30 s)
    with dask.config.set({"distributed.comm.timeouts.connect": "120s",
                          "distributed.comm.timeouts.tcp": "120s"}), \
            LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                         host="127.0.0.1", dashboard_address=None) as cluster:
        hook = functools.partial(kill_worker_once, str(marker), chunk)
        summary = run_sweep(spec, out, scheduler=cluster.scheduler_address, chunk_size=4,
                            progress=False, verbose=False, _chunk_hook=hook)
    assert marker.exists(), "the fault injection did not run"
    return summary


def test_scheduler_address_and_a_killed_worker(sweep_and_reference):
    spec, ref, tmp = sweep_and_reference
    summary = sweep_with_a_killed_worker(spec, tmp / "dask", n_workers=2, chunk=3)
    assert summary["chunks_computed"] == 9
    got = pd.read_parquet(tmp / "dask" / "metrics.parquet")
    pd.testing.assert_frame_equal(ref, got, check_exact=True)
    assert (tmp / "ref" / "metrics.csv").read_bytes() == (tmp / "dask" / "metrics.csv").read_bytes()


def test_the_only_worker_killed_loses_nothing(sweep_and_reference):
    """With one worker, the killed worker held the only copy of everything: the sweep's job
    must be recomputed by the restarted worker (scattered data would be lost for good)."""
    spec, ref, tmp = sweep_and_reference
    sweep_with_a_killed_worker(spec, tmp / "dask-one", n_workers=1, chunk=2)
    got = pd.read_parquet(tmp / "dask-one" / "metrics.parquet")
    pd.testing.assert_frame_equal(ref, got, check_exact=True)


def test_workers_option_starts_a_loopback_cluster(sweep_and_reference):
    spec, ref, tmp = sweep_and_reference
    run_sweep(spec, tmp / "local", workers=2, chunk_size=6, progress=False, verbose=False)
    got = pd.read_parquet(tmp / "local" / "metrics.parquet")
    pd.testing.assert_frame_equal(ref, got, check_exact=True)
