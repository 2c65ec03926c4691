"""Readers for external formats: PSS/E RAW v33 and DYR cases, measured frequency recordings."""

from .frequency import (FrequencyGap, FrequencyRecording, SourceFile, frequency_profile,
                        read_frequency)
from .psse import CaseFormatError, DyrData, RawCase, read_dyr, read_raw

__all__ = ["CaseFormatError", "DyrData", "FrequencyGap", "FrequencyRecording", "RawCase",
           "SourceFile", "frequency_profile", "read_dyr", "read_frequency", "read_raw"]
