"""Reader of measured grid-frequency recordings (CSV or Parquet), one for the replay and the
prescribed-frequency grid.

:func:`read_frequency` reads one or several files that form one recording, checks them and
returns a :class:`FrequencyRecording`; :func:`frequency_profile` builds one from arrays (an
inline breakpoint profile). The rules below are also in ``docs/frequency-data.md``; nothing is
fixed silently: every rule either raises :class:`~dcffr.params.ScenarioError` (naming the file,
the reason and what would be accepted) or is counted in the result.

Input
    CSV (UTF-8, ``,`` ``;`` or tab separated, optionally gzip-compressed) or Parquet (told
    apart by the Parquet magic bytes, not the name). The time column holds seconds (any origin)
    or ISO-8601 timestamps, with a zone offset / ``Z`` (converted to UTC) or naive (taken as
    written: a uniform clock, no zone). Columns are found by name (:data:`TIME_NAMES`,
    :data:`FREQUENCY_NAMES`, compared lower-case with spaces, ``-`` and brackets as ``_``) or
    given with ``time_column=`` / ``frequency_column=``. Files are read in blocks (CSV: 16 MB
    chunks cut at line ends, each parsed by ``pyarrow.csv.read_csv``; Parquet: by row group),
    so only float64 time and frequency (16 B/sample; 24 with a temperature column) are kept,
    never a column of timestamp strings (the checks are compiled passes over blocks,
    :mod:`dcffr.kernels.frequency_scan`; the intervals' median is a radix selection). Beyond
    :data:`SPILL_SAMPLES` they are kept in temporary files in TMPDIR (no name on disk),
    mapped, with only the blocks in use resident: memory is bounded for any length (a walk
    by chunks calls :meth:`FrequencyRecording.release_before`; docs/frequency-data.md
    "Recordings of any length").

Unit (``unit = "hz" | "mhz" | "hz-deviation" | "mhz-deviation"``, default ``"hz"``)
    The unit is detected from the values of each file and must agree with ``unit``: absolute
    values lie far from zero with a small relative spread (median of |x - median| at most
    10 % of the median) and are mHz when median/1000 is within 1 Hz of 50/60 Hz (or
    ``nominal_hz``), otherwise Hz; any other series is a deviation, in Hz if |median| <= 1 and
    the 99th percentile of |value| is at most 5, otherwise in mHz (up to 5000). A mismatch
    raises, naming the likely unit and the option (``unit="mhz-deviation"``, CLI ``--unit
    mhz-deviation``). Between the two deviation units only an impossible choice (a spread above
    5 Hz read as Hz) is refused: a quiet mHz deviation cannot be told from a Hz deviation.

Nominal frequency
    Detected as 50 or 60 Hz (the one within 1 Hz of the median of each file), or given with
    ``nominal_hz`` (then the median must be within 1 Hz of it). Deviation units need it given.

Rules per sample (counts in the result and in :meth:`FrequencyRecording.summary`)
    1. *NaN*: a row whose time or frequency is empty/NaN/inf is dropped and counted
       (``nan_samples``). Its timestamp still counts for the sampling interval (rule 4).
    2. *Out of order*: a row whose timestamp is earlier than the previous row's is counted
       (``out_of_order_samples``) and the recording is stably sorted — but only when every
       such backward step is at most twice the median sampling interval (a late-logged
       sample). A longer step back (a clock reset, a repeated hour of naive local time at a
       daylight-saving change, a file pasted twice) raises: sorting would interleave two
       stretches of time.
    3. *Duplicate timestamps*: after sorting, of rows with equal timestamps the first is kept
       and the others dropped and counted (``duplicate_timestamps``); those whose frequency
       differs from the kept one are also counted in ``conflicting_duplicates``. Two files
       that share only their boundary timestamp are one such duplicate.
    4. *Sampling interval*: the median of the intervals between the timestamps left after
       rule 3 (computed in single precision and rounded to 7 significant digits); it must be
       within [10 ms, 60 s].
    5. *Impossible values*: a frequency outside nominal ± 5 Hz (:data:`IMPOSSIBLE_BAND_HZ`) is
       dropped and counted (``impossible_samples``). (A wrong unit or nominal moves the median
       and is refused by the unit check before this rule.)
    6. *Gaps*: after rules 1–5, every interval longer than twice the median sampling interval
       (relative tolerance 1e-6 for float rounding) is a gap, listed with ``start_s`` (time of
       the last sample before it) and ``duration_s`` (the whole interval to the next sample).
       ``gaps="skip"`` (default): the recording is cut into segments at the gaps; the consumer
       carries its state across a gap unchanged and leaves the gap's time out of every
       statistic. ``"hold"``: the gaps are listed but the recording is one segment, the last
       value held across each gap. ``"fail"``: a gap raises.
    7. *Temperature* (only with ``temperature_column=``, cell temperature in °C, never found
       by name): it travels with its row through rules 1–6 (a dropped row drops its
       temperature; of duplicates the first row's is kept; sorted with its time). Every kept
       sample must have a finite temperature within [-40, 80] °C; otherwise the recording is
       refused with the count and the first time (no sample is dropped or filled for a
       missing temperature: that would change the frequency samples).

Several files are one recording: ordered by their first timestamp, each must start at or after
the previous one's last timestamp (equal = a boundary duplicate, rule 3; earlier = overlap,
refused); all must have the same kind of time (all seconds on one origin, all naive or all with
an offset), the same unit and nominal frequency. Seconds restarted at 0 in each file cannot be
joined (they overlap): give ISO timestamps.

Time in the result is float64 seconds from the first kept sample (``time_s[0] == 0``); the
absolute start (UTC or naive) is in ``start`` when the file had timestamps.
"""

from __future__ import annotations

import codecs
import csv
import errno
import hashlib
import math
import mmap
import os
import re
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..params import ScenarioError

#: Column names recognised as time / frequency (after :func:`_normalise`); two matching
#: columns in one file are an ambiguity that asks for ``time_column=`` / ``frequency_column=``.
TIME_NAMES = ("time_s", "time", "timestamp", "datetime", "date_time", "time_utc", "utc",
              "dtm", "t_s", "t", "seconds", "ts")
FREQUENCY_NAMES = ("frequency_hz", "frequency", "freq_hz", "freq", "f_hz", "f", "frequency_mhz",
                   "f_mhz", "value")
UNITS = ("hz", "mhz", "hz-deviation", "mhz-deviation")
GAP_POLICIES = ("skip", "hold", "fail")
INTERPOLATIONS = ("hold", "linear")
DETECTABLE_NOMINALS_HZ = (50.0, 60.0)
NOMINAL_BAND_HZ = 1.0          #: the median must be within this of the nominal frequency [Hz]
IMPOSSIBLE_BAND_HZ = 5.0       #: a sample outside nominal ± this is impossible [Hz]
GAP_FACTOR = 2.0               #: an interval longer than this × the median is a gap
MIN_INTERVAL_S, MAX_INTERVAL_S = 0.01, 60.0   #: accepted median sampling interval [s]
TEMPERATURE_RANGE_C = (-40.0, 80.0)   #: accepted cell temperature of a temperature column [°C]
ACCEPTED = ("accepted: a CSV (UTF-8; ',', ';' or tab separated; may be gzip-compressed) or "
            "Parquet file with a time column (seconds, or ISO-8601 timestamps with or without a "
            "zone offset) and a numeric frequency column, at least two samples")

#: a recording whose buffer would hold more samples than this is held in temporary files
#: (:class:`_Spill`; docs/frequency-data.md "Recordings of any length")
SPILL_SAMPLES = 1 << 22
_BLOCK = 1 << 20               # samples per block in the whole-array passes (bounded temporaries)
_SORT_MOVES_PER_ROW = 4        # rule 2's insertion pass gives way to an argsort beyond this
_CSV_CHUNK_BYTES = 16 << 20   # bytes of CSV parsed at once (8–32 MB: same speed)
_HEAD_BYTES = 1 << 18         # bytes read to find the header, the delimiter and the time type
_CLASSIFY_SAMPLES = 1 << 18    # values used to classify the unit (an even stride over the file)
_OFFSET_RE = r"(Z|z|[+-]\d\d(:?\d\d)?)$"
_NS = 1_000_000_000
_REL_TOL = 1e-6                # relative tolerance of the interval comparisons (float rounding)
_PAGE = mmap.PAGESIZE


