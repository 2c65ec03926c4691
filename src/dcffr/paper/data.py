"""The paper's data: its cases, Table 3, the values its text claims, and the errata.

Tao & Gadh, "Fast Frequency Response Potential of Data Centers". The errata are package data
(``errata.csv``, columns ``eq, paper, problem, implemented``); the errata table of the model
documentation is rendered from that file by ``scripts/render_docs.py``.
"""

from __future__ import annotations

import csv
import io
from importlib import resources
from pathlib import Path

PAPER_DIR = Path(str(resources.files("dcffr").joinpath("cases", "paper")))
NETWORK_DIR = Path(str(resources.files("dcffr").joinpath("cases", "paper_network")))

CASES = (1, 2, 3)            # 1 baseline (no FFR), 2 UPS only, 3 coordinated IT + UPS
F0_HZ = 60.0                 # nominal frequency [Hz]
EVENT_MW = 200.0             # Scenario A: generation trip [MW]

#: Table 3 of the paper (Scenario A, H = 2 s): key, label, unit, decimals, paper value per case
TABLE3_ROWS: tuple[tuple[str, str, str, int, dict[int, float | None]], ...] = (
    ("nadir_hz", "Frequency nadir", "Hz", 3, {1: 59.66, 2: 59.78, 3: 59.85}),
    ("nadir_improvement_hz", "Nadir improvement", "Hz", 3, {1: None, 2: 0.12, 3: 0.19}),
    ("recovery_time_s", "Recovery time", "s", 2, {1: 10.5, 2: 8.4, 3: 6.9}),
    ("energy_delivered_mwh", "Energy delivered", "MWh", 3, {1: None, 2: 0.41, 3: 0.55}),
    ("ups_power_mean_mw", "Average UPS power", "MW", 2, {1: None, 2: 6.8, 3: 7.5}),
    ("task_delay_pct", "Task delay ratio", "%", 2, {1: 0.0, 2: 0.0, 3: 1.8}),
)
#: Table 3's paper values by key: ``TABLE3_PAPER["nadir_hz"][1] == 59.66``
TABLE3_PAPER = {key: paper for key, _, _, _, paper in TABLE3_ROWS}
#: the blocks of table3.csv: scenario, H [s], AGC variant
TABLE3_BLOCKS = tuple((s, h, agc) for s in ("a", "b") for h in (2, 4) for agc in (False, True))

#: verdict tolerances (stated in the report): frequencies [Hz], other values (relative), times [s]
TOL_HZ = 0.01
TOL_REL = 0.10
TOL_S = 0.05

#: Fig. 10 axes: inertia H [s] and K_dc [MW/Hz] (10–30 in steps of 2), split IT : UPS = 0.4 : 0.6
FIG10_H = (2.0, 3.0, 4.0, 5.0)
FIG10_K = tuple(float(k) for k in range(10, 31, 2))
IT_SHARE = 0.4


# -- values the paper's text states, checked by the claims (section of the paper) ------------
NADIR_TIME_MAX_S = 1.2               # §5.1: the Case 1 nadir is reached within 1.2 s
RECOVERY_GAIN_S = 1.6                # §5.1: Case 3 recovers ≈ 1.6 s faster than the baseline
UPS_EARLY_POWER_MW = 8.0             # §5.2: the UPS discharges up to +8 MW ...
UPS_EARLY_WINDOW_S = 0.2             #       ... within 0.2 s of the event
IT_REDUCTION_MW = 4.0                # §5.2: the IT controller reduces server power by 4 MW
RESPONSE_LATENCY_S = 0.15            # §5.2, §6: total response latency
UPS_EARLY_ENERGY_MWH = 1.65          # §5.3: the battery discharges ≈ 1.65 MWh ...
UPS_EARLY_ENERGY_WINDOW_S = 10.0     #       ... in the first 10 s
SOC_DROP_PCT = 33.3                  # §5.3: ... i.e. 33.3 % of its 5 MWh
KNEE_K_DC_MW_PER_HZ = 25.0           # §5.4: diminishing returns beyond this K_dc
DEVIATION_REDUCTION_PCT = 57.0       # §5.5: coordinated FFR reduces the nadir deviation by 57 %
RECOVERY_REDUCTION_PCT = 34.0        # §5.5, §6: recovery time shortened by 34 %
TASK_DELAY_MAX_PCT = 2.0             # §5.5, §5.6, §6: task delay ratio below 2 %


def paper_name(scenario: str, case: int, h: int, agc: bool) -> str:
    """Name (and file stem) of a shipped paper scenario, e.g. ``scenario_a_case3_h2_agc``."""
    return f"scenario_{scenario}_case{case}_h{h}{'_agc' if agc else ''}"


# -- errata --------------------------------------------------------------------------------

ERRATA_FILE = "errata.csv"
ERRATA_COLUMNS = ("eq", "paper", "problem", "implemented")
#: where the errata come from, as written into errata.json and the report
ERRATA_SOURCE = "dcffr/paper/errata.csv (package data)"


def load_errata() -> list[dict[str, str]]:
    """The errata rows (keys ``eq, paper, problem, implemented``; Markdown inline markup)."""
    text = resources.files(__package__).joinpath(ERRATA_FILE).read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != ERRATA_COLUMNS:
        raise ValueError(f"{ERRATA_FILE}: expected the columns {', '.join(ERRATA_COLUMNS)}")
    return rows


def errata_markdown() -> str:
    """The errata as the Markdown table of the model documentation (``|`` escaped as ``\\|``)."""
    lines = ["| eq. | paper | problem | implemented |", "|---|---|---|---|"]
    for row in load_errata():
        lines.append("| " + " | ".join(row[c].replace("|", "\\|") for c in ERRATA_COLUMNS) + " |")
    return "\n".join(lines) + "\n"
