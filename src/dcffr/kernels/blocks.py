"""Control blocks of the compiled models: small inlined functions, each tested alone.

Each block is a pure scalar function (no arrays, no state), so that the kernels call it inside
their branch-free lane loops and ``tests/test_blocks.py`` checks it against a hand-computed
value. Selects (``a if c else b``) instead of branches keep the lane loops vectorisable.
Conventions follow ANDES' block library (``andes/core/block.py``: ``DeadBand``,
``LagAntiWindup``) and IEEE Std 421.5-2016 (non-windup limits, Annex E).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import register_jitable

from .common import FASTMATH

# Decaying lags approach 0 exponentially and would end in subnormal numbers (~100 cycles per
# operation on x86); states below this magnitude are set to exactly 0 after each step.
FLUSH_BELOW = 1e-150

_JIT = dict(cache=True, error_model="numpy", fastmath=FASTMATH)
#: the lane accessors are typed once per argument type, not once per constant row: numba
#: compiles a plain ``@njit`` function called with constant arguments once for each constant
#: (``Literal`` types), ~0.05 s each, ~50 of them in a cold ``dcffr run`` (docs/kernels.md)
_ACCESSOR = register_jitable(error_model="numpy", fastmath=FASTMATH)


@_ACCESSOR
def lane(a, row, lanes, b):
    """Entry of lane ``b`` in row ``row`` of a structure-of-arrays block: ``a[row * lanes + b]``.

    The index is unsigned, so numba does not wrap negative ones: that select would make the
    addresses of a lane loop non-affine and stop its vectorisation.
    """
    return a[np.uint64(row * lanes + b)]


@_ACCESSOR
def set_lane(a, row, lanes, b, value):
    """Write ``value`` to lane ``b`` of row ``row``: ``a[row * lanes + b] = value``."""
    a[np.uint64(row * lanes + b)] = value


@njit(**_JIT)
def clip(v, lo, hi):
    """min(max(v, lo), hi); ``lo <= hi`` is the caller's duty."""
    return min(max(v, lo), hi)


@njit(**_JIT)
def flush_tiny(v):
    """0 for |v| < FLUSH_BELOW (no subnormals in decaying lags), else v."""
    return 0.0 if abs(v) < FLUSH_BELOW else v


@njit(**_JIT)
def deadband_step(df_hz, db_hz):
    """Step (non-continuous) deadband [Hz]: e = df if |df| > db, else 0.

    The output jumps from 0 to +-db when the deviation leaves the band (paper Fig. 4).
    """
    return df_hz if abs(df_hz) > db_hz else 0.0


@njit(**_JIT)
def deadband_continuous(df_hz, db_hz):
    """Continuous deadband [Hz]: e = df - sign(df) * db if |df| > db, else 0 (no jump)."""
    return df_hz - np.sign(df_hz) * db_hz if abs(df_hz) > db_hz else 0.0


@njit(**_JIT)
def nonwindup_rate(rate, x, lo, hi):
    """Rate of a state with a non-windup limit lo <= x <= hi [state units/s].

    dx/dt = 0 while x >= hi and rate > 0, or x <= lo and rate < 0; else dx/dt = rate. The
    caller clamps x to [lo, hi] after each step (IEEE 421.5-2016 E.5, ANDES LagAntiWindup).
    """
    blocked = ((x >= hi) & (rate > 0.0)) | ((x <= lo) & (rate < 0.0))
    return 0.0 if blocked else rate


@njit(**_JIT)
def nonwindup_lag(x, u, inv_tau, lo, hi):
    """First-order lag T dx/dt = u - x with a non-windup limit lo <= x <= hi.

    inv_tau = 1/T [1/s]; returns dx/dt [units of x per s] (see :func:`nonwindup_rate`).
    """
    return nonwindup_rate((u - x) * inv_tau, x, lo, hi)


@njit(**_JIT)
def soc_taper(soc_margin, inv_taper):
    """BMS taper factor in [0, 1]: clip(margin / taper, 0, 1).

    soc_margin = distance to the SOC limit [-] (e.g. soc - soc_floor); inv_taper = 1/taper
    width [-]. Power falls linearly to 0 over the last ``taper`` of SOC before the limit.
    """
    return clip(soc_margin * inv_taper, 0.0, 1.0)


@njit(**_JIT)
def ups_limits(soc, facility_load_mw, discharge_max_mw, charge_max_mw, soc_floor, soc_max,
               inv_taper, allow_export):
    """(lower, upper) UPS power limits [MW], + = discharge.

    upper = discharge_max * taper(soc - soc_floor), also <= max(facility load, 0) unless
    export is allowed (no-export: the UPS only offsets the facility's own load);
    lower = -charge_max * taper(soc_max - soc). soc_floor already holds the backup reserve
    (max(soc_min, reserve / energy)).
    """
    hi = discharge_max_mw * soc_taper(soc - soc_floor, inv_taper)
    lo = -charge_max_mw * soc_taper(soc_max - soc, inv_taper)
    hi_no_export = min(hi, max(facility_load_mw, 0.0))
    return lo, (hi if allow_export else hi_no_export)
