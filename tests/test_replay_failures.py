"""Every delivery failure in delivery_failures.csv (summary.json lists the first 100), and a
gap far longer than a chunk at fast sampling scored without overrunning the tally's arrays."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from dcffr.cli import main
from dcffr.replay.delivery import MAX_FAILURES_LISTED
from tests.conftest import product_site_toml


def _gap_trace(path, dt_s=0.02, part_s=300.0, gap_s=600.0):
    """Two stretches of a slowly swinging, noisy frequency (the site's DC-HF share, scored
    every 0.05 s, fails often in the noise) around a gap of ``gap_s`` (30 monitoring instants
    per sample of the whole file)."""
    stretch = np.arange(0.0, part_s, dt_s)
    t = np.concatenate([stretch, part_s + gap_s + stretch])
    rng = np.random.default_rng(1)
    f = 50.0 + 0.15 * np.sin(t / 20.0) + 0.01 * rng.standard_normal(t.size)
    np.savetxt(path, np.c_[t, f], delimiter=",", header="time_s,frequency_hz", comments="",
               fmt="%.3f")


def test_every_failure_is_in_the_csv(tmp_path):
    _gap_trace(tmp_path / "f.csv")
    (tmp_path / "site.toml").write_text(product_site_toml())
    out = tmp_path / "out"
    assert main(["replay", str(tmp_path / "f.csv"), "--site", str(tmp_path / "site.toml"),
                 "--out", str(out)]) == 0
    doc = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "delivery_failures.csv").open()))
    assert doc["delivery_failures"] > MAX_FAILURES_LISTED
    assert len(rows) == doc["delivery_failures"]
    assert len(doc["delivery_failure_list"]) == MAX_FAILURES_LISTED
    for row, listed in zip(rows, doc["delivery_failure_list"]):
        assert row["variant"] == "s"
        for key in ("start_s", "duration_s", "worst_ratio"):
            assert float(row[key]) == pytest.approx(listed[key], rel=1e-8), key
    starts = np.array([float(r["start_s"]) for r in rows])
    assert np.all(np.diff(starts) > 0)
    assert not ((starts > 300.0) & (starts < 900.0)).any()       # none in the gap
    assert np.all([float(r["worst_ratio"]) < 1.0 - doc["delivery_tolerance"] for r in rows])
    assert "delivery_failures.csv" in (out / "report.html").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv", "out", "site.toml"]


def test_no_failure_csv_without_contracted_services(tmp_path):
    _gap_trace(tmp_path / "f.csv", part_s=60.0)
    (tmp_path / "site.toml").write_text('[datacenter]\npower_mw = 20.0\n')
    out = tmp_path / "out"
    assert main(["replay", str(tmp_path / "f.csv"), "--site", str(tmp_path / "site.toml"),
                 "--out", str(out)]) == 0
    assert not (out / "delivery_failures.csv").exists()
