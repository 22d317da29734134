"""The cost model's measured constants are generated: ``bench/calibrate.py`` (``python bench/run.py
calibrate``) computes them from the rows under ``bench/data`` and writes ``experiment/calibration.json``,
which ``experiment/cost.py`` loads.  New rows without a recalibration, or a hand edit of the file, fail here."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import calibrate  # noqa: E402

from autorobotist.experiment import cost  # noqa: E402


def test_calibrate_from_the_shipped_rows_reproduces_the_shipped_file_exactly():
    text = calibrate.render(calibrate.compute(calibrate.read_rows(calibrate.PPO_SPEED),
                                              calibrate.read_rows(calibrate.SOURCES)))
    assert calibrate.CALIBRATION.read_text() == text, "run: python bench/run.py calibrate"


def test_cost_models_constants_are_the_calibration_files_values():
    constants = json.loads(calibrate.CALIBRATION.read_text())["constants"]
    for name, entry in constants.items():
        value = getattr(cost, name)
        if isinstance(value, dict):
            assert {str(k): list(v) if isinstance(v, tuple) else v for k, v in value.items()} == entry["value"], name
        else:
            assert list(value) == entry["value"], name
        assert entry["rows"] and entry["rule"] and entry["unit"], name  # each constant says where it came from


def test_every_transcribed_row_names_its_source_and_has_the_shared_fields():
    for row in calibrate.read_rows(calibrate.SOURCES):
        assert {"what", "params", "commit", "cpu", "load", "time", "figures", "source"} <= set(row), row
        assert row["transcribed"] is True and row["source"], row


def test_rounding_is_decimal_half_up_and_microseconds_become_seconds_by_exponent():
    assert str(calibrate.rounded(2476.5, 0)) == "2477"
    assert calibrate.micro(78.87154, 1) == 0.0789e-3
    assert calibrate.micro(-18.6064, 1) == -0.0186e-3
