"""Lanes of independent data centers stepped by the prescribed-frequency kernel, chunk after
chunk (the state, the delay ring and the step coefficients carry over, so that any chunking
gives the result of one pass)."""

from __future__ import annotations

from typing import Sequence

import numba
import numpy as np

from ..kernels import prescribed as kernel
from ..kernels.datacenter import (N_PARAMS, N_STATES, P_DELAY_STEPS, P_MEAS0, P_STRATEGY,
                                  STRATEGIES, pack_datacenter)
from ..kernels.measurement import N_MEAS_STATES, meas_width, ring_width
from ..kernels.prescribed_product_block import slots_for
from ..models.datacenter import DataCenter

#: the site model's longest step [s]: a longer hold is cut into equal sub-steps
MAX_STEP_S = 1.0


class PrescribedLanes:
    """One lane per data center. ``sample_interval_s`` converts the measurement delay into a
    number of samples (rounded); ``trace[b]`` is the row of the frequency input lane b reads;
    ``sites[b]`` its site index (the measurement noise's seed offset; default b)."""

    def __init__(self, datacenters: Sequence[DataCenter], sample_interval_s: float,
                 trace: Sequence[int] | None = None, max_step_s: float = MAX_STEP_S,
                 sites: Sequence[int] | None = None):
        self.datacenters = tuple(datacenters)
        self.lanes = len(self.datacenters)
        sites = range(self.lanes) if sites is None else sites
        rows = np.stack([pack_datacenter(d, sample_interval_s, site)
                         for d, site in zip(self.datacenters, sites)])
        self.rows = rows                                       # (lanes, N_PARAMS)
        self.p = np.ascontiguousarray(rows.T).reshape(-1)      # lane-minor: p[j * lanes + b]
        self.trace = np.zeros(self.lanes, dtype=np.int64) if trace is None else \
            np.asarray(trace, dtype=np.int64)
        self.max_step_s = float(max_step_s)
        width = int(rows[:, P_DELAY_STEPS].max()) + 1
        self.x = np.zeros(N_STATES * self.lanes)
        self.clock = np.zeros(kernel.N_CLOCK)
        self.ring = np.zeros((self.lanes, width))
        self.held = np.zeros(self.lanes)
        self.coef = np.zeros(2 * kernel.N_RATES * self.lanes)
        self.meas_state = np.zeros((self.lanes, N_MEAS_STATES))
        self.meas_ring = np.zeros((self.lanes, 2, ring_width(rows, P_MEAS0)))
        kernel.prescribed_init(self.p, self.lanes, self.x, self.clock, self.ring, self.held)
        ideal = np.array([not meas_width(r, 1, 0, P_MEAS0, 1)[0] for r in rows], dtype=np.bool_)
        self.blocks = kernel.lane_blocks(self.p, self.lanes, numba.get_num_threads(), ideal)
        # the fast path (kernels.prescribed.run_one_lane): no product controller, ideal meter
        fast = [r[P_STRATEGY] != STRATEGIES["product"] and i for r, i in zip(rows, ideal)]
        self.fast_blocks = np.array([all(fast[a:b]) for a, b in
                                     zip(self.blocks[:-1], self.blocks[1:])], dtype=np.bool_)
        # product lanes with an ideal meter: kernels.prescribed_product.run_product_lane
        # (one lane), prescribed_product_block.run_product_block (several)
        product = [r[P_STRATEGY] == STRATEGIES["product"] and i for r, i in zip(rows, ideal)]
        self.product_blocks = np.array([all(product[a:b]) for a, b in
                                        zip(self.blocks[:-1], self.blocks[1:])],
                                       dtype=np.bool_)
        self.product_lanes = np.array(product, dtype=np.bool_)
        assert rows.shape[1] == N_PARAMS

    @property
    def all_fast(self) -> bool:
        """Whether every lane takes the fast path (``kernels.prescribed.run_one_lane``)."""
        return bool(self.fast_blocks.all())

    @property
    def product_fast(self) -> bool:
        """Whether every lane is a product lane with an ideal meter
        (``kernels.prescribed_product.run_product_lane``, ``run_product_block``)."""
        return bool(self.product_lanes.all())

    def lane_args(self, df_hz: np.ndarray, hold_s: np.ndarray, rec: np.ndarray) -> tuple:
        """For a caller that steps the lanes itself (every lane fast, see :attr:`all_fast`, or
        every lane a product lane with an ideal meter, :attr:`product_fast`; distinct lanes may
        run side by side on threads): ``run_one_lane``'s (``run_product_lane``'s) arguments for
        the chunk's samples without the lane index, each lane's clock a row of ``clocks``
        (lanes, N_CLOCK), all from the chunk's first clock
        (:func:`~dcffr.kernels.replay_stats.step_fold_lanes`,
        :func:`~dcffr.kernels.replay_stats.step_fold_product_lanes`). Every lane must be
        stepped through the chunk; then call :meth:`lanes_stepped`."""
        df = np.ascontiguousarray(np.atleast_2d(df_hz), dtype=np.float64)
        hold = np.ascontiguousarray(hold_s, dtype=np.float64)
        clocks = np.tile(self.clock, (self.lanes, 1))
        self._lane_clocks = clocks
        return (self.p, self.lanes, df, self.trace, hold, self.max_step_s, self.x, clocks,
                self.ring, self.held, self.coef, rec)

    def lanes_stepped(self) -> None:
        """After every lane of the chunk of :meth:`lane_args` was stepped: advance the clock
        (every lane's clock ends the same; :func:`~dcffr.kernels.prescribed.prescribed_run`
        keeps the first)."""
        self.clock[:] = self._lane_clocks[0]

    def run(self, df_hz: np.ndarray, hold_s: np.ndarray, rec: np.ndarray | None = None
            ) -> np.ndarray:
        """Step through ``hold_s.size`` samples: ``df_hz`` (n_traces, n) frequency deviation
        held over each sample [Hz], ``hold_s`` (n,) how long [s] (0: state carried unchanged).
        Returns the record (N_REC, lanes, n): dc_eval's outputs at each sample, then the mean
        UPS power over its hold [MW] and the IT energy deferred over it [MWh]."""
        df = np.ascontiguousarray(np.atleast_2d(df_hz), dtype=np.float64)
        hold = np.ascontiguousarray(hold_s, dtype=np.float64)
        n = hold.size
        if rec is None or rec.shape[2] < n:
            rec = np.empty((kernel.N_REC, self.lanes, n))
        args = (self.p, self.lanes, df, self.trace, hold, self.max_step_s, self.x, self.clock,
                self.ring, self.held, self.coef, rec, self.meas_state, self.meas_ring)
        if self.lanes == 1 and self.fast_blocks[0]:   # no thread start per call
            kernel.run_one_lane(self.p, 1, 0, df, self.trace, hold, self.max_step_s, self.x,
                           self.clock, self.ring, self.held, self.coef, rec)
        elif self.lanes == 1 and self.product_blocks[0]:
            kernel.run_product_lane(self.p, 1, 0, df, self.trace, hold, self.max_step_s, self.x,
                               self.clock, self.ring, self.held, self.coef, rec)
        elif self.blocks.size == 2 and self.product_blocks[0]:   # no thread start per call
            kernel.run_product_block(self.p, self.lanes, 0, self.lanes, df, self.trace, hold,
                                     self.max_step_s, self.x, self.clock, self.ring, self.held,
                                     self.coef, rec, slots_for(self.p, self.lanes, 0,
                                                               self.lanes))
        elif self.blocks.size == 2 and not self.fast_blocks[0]:
            kernel.run_lanes(*args)                    # one block: no thread start per call
        else:
            kernel.prescribed_run(*args, self.blocks, self.fast_blocks, self.product_blocks)
        return rec[:, :, :n]