@dataclass(frozen=True)
class FrequencyGap:
    """An interval between two samples longer than twice the median sampling interval."""

    start_s: float      #: time of the last sample before the gap [s from the start]
    duration_s: float   #: interval to the next sample [s]


@dataclass(frozen=True)
class SourceFile:
    path: str
    sha256: str
    rows: int           #: data rows read from the file (before the rules)


@dataclass(frozen=True, eq=False)
class FrequencyRecording:
    """A checked frequency recording; arrays are read-only. See the module docstring for rules."""

    time_s: np.ndarray             #: float64, seconds from the first sample (starts at 0)
    frequency_hz: np.ndarray       #: float64, absolute frequency [Hz]
    nominal_hz: float
    nominal_source: str            #: "detected" or "given"
    unit: str                      #: the unit the file was read in (one of UNITS)
    sampling_interval_s: float     #: median interval between timestamps [s]
    gaps: tuple[FrequencyGap, ...]
    gap_policy: str                #: "skip" or "hold" ("fail" never returns with gaps)
    start: pd.Timestamp | None = None   #: absolute time of time_s = 0 (UTC if the file had offsets)
    rows_read: int = 0
    nan_samples: int = 0
    out_of_order_samples: int = 0
    duplicate_timestamps: int = 0
    conflicting_duplicates: int = 0
    impossible_samples: int = 0
    sources: tuple[SourceFile, ...] = ()
    #: int64 index of the last sample before each gap (gap k starts at time_s[gap_index[k]])
    gap_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    #: float64 cell temperature of each sample [°C] (``temperature_column=``), else None
    temperature_c: np.ndarray | None = field(default=None, repr=False)
    temperature_column: str | None = None
    #: the temporary files holding the arrays of a long recording (None: held in memory)
    spill: "_Spill | None" = field(default=None, repr=False, compare=False)

    @property
    def samples(self) -> int:
        return int(self.time_s.size)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample [s] (gaps included)."""
        return float(self.time_s[-1])

    def release_before(self, sample: int) -> None:
        """Drop the pages of the samples before ``sample`` from the process's memory (a
        recording held in temporary files: they are read back from the file if used again);
        nothing for a recording held in memory. A consumer walking the recording calls it once
        per chunk (docs/frequency-data.md "Recordings of any length")."""
        if self.spill is not None:
            self.spill.release_before(int(sample))

    @property
    def gap_time_s(self) -> float:
        return float(sum(g.duration_s for g in self.gaps))

    @property
    def segments(self) -> tuple[slice, ...]:
        """Sample ranges to simulate one after the other, carrying the state across the cut:
        one per stretch between gaps with ``gap_policy="skip"``, a single one with ``"hold"``."""
        if self.gap_policy == "hold" or not len(self.gap_index):
            return (slice(0, self.samples),)
        bounds = np.concatenate(([0], self.gap_index + 1, [self.samples]))
        return tuple(slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]))

    def in_gap(self, time_s) -> np.ndarray:
        """True for the times strictly inside a listed gap (whatever the gap policy)."""
        t = np.asarray(time_s, dtype=np.float64)
        if not len(self.gap_index):
            return np.zeros(t.shape, dtype=bool)
        lo, hi = self.time_s[self.gap_index], self.time_s[self.gap_index + 1]
        k = np.searchsorted(lo, t, side="right") - 1
        inside = k >= 0
        kk = np.where(inside, k, 0)
        return inside & (t > lo[kk]) & (t < hi[kk])

    def frequency_at(self, time_s, interpolation: str = "hold") -> np.ndarray:
        """Frequency [Hz] at the given times [s from the start], e.g. a simulation's finer grid.

        ``"hold"`` (default): the last sample at or before t (a time within 1e-6 sampling
        intervals of a sample counts as at it). ``"linear"``: straight line between samples.
        Inside a gap the last value is held in both modes (no line is drawn across missing
        data); use :meth:`in_gap` to leave those times out. Times outside [0, duration_s] raise.
        """
        if interpolation not in INTERPOLATIONS:
            raise ScenarioError(f"interpolation = {interpolation!r}: must be one of "
                                + ", ".join(repr(i) for i in INTERPOLATIONS))
        t = np.asarray(time_s, dtype=np.float64)
        tol = 1e-6 * self.sampling_interval_s
        if t.size and (not np.all(np.isfinite(t)) or t.min() < -tol
                       or t.max() > self.duration_s + tol):
            raise ScenarioError(f"frequency times from {float(t.min())!r} s to "
                                f"{float(t.max())!r} s: the recording covers only "
                                f"[0, {self.duration_s!r}] s")
        idx = np.clip(np.searchsorted(self.time_s, t + tol, side="right") - 1, 0, self.samples - 1)
        held = self.frequency_hz[idx]
        if interpolation == "hold":
            return held
        return np.where(self.in_gap(t), held, np.interp(t, self.time_s, self.frequency_hz))

    def summary(self) -> dict:
        """The detected properties as flat JSON-ready values (units in the key names)."""
        return {
            "samples": self.samples, "rows_read": self.rows_read,
            "duration_s": self.duration_s,
            "start": None if self.start is None else self.start.isoformat(),
            "nominal_hz": self.nominal_hz, "nominal_source": self.nominal_source,
            "unit": self.unit, "sampling_interval_s": self.sampling_interval_s,
            "gap_policy": self.gap_policy,
            "gaps": [{"start_s": g.start_s, "duration_s": g.duration_s} for g in self.gaps],
            "gap_time_s": self.gap_time_s,
            "nan_samples": self.nan_samples, "out_of_order_samples": self.out_of_order_samples,
            "duplicate_timestamps": self.duplicate_timestamps,
            "conflicting_duplicates": self.conflicting_duplicates,
            "impossible_samples": self.impossible_samples,
            "sources": [{"path": s.path, "sha256": s.sha256, "rows": s.rows} for s in self.sources],
        }


# ---------------------------------------------------------------------------------------
# public constructors
# ---------------------------------------------------------------------------------------

def frequency_profile(time_s, frequency_hz, *,
                      nominal_hz: float | None = None) -> FrequencyRecording:
    """A prescribed frequency given as breakpoints (tests, prequalification profiles).

    ``time_s`` [s] must start at 0 and increase strictly, ``frequency_hz`` is absolute [Hz]; at
    least two points, all finite and within nominal ± 5 Hz. Breakpoints are not a sampled
    recording: no gap detection and no sampling-interval range (use :meth:`frequency_at` with
    ``"hold"`` for steps, ``"linear"`` for ramps).
    """
    t = np.array(time_s, dtype=np.float64).ravel()
    f = np.array(frequency_hz, dtype=np.float64).ravel()
    if t.size != f.size or t.size < 2:
        raise ScenarioError(f"frequency profile: time_s ({t.size}) and frequency_hz ({f.size}) "
                            "must have the same length, at least 2")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
        raise ScenarioError("frequency profile: time_s and frequency_hz must be finite")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ScenarioError(f"frequency profile: time_s must start at 0 and increase strictly "
                            f"(got {t[:5].tolist()}...)")
    nominal, source = _nominal("frequency profile", float(np.median(f)), nominal_hz, "hz")
    bad = np.abs(f - nominal) > IMPOSSIBLE_BAND_HZ
    if bad.any():
        raise ScenarioError(f"frequency profile: frequency_hz = {float(f[bad][0])!r} at "
                            f"time_s = {float(t[bad][0])!r}: must be within {nominal:g} ± "
                            f"{IMPOSSIBLE_BAND_HZ:g} Hz")
    t.flags.writeable = f.flags.writeable = False
    return FrequencyRecording(time_s=t, frequency_hz=f, nominal_hz=nominal, nominal_source=source,
                              unit="hz", sampling_interval_s=float(np.median(np.diff(t))),
                              gaps=(), gap_policy="hold", rows_read=int(t.size))


def read_frequency(paths: str | os.PathLike | Sequence[str | os.PathLike], *,
                   time_column: str | None = None, frequency_column: str | None = None,
                   unit: str = "hz", nominal_hz: float | None = None,
                   gaps: str = "skip",
                   temperature_column: str | None = None) -> FrequencyRecording:
    """Read one recording from one file or several consecutive files (CSV or Parquet).

    ``unit`` is what the frequency column holds (one of :data:`UNITS`); ``nominal_hz`` is
    detected (50/60) when None; ``gaps`` is ``"skip"``, ``"hold"`` or ``"fail"``;
    ``temperature_column`` names a column of cell temperatures [°C] carried with each sample
    (rule 7). All rules and what the result holds: module docstring and
    ``docs/frequency-data.md``.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise ScenarioError("frequency: no file given")
    if unit not in UNITS:
        raise ScenarioError(f"unit = {unit!r}: must be one of " + ", ".join(map(repr, UNITS)))
    if gaps not in GAP_POLICIES:
        raise ScenarioError(f"gaps = {gaps!r}: must be one of "
                            + ", ".join(map(repr, GAP_POLICIES)))
    if nominal_hz is not None and not (isinstance(nominal_hz, (int, float))
                                       and 5.0 < nominal_hz <= 1000.0):
        raise ScenarioError(f"nominal_hz = {nominal_hz!r}: must be a number in (5, 1000]")
    if unit.endswith("deviation") and nominal_hz is None:
        raise ScenarioError(f"unit = {unit!r}: a deviation does not tell the nominal frequency; "
                            "give nominal_hz (CLI: --nominal 50 or 60)")

    readers = [_open(p, time_column, frequency_column, temperature_column) for p in paths]
    kinds = {r.kind for r in readers}
    if len(kinds) > 1:
        listed = "; ".join(f"{r.path}: {_KIND_TEXT[r.kind]}" for r in readers)
        raise ScenarioError(f"frequency files: {listed}: one recording needs one kind of time "
                            "in all files")
    readers.sort(key=lambda r: r.first)
    origin = readers[0].first
    with ThreadPoolExecutor(1) as hashing:      # the files' digests beside the decode
        stop = threading.Event()
        digests = [hashing.submit(_sha256, r.path, stop) for r in readers]
        try:
            buf, sources, nominal, nominal_source = _read_files(readers, origin, unit,
                                                                nominal_hz, temperature_column)
        except BaseException:
            stop.set()             # the digests are not needed
            raise
        sources = [SourceFile(s.path, d.result(), s.rows) for s, d in zip(sources, digests)]

    pa.default_memory_pool().release_unused()    # Arrow's cached chunks, before the rules' arrays
    what = readers[0].path if len(readers) == 1 else f"{len(readers)} files from {readers[0].path}"
    rec = _apply_rules(what, buf, nominal, gaps)
    shift = rec.pop("shift_s")
    start = None if readers[0].kind == "seconds" else _timestamp(origin, shift, readers[0].kind)
    t_final, f_final = rec.pop("t"), rec.pop("v")
    t_final.flags.writeable = f_final.flags.writeable = False
    temp = rec.pop("extra")
    temp = (_check_temperature(what, t_final, temp[0], temperature_column, start, buf.release)
            if temp else None)
    spill = rec.pop("spill")
    if spill is not None:
        spill.release_before(t_final.size)          # the rules' last pages
    return FrequencyRecording(time_s=t_final, frequency_hz=f_final, nominal_hz=nominal,
                              nominal_source=nominal_source, unit=unit, gap_policy=gaps,
                              start=start, sources=tuple(sources), temperature_c=temp,
                              temperature_column=temperature_column, spill=spill, **rec)


