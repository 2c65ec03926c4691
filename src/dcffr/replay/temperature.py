"""Cell temperature of a replay (docs/replay.md, "Cell temperature"): a constant
(``--temperature-c``) or a column of the trace (``--temperature-column``, read with the
frequency by :func:`dcffr.io.frequency.read_frequency`), fed per sample into the ageing model.

``temperature_c`` in summary.json is the time-weighted mean cell temperature over the analysed
time (each sample held for its interval, as the frequency; gaps skipped are left out) — for a
constant, the constant itself; ``temperature_min_c`` / ``temperature_max_c`` are the extremes
over the samples that hold for a positive time; ``temperature_column`` names the column (None
for a constant).
"""

from __future__ import annotations

import math

import numpy as np

from ..io.frequency import TEMPERATURE_RANGE_C, FrequencyRecording
from ..params import ScenarioError

#: cell temperature when neither a constant nor a column is given [°C]
DEFAULT_TEMPERATURE_C = 25.0


def replay_temperature(recording: FrequencyRecording, temperature_c: float | None
                       ) -> float | None:
    """The constant cell temperature [°C] of a replay, or None when the recording carries a
    temperature column. Both given, or a constant outside [-40, 80] °C: ScenarioError."""
    if recording.temperature_c is not None:
        if temperature_c is not None:
            raise ScenarioError(
                f"temperature_c = {temperature_c!r} and temperature_column = "
                f"{recording.temperature_column!r}: give one (CLI: --temperature-c or "
                "--temperature-column)")
        return None
    if temperature_c is None:
        return DEFAULT_TEMPERATURE_C
    lo, hi = TEMPERATURE_RANGE_C
    if not (isinstance(temperature_c, (int, float)) and not isinstance(temperature_c, bool)
            and lo <= temperature_c <= hi):
        raise ScenarioError(f"temperature_c = {temperature_c!r}: must be within "
                            f"[{lo:g}, {hi:g}] °C")
    return float(temperature_c)


class TemperatureTally:
    """The cell temperature of each chunk and what summary.json reports about it."""

    def __init__(self, recording: FrequencyRecording, constant_c: float | None):
        self.recording = recording
        self.constant_c = constant_c
        self.weighted = 0.0          # ∫ T dt [°C s]
        self.held_s = 0.0
        self.lo, self.hi = math.inf, -math.inf

    def chunk(self, a: int, b: int, hold: np.ndarray) -> np.ndarray:
        """Samples a..b-1: the temperature [°C] for the ageing model (one value for a
        constant, else one per sample), tallied with each sample's hold [s]."""
        if self.constant_c is not None:
            return np.array([self.constant_c])
        temp = self.recording.temperature_c[a:b]
        held = hold > 0.0
        if held.any():
            self.weighted += float(temp @ hold)
            self.held_s += float(hold.sum())
            self.lo = min(self.lo, float(temp[held].min()))
            self.hi = max(self.hi, float(temp[held].max()))
        return temp

    def summary(self) -> dict:
        if self.constant_c is not None:
            c = self.constant_c
            return {"temperature_c": c, "temperature_min_c": c, "temperature_max_c": c,
                    "temperature_column": None}
        held = self.held_s > 0.0
        return {"temperature_c": self.weighted / self.held_s if held else None,
                "temperature_min_c": self.lo if held else None,
                "temperature_max_c": self.hi if held else None,
                "temperature_column": self.recording.temperature_column}
