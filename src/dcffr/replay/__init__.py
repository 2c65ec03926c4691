"""Replay of measured grid frequency against a data center's controller (``dcffr replay``)."""
