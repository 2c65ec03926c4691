"""replay.run.hold_and_input against hand-computed holds and deviations: gaps skipped or held,
hold or linear interpolation, chunks cut before, at and after a gap and at the end."""

from __future__ import annotations

import numpy as np
import pytest

from dcffr.io.frequency import FrequencyGap, FrequencyRecording
from dcffr.replay.run import hold_and_input

T = [0.0, 1.0, 2.0, 5.0, 6.0]                  # a gap after sample 2 (2 s -> 5 s)
F = [50.1, 49.9, 50.0, 50.2, 50.05]


def recording(policy: str) -> FrequencyRecording:
    t, f = np.array(T), np.array(F)
    t.flags.writeable = f.flags.writeable = False
    return FrequencyRecording(time_s=t, frequency_hz=f, nominal_hz=50.0, nominal_source="given",
                              unit="Hz", sampling_interval_s=1.0,
                              gaps=(FrequencyGap(2.0, 3.0),), gap_policy=policy,
                              gap_index=np.array([2], dtype=np.int64))


def expected(policy: str, interpolation: str, a: int, b: int):
    """Sample by sample from the definitions: hold to the next sample (0 for the last one and,
    skipping gaps, the one before a gap); the deviation of the sample, or with linear
    interpolation the mean of it and its successor (not across a gap)."""
    hold, df = [], []
    for k in range(a, b):
        last = k == len(T) - 1
        before_gap = k == 2
        hold.append(0.0 if last or (before_gap and policy == "skip") else T[k + 1] - T[k])
        mean = interpolation == "linear" and not last and not before_gap
        df.append(0.5 * (F[k] + F[k + 1]) - 50.0 if mean else F[k] - 50.0)
    return hold, df


@pytest.mark.parametrize("policy", ["skip", "hold"])
@pytest.mark.parametrize("interpolation", ["hold", "linear"])
@pytest.mark.parametrize("a, b", [(0, 5), (0, 2), (0, 3), (1, 4), (2, 3), (3, 5), (4, 5), (2, 2)])
def test_hold_and_input_equals_the_definitions(policy, interpolation, a, b):
    hold, df = hold_and_input(recording(policy), a, b, interpolation)
    want_hold, want_df = expected(policy, interpolation, a, b)
    assert hold.tolist() == want_hold and df.tolist() == want_df
    assert hold.dtype == df.dtype == np.float64 and hold.shape == df.shape == (b - a,)
