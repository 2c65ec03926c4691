"""The prescribed-frequency grid: data centers driven open loop by a given frequency
(``[grid] model = "prescribed"``, and the engine of ``dcffr replay``). ``docs/replay.md``."""