def _read_files(readers, origin, unit, nominal_hz, temperature_column):
    """The files' rows into one buffer (time in s from ``origin``), the unit converted and the
    order of the files checked: (buffer, sources without digest, nominal [Hz], its source)."""
    buf = _Buffer(sum(r.rows_estimate for r in readers), temperature_column is not None)
    sources, nominal, nominal_source, previous = [], None, None, None
    for r in readers:
        a = buf.n
        lo = hi = math.nan
        for t_native, v, *temp in read_ahead(r.batches()):
            blo, bhi = buf.append(t_native, v, origin, r.kind, *temp)
            if not math.isnan(blo):
                lo, hi = (blo, bhi) if math.isnan(lo) else (min(lo, blo), max(hi, bhi))
        t, v = buf.t[a:buf.n], buf.v[a:buf.n]
        if t.size == 0:
            raise ScenarioError(f"{r.path}: empty (no data rows); {ACCEPTED}")
        nom, nom_src = _convert_unit(r.path, v, unit, nominal_hz,
                                     lambda lo, hi, a=a: buf.release(a + lo, a + hi))
        if nominal is not None and nom != nominal:
            raise ScenarioError(f"{r.path}: nominal frequency {nom:g} Hz, but {previous[0]} has "
                                f"{nominal:g} Hz: one recording has one nominal frequency")
        nominal, nominal_source = nom, nom_src
        if math.isnan(lo):
            raise ScenarioError(f"{r.path}: time column {r.time_column!r} holds no value; "
                                f"{ACCEPTED}")
        if previous is not None and lo < previous[1]:
            hint = (" (seconds restarted at 0 in each file cannot be joined: give ISO timestamps)"
                    if r.kind == "seconds" else "")
            raise ScenarioError(
                f"{r.path} overlaps {previous[0]}: it starts at {_when(lo, origin, r.kind)}, "
                f"before the other ends at {_when(previous[1], origin, r.kind)}; files of one "
                f"recording must follow each other{hint}")
        previous = (r.path, hi)
        sources.append(SourceFile(str(r.path), "", int(t.size)))
    return buf, sources, nominal, nominal_source


def read_ahead(batches: Iterator) -> Iterator:
    """The items of ``batches``, each produced on a worker thread while the caller handles the
    previous one (for work that releases the GIL: Arrow's decode, compiled kernels)."""
    with ThreadPoolExecutor(1) as worker:
        pending = worker.submit(next, batches, None)
        while (item := pending.result()) is not None:
            pending = worker.submit(next, batches, None)
            yield item


# ---------------------------------------------------------------------------------------
# the rules on the whole recording: compiled passes over blocks of _BLOCK samples, each block's
# pages released after it (a recording in temporary files, :class:`_Spill`); a mask only of a
# block, and only when a rule finds something
# ---------------------------------------------------------------------------------------

