"""Every shipped scenario's metrics against the reviewed table tests/data/regression/.

The table is written by ``scripts/make_regression_table.py`` (aggregate and network scenarios,
one batched call per grid model). Tolerance: relative 1e-9 or absolute 1e-9 (in the metric's
unit), far above the table's 12 significant digits and the rounding noise of a different
vectorisation, far below any change of the physics; a null must stay null.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "make_regression_table.py"
RTOL = ATOL = 1e-9
RERUN = ("If the change is intended, rerun `PYTHONPATH=src python scripts/make_regression_table.py`"
         " and review the diff of tests/data/regression/shipped_metrics.csv.")


def _script():
    spec = importlib.util.spec_from_file_location("make_regression_table", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_shipped_metrics_match_regression_table():
    script = _script()
    stored = pd.read_csv(script.TABLE, keep_default_na=False, dtype=str).set_index("scenario")
    now = script.shipped_metrics().set_index("scenario")
    assert list(now.index) == list(stored.index), (
        f"shipped scenarios changed: table has {sorted(set(stored.index) - set(now.index))} "
        f"extra, misses {sorted(set(now.index) - set(stored.index))}. {RERUN}")
    assert list(now.columns) == list(stored.columns), (
        f"metric columns changed: table {list(stored.columns)}, now {list(now.columns)}. {RERUN}")
    problems = []
    for scenario in now.index:
        for metric in now.columns:
            expected, value = stored.at[scenario, metric], now.at[scenario, metric]
            if metric == "status":
                if value != expected:
                    problems.append(f"{scenario}: status {value!r}, table {expected!r}")
                continue
            value_null = value is None or (isinstance(value, float) and math.isnan(value))
            if expected == "" or value_null:
                if not (expected == "" and value_null):
                    problems.append(f"{scenario}: {metric} = {value}, table "
                                    f"{expected or 'null'} (a null must match a null)")
                continue
            if value != pytest.approx(float(expected), rel=RTOL, abs=ATOL):
                problems.append(f"{scenario}: {metric} = {float(value):.12g}, table {expected}")
    assert not problems, "\n".join(problems[:20] + [RERUN])
