"""Readers for external case formats (PSS/E RAW v33 and DYR)."""

from .psse import CaseFormatError, DyrData, RawCase, read_dyr, read_raw

__all__ = ["CaseFormatError", "DyrData", "RawCase", "read_dyr", "read_raw"]