def _apply_rules(what, buf: "_Buffer", nominal: float, gaps: str) -> dict:
    from ..kernels import frequency_scan  # numba: imported on use

    release = buf.release
    t, v = buf.t[:buf.n], buf.v[:buf.n]
    extra = [] if buf.w is None else [buf.w[:buf.n]]     # the temperature, carried along
    rows = int(t.size)
    # rule 1 (time part): rows without a usable time (counted by the buffer's appends)
    nan_samples = buf.nonfinite_t
    if nan_samples:
        t, v, *extra = _compact(t, v, extra, lambda tb, vb: np.isfinite(tb), release)
    if t.size < 2:
        raise ScenarioError(f"{what}: {t.size} sample(s) with a time: at least two are needed; "
                            f"{ACCEPTED}")
    # rule 2: out of order
    backward, zeros, low, high = _interval_summary(t, release)
    if backward:
        median = _median_interval(t, positive_only=True, release=release)
        worst_dt = float(_key_value(int(low)))
        if -worst_dt > GAP_FACTOR * median * (1 + _REL_TOL):
            worst = _first_with_key(t, low, release)
            where = f"data row {worst + 2}"
            if nan_samples:
                where += " (counting only rows with a time)"
            if not isinstance(what, Path):
                where += " of the files joined in time order"
            raise ScenarioError(
                f"{what}: the time goes back by {-worst_dt:g} s at {where} "
                f"(from {float(t[worst])!r} to {float(t[worst + 1])!r} s after the start; median "
                f"interval {median:g} s): a clock reset, a repeated hour of naive local time at a "
                "daylight-saving change, or data pasted twice? Sorting would interleave two "
                "stretches of time; give timestamps with a zone offset or split the file there")
        _sort(t, v, extra, release)
        _, zeros, low, high = _interval_summary(t, release)
    # rule 3: duplicate timestamps (the later rows of a run of equal times)
    duplicates, conflicting = int(zeros), 0
    if duplicates:
        t, v, extra, conflicting = _drop_duplicates(t, v, extra, release)
        low = high = None                # the intervals before the compaction
    # rule 4: median sampling interval (timestamps of NaN rows included)
    if t.size < 2:
        raise ScenarioError(f"{what}: a single sample: at least two are needed; {ACCEPTED}")
    median = _median_interval(t, uniform_key=low if low is not None and low == high else None,
                              release=release)
    if not (MIN_INTERVAL_S * (1 - _REL_TOL) <= median <= MAX_INTERVAL_S * (1 + _REL_TOL)):
        raise ScenarioError(f"{what}: median sampling interval {median:g} s: must be within "
                            f"[{MIN_INTERVAL_S:g}, {MAX_INTERVAL_S:g}] s (resample the recording)")
    # rules 1 (frequency part) and 5: NaN and impossible values
    nan_v = impossible = 0
    for a, b in _blocks(t.size):
        n_nan, n_impossible = frequency_scan.bad_values(v[a:b], float(nominal),
                                                        IMPOSSIBLE_BAND_HZ, _NO_MASK)
        nan_v, impossible = nan_v + n_nan, impossible + n_impossible
        release(a, b)
    if nan_v or impossible:
        keep = np.empty(min(_BLOCK, t.size), dtype=bool)

        def valid(tb, vb):
            frequency_scan.bad_values(vb, float(nominal), IMPOSSIBLE_BAND_HZ, keep[:vb.size])
            return keep[:vb.size]

        t, v, *extra = _compact(t, v, extra, valid, release)
    if t.size < 2:
        raise ScenarioError(f"{what}: {t.size} valid sample(s): at least two are needed; "
                            f"{ACCEPTED}")
    shift = float(t[0])
    if shift != 0.0:
        for a, b in _blocks(t.size):
            t[a:b] -= shift
            release(a, b)
    # rule 6: gaps
    threshold = GAP_FACTOR * median * (1 + _REL_TOL)
    gap_idx = _long_intervals(t, threshold, release)
    gap_list = tuple(FrequencyGap(float(t[i]), float(t[i + 1] - t[i])) for i in gap_idx)
    if gaps == "fail" and gap_list:
        shown = ", ".join(f"{g.duration_s:g} s at {g.start_s:g} s" for g in gap_list[:5])
        more = ", ..." if len(gap_list) > 5 else ""
        raise ScenarioError(f"{what}: {len(gap_list)} gap(s) longer than {GAP_FACTOR:g} × the "
                            f"median interval {median:g} s ({shown}{more}) with gaps='fail'; "
                            "gaps='skip' leaves them out, 'hold' holds the last value")
    # the buffer may be larger than the rows read (an estimate): its untouched tail is never
    # paged in, so the result stays a view; copy only when many rows read were dropped (in
    # memory: the pages of a spilled buffer's tail are released, its file is sparse)
    if buf.spill is None and buf.n > 1.25 * t.size:
        t, v, extra = t.copy(), v.copy(), [x.copy() for x in extra]
    return dict(t=t, v=v, extra=extra, shift_s=shift, sampling_interval_s=median, gaps=gap_list,
                rows_read=rows, nan_samples=nan_samples + nan_v, out_of_order_samples=backward,
                duplicate_timestamps=duplicates, conflicting_duplicates=conflicting,
                impossible_samples=impossible, gap_index=gap_idx, spill=buf.spill)


_NO_INDEX = np.zeros(0, dtype=np.int64)
_NO_VALUES = np.zeros(0, dtype=np.float64)


def _keep(a: int, b: int) -> None:
    """The ``release`` of an array held in memory: nothing to drop."""


def _blocks(n: int) -> Iterator[tuple[int, int]]:
    """(a, b) of the blocks of _BLOCK samples covering 0..n."""
    for a in range(0, n, _BLOCK):
        yield a, min(a + _BLOCK, n)


def _interval_summary(t: np.ndarray, release=_keep) -> tuple:
    """:func:`~dcffr.kernels.frequency_scan.interval_summary` of the whole array, block by
    block: (negative, zero, smallest and largest order key of the float32 intervals)."""
    from ..kernels import frequency_scan  # numba: imported on use

    backward = zeros = 0
    low, high = 0xFFFFFFFF, 0
    for a, b in _blocks(t.size - 1):
        n_back, n_zero, lo, hi = frequency_scan.interval_summary(t[a:b + 1])
        backward, zeros, low, high = backward + n_back, zeros + n_zero, min(low, lo), max(high, hi)
        release(a, b)
    return backward, zeros, low, high


def _sort(t, v, extra, release) -> None:
    """Rule 2's stable sort in place, block by block (the rows move back by a few places:
    :func:`~dcffr.kernels.frequency_scan.insert_in_order`); when the rows would move back by
    more than _SORT_MOVES_PER_ROW places per row, one stable int64 argsort of what is left
    (8 B per sample; the same order: the insertion is stable)."""
    from ..kernels import frequency_scan  # numba: imported on use

    w = extra[0] if extra else _NO_VALUES
    budget = _SORT_MOVES_PER_ROW * t.size
    for a, b in _blocks(t.size):
        moves, stop = frequency_scan.insert_in_order(t, v, w, max(a, 1), b, budget)
        budget -= moves
        release(0, b)        # the insertion may reach back into released blocks
        if stop < b:
            order = np.argsort(t, kind="stable")
            t[:] = t[order]                  # in place: one temporary at a time
            v[:] = v[order]
            for x in extra:
                x[:] = x[order]
            return


def _drop_duplicates(t, v, extra, release) -> tuple:
    """Rule 3 in place, block by block (:func:`~dcffr.kernels.frequency_scan.drop_repeated_times`):
    (t, v, extra without the duplicates, the conflicting duplicates)."""
    from ..kernels import frequency_scan  # numba: imported on use

    w = extra[0] if extra else _NO_VALUES
    write, previous, kept, conflicting = 1, float(t[0]), float(v[0]), 0
    for a, b in _blocks(t.size):
        low = min(write, a)
        write, previous, kept, _, n_conflicting = frequency_scan.drop_repeated_times(
            t, v, w, max(a, 1), b, write, previous, kept)
        conflicting += n_conflicting
        release(low, b)
    return t[:write], v[:write], [x[:write] for x in extra], conflicting


def _long_intervals(t: np.ndarray, threshold_s: float, release) -> np.ndarray:
    """int64 i of every interval t[i+1] - t[i] longer than ``threshold_s`` (two block-wise
    passes: count, then fill)."""
    from ..kernels import frequency_scan  # numba: imported on use

    count = 0
    for a, b in _blocks(t.size - 1):
        count += frequency_scan.long_intervals(t[a:b + 1], threshold_s, _NO_INDEX)
        release(a, b)
    out = np.empty(count, dtype=np.int64)
    at = 0
    for a, b in _blocks(t.size - 1 if count else 0):
        found = frequency_scan.long_intervals(t[a:b + 1], threshold_s, _NO_INDEX)
        if found:
            frequency_scan.long_intervals(t[a:b + 1], threshold_s, out[at:at + found])
            out[at:at + found] += a
            at += found
        release(a, b)
    return out


def _first_with_key(t: np.ndarray, key, release=_keep) -> int:
    """Index of the first float32 interval with this order key (-1: none)."""
    from ..kernels import frequency_scan  # numba: imported on use

    for a, b in _blocks(t.size - 1):
        i = int(frequency_scan.first_with_key(t[a:b + 1], key))
        release(a, b)
        if i >= 0:
            return a + i
    return -1


