"""The prescribed kernel's input for a chunk of a recording (:func:`dcffr.replay.run.hold_and_input`).

One compiled pass over the chunk instead of numpy's passes (the differences of the time
stamps, the deviation, the linear mean, each a separate array operation): the same IEEE
operations in the same order (no fast-math), so the same bits. The GIL is released.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def hold_and_deviation(time_s, frequency_hz, nominal_hz, gap_index, a, b, linear, skip_gaps):
    """Samples a..b-1 of a recording (``time_s`` [s], ``frequency_hz`` [Hz], ``gap_index``
    sorted: the last sample before each gap): (how long each is held [s], the deviation from
    ``nominal_hz`` held over it [Hz]).

    hold = t[k + 1] - t[k] (0 for the recording's last sample, and with ``skip_gaps`` for the
    last sample before each gap); deviation f[k] - nominal, with ``linear`` the mean of the
    sample and its successor, 0.5 (f[k] + f[k + 1]) - nominal, except before a gap."""
    n = b - a
    n_next = min(b + 1, time_s.size) - a - 1      # samples with a successor in the recording
    hold = np.empty(n)
    df = np.empty(n)
    if linear:
        for i in range(n_next):
            hold[i] = time_s[a + i + 1] - time_s[a + i]
            df[i] = 0.5 * (frequency_hz[a + i] + frequency_hz[a + i + 1]) - nominal_hz
    else:
        for i in range(n_next):
            hold[i] = time_s[a + i + 1] - time_s[a + i]
            df[i] = frequency_hz[a + i] - nominal_hz
    for i in range(max(n_next, 0), n):
        hold[i] = 0.0
        df[i] = frequency_hz[a + i] - nominal_hz
    for g in range(np.searchsorted(gap_index, a), np.searchsorted(gap_index, b)):
        i = gap_index[g] - a
        if linear and i < n_next:
            df[i] = frequency_hz[a + i] - nominal_hz
        if skip_gaps:
            hold[i] = 0.0
    return hold, df