def _zero_intervals(t: np.ndarray, count: int) -> np.ndarray:
    """Indices i + 1 of the ``count`` float32 intervals t[i+1] - t[i] that are 0 (int64)."""
    from ..kernels import frequency_scan  # numba: imported on use

    out = np.empty(count, dtype=np.int64)
    frequency_scan.zero_intervals(t, out)
    return out


def _interval_scan(t: np.ndarray) -> tuple[int, int, float, np.ndarray]:
    """Over the single-precision intervals: how many are negative, the first smallest one
    (index, value [s]) and the indices of the samples whose interval to the previous one is
    0 (duplicates: int64)."""
    backward, zeros, low, _ = _interval_summary(t)
    return (int(backward), _first_with_key(t, low), float(_key_value(int(low))),
            _zero_intervals(t, int(zeros)))


def _key_value(key: int) -> np.float32:
    """The float32 of an order-preserving key (:func:`~dcffr.kernels.frequency_scan._order_key`)."""
    u = key ^ 0x80000000 if key & 0x80000000 else ~key & 0xFFFFFFFF
    return np.array([u], dtype=np.uint32).view(np.float32)[0]


def _median_interval(t: np.ndarray, positive_only: bool = False,
                     uniform_key: int | None = None, release=_keep) -> float:
    """``np.median`` of the single-precision intervals (only the positive ones if
    ``positive_only``), exactly, rounded to 7 significant digits; NaN if there is none.
    A two-pass radix selection on the values' bit patterns (16 + 16 bits): memory is a few
    65536-bin histograms, not the 4 B/sample array of intervals. ``uniform_key``: the order
    key of every interval when all are equal (known from :func:`interval_summary`: no pass)."""
    from ..kernels import frequency_scan  # numba: imported on use

    if uniform_key is not None:
        return _rounded_median([_key_value(int(uniform_key))])

    def histogram(high, hist):
        for a, b in _blocks(t.size - 1):
            frequency_scan.key_histogram(t[a:b + 1], positive_only, high, hist)
            release(a, b)

    hist = np.zeros(frequency_scan.KEY_BINS, dtype=np.int64)
    histogram(-1, hist)
    n = int(hist.sum())
    if n == 0:
        return math.nan
    ranks = sorted({(n - 1) // 2, n // 2})
    cum = np.cumsum(hist)
    highs = [int(np.searchsorted(cum, r, side="right")) for r in ranks]
    low = {h: np.zeros(frequency_scan.KEY_BINS, dtype=np.int64) for h in set(highs)}
    for h, hl in low.items():
        histogram(h, hl)
    values = []
    for r, h in zip(ranks, highs):
        below = int(cum[h - 1]) if h else 0
        lo = int(np.searchsorted(np.cumsum(low[h]), r - below, side="right"))
        values.append(_key_value((h << 16) | lo))
    return _rounded_median(values)


def _rounded_median(values: list) -> float:
    """The median of the one or two middle float32 values, rounded to 7 significant digits."""
    m = float(np.median(np.array(values, dtype=np.float32)))
    return float(f"{m:.7g}")


def _compact(t, v, more, keep_of, release=_keep):
    """The rows where ``keep_of(t block, v block)`` (a bool mask) is True, of t, v and each
    of ``more``, written in place over the leading part (block-wise, no full copies)."""
    w = 0
    for a, b in _blocks(t.size):
        k = keep_of(t[a:b], v[a:b])
        tb, vb = t[a:b][k], v[a:b][k]
        for x in more:
            x[w:w + tb.size] = x[a:b][k]
        low = w
        t[w:w + tb.size], v[w:w + tb.size] = tb, vb
        w += tb.size
        release(low, b)
    return (t[:w], v[:w], *(x[:w] for x in more))


# ---------------------------------------------------------------------------------------
# unit and nominal frequency
# ---------------------------------------------------------------------------------------

def _classify(v: np.ndarray, nominals, release=_keep) -> tuple[str | None, float]:
    """Likely unit of raw values (an even sample of at most _CLASSIFY_SAMPLES, taken block by
    block) and their median.

    Absolute values sit far from zero with a small relative spread (median of |x - median|
    at most 10 % of |median|, robust to glitches): mHz when median/1000 is within 1 Hz of a
    nominal frequency, otherwise Hz (the nominal check then names the problem). Otherwise a
    deviation: Hz when |median| <= 1 and the 99th percentile of |x| <= 5, else mHz when that
    is <= 5000.
    """
    step = max(1, v.size // _CLASSIFY_SAMPLES)
    block = step * max(1, _BLOCK // step)
    parts = []
    for a in range(0, v.size, block):
        parts.append(v[a:a + block:step].copy())
        release(a, a + block)
    sample = np.concatenate(parts)
    sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        return None, math.nan
    m = float(np.median(sample))
    if abs(m) > IMPOSSIBLE_BAND_HZ and np.median(np.abs(sample - m)) <= 0.1 * abs(m):
        if any(abs(m / 1000.0 - n) <= NOMINAL_BAND_HZ for n in nominals):
            return "mhz", m
        return "hz", m
    spread = float(np.quantile(np.abs(sample), 0.99))
    if abs(m) <= NOMINAL_BAND_HZ and spread <= IMPOSSIBLE_BAND_HZ:
        return "hz-deviation", m
    if spread <= 1000.0 * IMPOSSIBLE_BAND_HZ:
        return "mhz-deviation", m
    return None, m


def _convert_unit(path, v: np.ndarray, unit: str, nominal_hz: float | None,
                  release=_keep) -> tuple[float, str]:
    """Check the values against ``unit``, convert them in place to absolute Hz; the nominal.
    ``release(a, b)``: called when the values a..b-1 are done with (:meth:`_Buffer.release`)."""
    nominals = DETECTABLE_NOMINALS_HZ + (() if nominal_hz is None else (float(nominal_hz),))
    detected, m = _classify(v, nominals, release)
    if detected is None:
        if math.isnan(m):
            raise ScenarioError(f"{path}: the frequency column holds no number; {ACCEPTED}")
        raise ScenarioError(
            f"{path}: frequency values with median {m:g} are no grid frequency in any accepted "
            f"unit for a nominal of {' or '.join(f'{n:g}' for n in nominals)} Hz (accepted units: "
            + ", ".join(UNITS) + "; option unit=, CLI --unit; nominal_hz=, CLI --nominal)")
    both_deviation = detected.endswith("deviation") and unit.endswith("deviation")
    if detected != unit and not (both_deviation and unit == "mhz-deviation"):
        looks = {"hz": "absolute frequency in Hz", "mhz": "absolute frequency in mHz",
                 "hz-deviation": "a deviation from nominal in Hz",
                 "mhz-deviation": "a deviation from nominal in mHz"}[detected]
        hint = f"unit={detected!r} (CLI: --unit {detected}"
        needs_nominal = detected.endswith("deviation") and nominal_hz is None
        hint += ", with --nominal)" if needs_nominal else ")"
        raise ScenarioError(f"{path}: the frequency column looks like {looks} (median {m:g}), "
                            f"not {unit!r}: to read it so, pass {hint}")
    if unit in ("mhz", "mhz-deviation"):
        _scale_inplace(v, 1e-3, release)
    if unit.endswith("deviation"):
        _offset_inplace(v, nominal_hz, release)
        return float(nominal_hz), "given"
    return _nominal(path, m / (1000.0 if unit == "mhz" else 1.0), nominal_hz, unit)


def _nominal(where, median_hz: float, nominal_hz: float | None, unit: str) -> tuple[float, str]:
    if nominal_hz is not None:
        if abs(median_hz - nominal_hz) > NOMINAL_BAND_HZ:
            raise ScenarioError(f"{where}: median frequency {median_hz:g} Hz is not within "
                                f"{NOMINAL_BAND_HZ:g} Hz of nominal_hz = {nominal_hz:g}")
        return float(nominal_hz), "given"
    for n in DETECTABLE_NOMINALS_HZ:
        if abs(median_hz - n) <= NOMINAL_BAND_HZ:
            return n, "detected"
    raise ScenarioError(f"{where}: median frequency {median_hz:g} Hz is within "
                        f"{NOMINAL_BAND_HZ:g} Hz of neither 50 nor 60 Hz: give nominal_hz "
                        "(CLI --nominal), or check the unit (a deviation needs "
                        "unit='hz-deviation' or 'mhz-deviation')")


def _scale_inplace(v, k, release=_keep):
    for a, b in _blocks(v.size):
        v[a:b] *= k
        release(a, b)


def _offset_inplace(v, k, release=_keep):
    for a, b in _blocks(v.size):
        v[a:b] += k
        release(a, b)


# ---------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------

_KIND_TEXT = {"seconds": "time in seconds", "naive": "timestamps without a zone offset",
              "utc": "timestamps with a zone offset"}


class _Spill:
    """The float64 columns of a long recording in temporary files: ``tempfile.TemporaryFile``
    in TMPDIR (no name on disk: the space is freed when the last array over it is gone, at
    exit or on a crash), the space reserved up front (``os.posix_fallocate``: a full disk is a
    ScenarioError here, not a SIGBUS later) and mapped shared. :meth:`release` drops the pages
    of a range from the process (``madvise(MADV_DONTNEED)``; the data stays in the file, read
    back if used again), so the resident memory is bounded by the blocks in use."""

    def __init__(self, columns: int, capacity: int):
        self.folder = tempfile.gettempdir()
        self.files: list = [None] * columns
        self.maps: list = [None] * columns
        self.arrays: list = [None] * columns
        self.capacity = 0
        self.mark = 0                  # release_before: the samples before it are released
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        """Room for ``capacity`` samples per column (the data so far kept)."""
        nbytes = -(-capacity * 8 // _PAGE) * _PAGE
        for k in range(len(self.files)):
            try:
                if self.files[k] is None:
                    self.files[k] = tempfile.TemporaryFile(prefix="dcffr-recording-")
                os.posix_fallocate(self.files[k].fileno(), 0, nbytes)
            except OSError as exc:
                need = len(self.files) * nbytes / 1e6
                full = " (disk full)" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ""
                raise ScenarioError(
                    f"frequency recording of {capacity} samples: cannot hold it in a temporary "
                    f"file in {self.folder}{full} ({exc.strerror}; {need:.0f} MB needed): free "
                    "space there or point TMPDIR at a folder with room") from None
            if self.maps[k] is not None:
                self.maps[k].madvise(mmap.MADV_DONTNEED)     # the old mapping's pages
            self.maps[k] = mmap.mmap(self.files[k].fileno(), nbytes)
            self.arrays[k] = np.frombuffer(self.maps[k], dtype=np.float64)
        self.capacity = capacity

    def release(self, a: int, b: int) -> None:
        """Drop the whole pages of samples a..b-1 of every column from the process."""
        lo = -(-max(a, 0) * 8 // _PAGE) * _PAGE
        hi = min(b, self.capacity) * 8 // _PAGE * _PAGE
        if hi > lo:
            for m in self.maps:
                m.madvise(mmap.MADV_DONTNEED, lo, hi - lo)

    def release_before(self, sample: int) -> None:
        """Drop the samples before ``sample`` (from the last call's, or from 0 when a new walk
        starts before it)."""
        self.release(self.mark if sample >= self.mark else 0, sample)
        self.mark = sample


class _Buffer:
    """Growable float64 (time, value) arrays, pre-sized from the files' row estimates; in
    temporary files (:class:`_Spill`) beyond SPILL_SAMPLES samples."""

    def __init__(self, capacity: int, temperature: bool = False):
        capacity = max(int(capacity), 1024)
        self.spill = None
        self.n = 0
        self.nonfinite_t = 0       #: times appended that are NaN or infinite
        self.appended = 0          # the appends released the samples before it
        if capacity > SPILL_SAMPLES:
            self.spill = _Spill(3 if temperature else 2, capacity)
            self.t, self.v, *w = self.spill.arrays
            self.w = w[0] if w else None
        else:
            self.t = np.empty(capacity, dtype=np.float64)
            self.v = np.empty(capacity, dtype=np.float64)
            self.w = np.empty(capacity, dtype=np.float64) if temperature else None

    def release(self, a: int, b: int) -> None:
        """Samples a..b-1 are done with for now: their pages are dropped (held in files)."""
        if self.spill is not None:
            self.spill.release(a, b)

    def _grow(self, capacity: int) -> None:
        if self.spill is None and capacity > SPILL_SAMPLES:
            spill = _Spill(2 if self.w is None else 3, capacity)
            for new, old in zip(spill.arrays, (self.t, self.v, self.w)):
                for a, b in _blocks(self.n):
                    new[a:b] = old[a:b]
                    spill.release(a, b)
            self.spill = spill
        elif self.spill is not None:
            self.spill.grow(capacity)
        if self.spill is not None:
            self.t, self.v, *w = self.spill.arrays
            self.w = w[0] if w else None
            return
        self.t = np.resize(self.t, capacity)       # one array at a time: bounded peak
        self.v = np.resize(self.v, capacity)
        if self.w is not None:
            self.w = np.resize(self.w, capacity)

    def append(self, t_native, v: np.ndarray, origin, kind: str, w=None) -> tuple[float, float]:
        """Append one batch: native time (float seconds, or int64 ns and a missing mask) is
        written as float64 seconds from ``origin`` straight into the buffer (one compiled
        pass). Returns (min, max) of the batch's finite times (NaN when none)."""
        from ..kernels import frequency_scan

        end = self.n + v.size
        if end > self.t.size:
            self._grow(max(end, int(self.t.size * 1.5)))
        if kind == "seconds":
            bad, lo, hi = frequency_scan.append_seconds(t_native, float(origin), self.t, self.n)
        else:
            ns, missing = t_native
            bad, lo, hi = frequency_scan.append_ns(ns, _NO_MASK if missing is None else missing,
                                                   int(origin), self.t, self.n)
        self.nonfinite_t += bad
        self.v[self.n:end] = v
        if self.w is not None:
            self.w[self.n:end] = w
        self.n = end
        if self.spill is not None:
            self.spill.release(self.appended, end)
            self.appended = end * 8 // _PAGE * _PAGE // 8
        return lo, hi


_NO_MASK = np.zeros(0, dtype=bool)


def _when(t_rel: float, origin, kind: str) -> str:
    if kind == "seconds":
        return f"{t_rel + origin:g} s"
    return _timestamp(origin, t_rel, kind).isoformat()


def _timestamp(origin_ns: int, shift_s: float, kind: str) -> pd.Timestamp:
    return pd.Timestamp(int(origin_ns) + int(round(shift_s * _NS)), unit="ns",
                        tz="UTC" if kind == "utc" else None)


def _sha256(path: Path, stop: threading.Event | None = None) -> str:
    """SHA-256 of the file (hex); "" when ``stop`` is set before the end."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            if stop is not None and stop.is_set():
                return ""
            digest.update(chunk)
    return digest.hexdigest()


def _normalise(name: str) -> str:
    name = name.strip().lstrip("\ufeff").lower()
    name = re.sub(r"[\s\-\[\]\(\)]+", "_", name)
    return name.strip("_")


def _pick_temperature(path, names: list[str], given: str | None, taken) -> str | None:
    """The temperature column (only when named: never found by name)."""
    if given is None:
        return None
    column = _pick_column(path, names, given, (), "temperature", "temperature_column")
    if column in taken:
        raise ScenarioError(f"{path}: temperature_column = {given!r} is also the time or "
                            "frequency column: name the temperature column")
    return column


def _check_temperature(what, t: np.ndarray, temp: np.ndarray, column: str,
                       start: pd.Timestamp | None, release=_keep) -> np.ndarray:
    """Rule 7: every kept sample has a finite temperature within TEMPERATURE_RANGE_C [°C]
    (block by block)."""
    lo, hi = TEMPERATURE_RANGE_C
    n_bad, k = 0, -1
    for a, b in _blocks(temp.size):
        bad = ~((temp[a:b] >= lo) & (temp[a:b] <= hi))           # NaN is bad too
        count = int(np.count_nonzero(bad))
        if count and k < 0:
            k = a + int(np.argmax(bad))
        n_bad += count
        release(a, b)
    if n_bad:
        when = f"time_s = {float(t[k])!r}"
        if start is not None:
            when += f" ({(start + pd.Timedelta(seconds=float(t[k]))).isoformat()})"
        finite = temp[np.isfinite(temp)]
        hint = (" (kelvin? subtract 273.15)" if finite.size and np.median(finite) > 200.0
                else "")
        raise ScenarioError(f"{what}: temperature column {column!r}: {n_bad} of {temp.size} "
                            f"samples are missing (NaN) or outside [{lo:g}, {hi:g}] °C, the "
                            f"first at {when}: {float(temp[k])!r}{hint}; the cell temperature "
                            "must be given for every sample")
    temp.flags.writeable = False
    return temp


def _pick_column(path, names: list[str], given: str | None, candidates, what: str,
                 option: str, exclude=()) -> str:
    flag = f"{option}=NAME (CLI --{option.replace('_', '-')} NAME)"
    if given is not None:
        if given in names:
            return given
        raise ScenarioError(f"{path}: no column {given!r} ({option}); the columns are {names}")
    hits = [n for n in names if _normalise(n) in candidates and n not in exclude]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise ScenarioError(f"{path}: several {what} columns {hits}: choose one with {flag}")
    taken = [n for n in names if _normalise(n) in candidates and n in exclude]
    note = f" ({taken[0]!r} is the temperature column)" if taken else ""
    raise ScenarioError(f"{path}: no {what} column among {names}{note}; recognised names: "
                        f"{', '.join(candidates)}, or give {flag}; {ACCEPTED}")


class _Reader:
    """One input file: probed at construction (columns, kind of time, first time), then read
    block by block with :meth:`batches` yielding (native time, float64 values)."""

    path: Path
    temperature_column: str | None
    kind: str                 # "seconds" | "naive" | "utc"
    first: float | int        # first time: seconds, or int ns since the epoch (naive: as written)
    rows_estimate: int

    def columns(self) -> list[str]:
        """The columns read: time, frequency and the temperature column if any."""
        return [self.time_column, self.frequency_column] + (
            [] if self.temperature_column is None else [self.temperature_column])

    def _time_kind(self, typ: pa.DataType, sample: pa.Array | None) -> str:
        if pa.types.is_integer(typ) or pa.types.is_floating(typ):
            return "seconds"
        if pa.types.is_timestamp(typ):
            return "utc" if typ.tz is not None else "naive"
        if pa.types.is_string(typ) or pa.types.is_large_string(typ):
            values = sample.drop_null() if sample is not None else None
            if values is not None and len(values):
                has = pc.match_substring_regex(values, _OFFSET_RE)
                self.string_time = True
                kind = "utc" if pc.any(has).as_py() else "naive"
                try:
                    self._time_native(values[:10], kind)
                except ScenarioError:
                    pass
                else:
                    return kind
                first = values[0].as_py()
                raise ScenarioError(f"{self.path}: time column {self.time_column!r} is neither "
                                    f"seconds nor ISO-8601 (first value {first!r}); {ACCEPTED}")
        raise ScenarioError(f"{self.path}: time column {self.time_column!r} has type {typ}: "
                            f"neither seconds nor ISO-8601 timestamps; {ACCEPTED}")

    def _time_native(self, col, kind: str | None = None):
        kind = kind or self.kind
        if isinstance(col, pa.ChunkedArray):
            col = col.combine_chunks()
        if kind == "seconds":
            return col.cast(pa.float64()).to_numpy(zero_copy_only=False)
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            col = self._parse_strings(col, kind)
        missing = col.is_null().to_numpy(zero_copy_only=False) if col.null_count else None
        ns = col.cast(pa.timestamp("ns", col.type.tz)).cast(pa.int64())
        if missing is not None:
            ns = ns.fill_null(0)
        return ns.to_numpy(), missing

    def _parse_strings(self, col: pa.Array, kind: str) -> pa.Array:
        """ISO-8601 strings that Arrow's own parser did not take (pandas' ISO8601 parser)."""
        try:
            return col.cast(pa.timestamp("ns", "UTC" if kind == "utc" else None))
        except pa.ArrowInvalid:
            pass
        values = col.drop_null()
        has = pc.match_substring_regex(values, _OFFSET_RE)
        if len(values) and pc.any(has).as_py() != pc.all(has).as_py():
            raise ScenarioError(f"{self.path}: time column {self.time_column!r} mixes timestamps "
                                "with and without a zone offset; one recording needs one kind")
        if len(values) and (kind == "utc") != pc.all(has).as_py():
            raise ScenarioError(f"{self.path}: time column {self.time_column!r} has timestamps "
                                f"{'without' if kind == 'utc' else 'with'} a zone offset after "
                                f"ones {'with' if kind == 'utc' else 'without'}: one kind only")
        try:
            parsed = pd.to_datetime(pd.Series(col.to_pandas()), format="ISO8601", utc=kind == "utc")
        except (ValueError, TypeError) as exc:
            raise ScenarioError(f"{self.path}: time column {self.time_column!r}: not ISO-8601 "
                                f"({exc}); {ACCEPTED}") from None
        return pa.Array.from_pandas(parsed.dt.as_unit("ns"))


class _CsvReader(_Reader):
    """CSV read in byte chunks cut at line ends, each parsed by ``pyarrow.csv.read_csv``
    (multi-threaded; ~4x faster than its streaming reader here). One record per line: a quoted
    field with a line break inside is not supported."""

    def __init__(self, path: Path, time_column, frequency_column, temperature_column=None):
        self.path, self.string_time = path, False
        self.compression = "gzip" if _magic(path, 2) == b"\x1f\x8b" else None
        head = self._head()
        text = _decode_head(path, head)
        lines = text.splitlines()
        if not lines or not lines[0].strip():
            raise ScenarioError(f"{path}: empty (no header line); {ACCEPTED}")
        header = lines[0].lstrip("\ufeff")
        self.delimiter = max((",", ";", "\t"), key=header.count)     # ',' when there is none
        self.names = next(csv.reader([header], delimiter=self.delimiter))
        taken = (temperature_column,)      # a named temperature column is not found by name
        self.time_column = _pick_column(path, self.names, time_column, TIME_NAMES, "time",
                                        "time_column", taken)
        self.frequency_column = _pick_column(path, self.names, frequency_column, FREQUENCY_NAMES,
                                             "frequency", "frequency_column", taken)
        self.temperature_column = _pick_temperature(path, self.names, temperature_column,
                                                    (self.time_column, self.frequency_column))
        if len(set(self.names)) != len(self.names):
            raise ScenarioError(f"{path}: repeated column names in the header {self.names}")
        start = head.find(b"\n") + 1
        self._data_offset = start            # bytes of the header line (with any BOM)
        end = head.rfind(b"\n") + 1 if len(head) == _HEAD_BYTES else len(head)
        if start == 0 or not head[start:end].strip():
            raise ScenarioError(f"{path}: empty (a header, no data rows); {ACCEPTED}")
        first = self._parse(head[start:end], time_type=None)
        tcol = first.column(self.time_column)
        self.kind = self._time_kind(tcol.type, tcol.combine_chunks())
        self.first = _first_finite(self._time_native(tcol), self.kind, path, self.time_column)
        size = path.stat().st_size * (4 if self.compression else 1)
        bytes_per_row = max((end - start) / max(first.num_rows, 1), 1.0)
        self.rows_estimate = int(size / bytes_per_row * 1.05) + 1024

    def _head(self) -> bytes:
        try:
            with pa.input_stream(str(self.path), compression=self.compression) as fh:
                return fh.read(_HEAD_BYTES)
        except (OSError, pa.ArrowException) as exc:
            raise ScenarioError(f"{self.path}: cannot be read ({exc}); {ACCEPTED}") from None

    def _parse(self, data: bytes, time_type) -> pa.Table:
        types = {self.frequency_column: pa.float64()}
        if self.temperature_column is not None:
            types[self.temperature_column] = pa.float64()
        if time_type is not None:
            types[self.time_column] = time_type
        try:
            return pacsv.read_csv(
                pa.BufferReader(data),
                read_options=pacsv.ReadOptions(column_names=self.names, use_threads=True),
                parse_options=pacsv.ParseOptions(delimiter=self.delimiter),
                convert_options=pacsv.ConvertOptions(
                    include_columns=self.columns(), column_types=types,
                    strings_can_be_null=True))
        except pa.ArrowInvalid as exc:
            raise self._error(exc) from None
        except pa.ArrowException as exc:
            raise ScenarioError(f"{self.path}: cannot be read as CSV ({exc}); {ACCEPTED}") from None

    def _error(self, exc) -> ScenarioError:
        msg = str(exc).strip()
        column = re.search(r"column #(\d+)", msg)
        index = int(column.group(1)) if column else len(self.names)
        column = self.names[index] if index < len(self.names) else None
        if column == self.time_column:
            return ScenarioError(f"{self.path}: time column {self.time_column!r}: {msg}; "
                                 f"{ACCEPTED} (one kind of time in the whole file)")
        if column == self.frequency_column:
            return ScenarioError(f"{self.path}: frequency column {self.frequency_column!r} is not "
                                 f"numeric ({msg}); accepted: decimal numbers with a '.' point, "
                                 "empty or NaN for a missing value")
        if column is not None and column == self.temperature_column:
            return ScenarioError(f"{self.path}: temperature column {column!r} is not numeric "
                                 f"({msg}); accepted: °C as decimal numbers with a '.' point")
        return ScenarioError(f"{self.path}: cannot be read as CSV ({msg}); {ACCEPTED}")

    def _chunks(self) -> Iterator:
        """The data lines (header dropped) in chunks of about _CSV_CHUNK_BYTES, cut at a line
        end: zero-copy slices of one read each for a plain file, joined pieces for gzip."""
        if self.compression is None:
            with pa.OSFile(str(self.path)) as fh:
                size, offset = fh.size(), self._data_offset
                while offset < size:
                    fh.seek(offset)
                    data = fh.read_buffer(min(_CSV_CHUNK_BYTES, size - offset))
                    cut = len(data) if offset + len(data) == size else _last_line_end(data)
                    if cut == 0:                   # one line longer than a chunk
                        fh.seek(offset)
                        data = fh.read_buffer(size - offset)
                        cut = len(data)
                    yield data.slice(0, cut)
                    offset += cut
            return
        with pa.input_stream(str(self.path), compression=self.compression) as fh:
            rest, header = b"", True
            while True:
                data = fh.read(_CSV_CHUNK_BYTES)
                if not data:
                    if rest.strip():
                        yield rest
                    return
                data = rest + data
                if header:
                    cut = data.find(b"\n")
                    if cut < 0:
                        rest = data
                        continue
                    data, header = data[cut + 1:], False
                cut = data.rfind(b"\n") + 1
                rest = data[cut:]
                if cut:
                    yield data[:cut]

    def batches(self) -> Iterator[tuple]:
        time_type = pa.string() if self.string_time else {
            "seconds": pa.float64(), "naive": pa.timestamp("ns"),
            "utc": pa.timestamp("ns", "UTC")}[self.kind]
        try:
            for chunk in self._chunks():
                table = self._parse(chunk, time_type)
                yield (self._time_native(table.column(self.time_column)),
                       table.column(self.frequency_column).to_numpy(),
                       *(table.column(c).to_numpy() for c in self.columns()[2:]))
        except (OSError, pa.ArrowException) as exc:
            if isinstance(exc, pa.ArrowInvalid):
                raise self._error(exc) from None
            raise ScenarioError(f"{self.path}: cannot be read ({exc}); {ACCEPTED}") from None


class _ParquetReader(_Reader):
    def __init__(self, path: Path, time_column, frequency_column, temperature_column=None):
        self.path, self.string_time = path, False
        try:
            # no pre-buffering: Arrow would otherwise cache every column chunk it has read
            self.file = pq.ParquetFile(str(path), pre_buffer=False, buffer_size=1 << 20)
        except (OSError, pa.ArrowException) as exc:
            raise ScenarioError(f"{path}: not a readable Parquet file ({exc}); "
                                f"{ACCEPTED}") from None
        schema = self.file.schema_arrow
        names = list(schema.names)
        taken = (temperature_column,)      # a named temperature column is not found by name
        self.time_column = _pick_column(path, names, time_column, TIME_NAMES, "time",
                                        "time_column", taken)
        self.frequency_column = _pick_column(path, names, frequency_column, FREQUENCY_NAMES,
                                             "frequency", "frequency_column", taken)
        ftype = schema.field(self.frequency_column).type
        if not (pa.types.is_integer(ftype) or pa.types.is_floating(ftype)
                or pa.types.is_decimal(ftype)):
            raise ScenarioError(f"{path}: frequency column {self.frequency_column!r} is not "
                                f"numeric "
                                f"(type {ftype}); {ACCEPTED}")
        self.temperature_column = _pick_temperature(path, names, temperature_column,
                                                    (self.time_column, self.frequency_column))
        if self.temperature_column is not None:
            ttype = schema.field(self.temperature_column).type
            if not (pa.types.is_integer(ttype) or pa.types.is_floating(ttype)
                    or pa.types.is_decimal(ttype)):
                raise ScenarioError(f"{path}: temperature column {self.temperature_column!r} is "
                                    f"not numeric (type {ttype}); accepted: numbers in °C")
        self.rows_estimate = self.file.metadata.num_rows
        if self.rows_estimate == 0:
            raise ScenarioError(f"{path}: empty (no data rows); {ACCEPTED}")
        head = next(self.file.iter_batches(batch_size=1024, columns=[self.time_column]))
        tcol = head.column(0)
        self.kind = self._time_kind(schema.field(self.time_column).type, tcol)
        self.first = _first_finite(self._time_native(tcol), self.kind, path, self.time_column)

    def batches(self) -> Iterator[tuple]:
        for batch in self.file.iter_batches(batch_size=1 << 20, columns=self.columns()):
            yield (self._time_native(batch.column(0)),
                   *(batch.column(k).cast(pa.float64()).to_numpy(zero_copy_only=False)
                     for k in range(1, batch.num_columns)))


def _open(path: Path, time_column, frequency_column, temperature_column=None) -> _Reader:
    if not path.is_file():
        what = "not a file" if path.exists() else "no such file"
        raise ScenarioError(f"{path}: {what}; {ACCEPTED}")
    magic = _magic(path, 4)
    if magic == b"PAR1":
        return _ParquetReader(path, time_column, frequency_column, temperature_column)
    if magic == b"PK\x03\x04":
        raise ScenarioError(f"{path}: a ZIP archive (e.g. Fingrid's monthly files): unpack it "
                            f"and give the CSV files inside; {ACCEPTED}")
    return _CsvReader(path, time_column, frequency_column, temperature_column)


def _magic(path: Path, n: int) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(n)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror}); {ACCEPTED}") from None


def _last_line_end(data: pa.Buffer) -> int:
    """Length of data up to and including its last line feed (0 when there is none)."""
    for back in (1 << 12, 1 << 16, len(data)):
        tail = data.slice(max(len(data) - back, 0)).to_pybytes()
        i = tail.rfind(b"\n")
        if i >= 0:
            return len(data) - len(tail) + i + 1
        if back >= len(data):
            return 0
    return 0


def _decode_head(path: Path, head: bytes) -> str:
    if head.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise ScenarioError(f"{path}: UTF-16 text, not UTF-8; {ACCEPTED} (re-save as UTF-8)")
    try:
        return codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte 0x{head[exc.start]:02x} at offset "
                            f"{exc.start}); {ACCEPTED} (re-save as UTF-8)") from None


def _first_finite(native, kind: str, path, column) -> float | int:
    if kind == "seconds":
        finite = native[np.isfinite(native)]
        if finite.size:
            return float(finite[0])
    else:
        ns, missing = native
        ok = ns if missing is None else ns[~missing]
        if ok.size:
            return int(ok[0])
    raise ScenarioError(f"{path}: time column {column!r} has no value in its first block; "
                        f"{ACCEPTED}")
