"""TunerStudio text logs (.msl) and CSV exports, written from the reference decoding of a log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from afrid.errors import LogFormatError
from afrid.logs import read_log, read_mlg, read_text_log

DATA = Path(__file__).parent / "data" / "mlg"
REF = json.loads((DATA / "markers.json").read_text())
FIELDS = REF["fields"]


def _rows(sep: str, decimal: str = ".", markers: bool = True) -> list[str]:
    """Records as TunerStudio prints them: physical values with the field's digits."""
    rows = []
    n_mark = 0
    for r in REF["records"]:
        if r["type"] == "marker":
            if markers:
                rows.append(f"MARK {n_mark:03d} - Manual - Mon Dec 28 13:30:44 CET 2020")
            n_mark += 1
            continue
        cells = [f"{(r[f['name']] + f['transform']) * f['scale']:.{f['digits']}f}"
                 for f in FIELDS]
        rows.append(sep.join(c.replace(".", decimal) for c in cells))
    return rows


def _msl() -> str:
    head = [f'"{line}"' for line in REF["info"].split("\n")]
    names = "\t".join(f["name"] for f in FIELDS)
    units = "\t".join(f["units"] for f in FIELDS)
    return "\n".join(head + [names, units] + _rows("\t")) + "\n"


def _csv(sep: str = ";", decimal: str = ".") -> str:
    names = sep.join(f'"{f["name"]}"' for f in FIELDS)
    units = sep.join(f'"{f["units"]}"' for f in FIELDS)
    return "\n".join([names, units] + _rows(sep, decimal, markers=False)) + "\n"


def test_msl_gives_the_values_of_the_binary_log(tmp_path):
    path = tmp_path / "markers.msl"
    path.write_text(_msl())
    text = read_log(path)
    binary = read_mlg(DATA / "markers.mlg")
    assert text.format == "MSL" and text.version is None
    assert text.header["signature"] == binary.header["signature"]
    assert text.header["capture_date"] == "Mon Dec 28 13:30:43 CET 2020"
    assert text.names == binary.names
    assert [c.units for c in text.channels] == [c.units for c in binary.channels]
    assert text.n_records == binary.n_records == 43
    for f in FIELDS:
        # printed with `digits` decimals: equal to half a unit in the last place
        np.testing.assert_allclose(text.physical(f["name"]), binary.physical(f["name"]),
                                   atol=0.5 * 10.0 ** -f["digits"] + 1e-9, err_msg=f["name"])
    assert [m.message[:8] for m in text.markers] == [f"MARK {k:03d}" for k in range(9)]
    assert text.time_channel == "Time"


@pytest.mark.parametrize(("sep", "decimal"), [(";", "."), (",", "."), (";", ",")])
def test_csv_exports(sep, decimal):
    log = read_text_log(text=_csv(sep, decimal), name="export.csv")
    assert log.format == "CSV"
    assert log.n_records == 43
    rpm = np.array([r["RPM"] for r in REF["records"] if r["type"] == "field"], dtype=float)
    np.testing.assert_array_equal(log.physical("RPM"), rpm)
    first = next(r for r in REF["records"] if r["type"] == "field")
    assert log.physical("Lambda")[0] == pytest.approx(round(first["Lambda"], 3), abs=1e-12)
    assert log.channel("AFR").units == "O2"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"no row of channel names"),
        ('"speeduino"\n"Capture Date: x"\n', r"no row of channel names"),
        ("Time;RPM;Lambda\n0.0;800;1.0\n0.1;810;1.01\n", r"line 2: a units row must follow"),
        ("Time;RPM;Lambda\n", r"line 2: a units row must follow the names row, got the end"),
        ("Time;RPM;Lambda\ns;rpm;\n0.0;800;1.0\n0.1;810\n", r"line 4: must have 3 cells"),
        ("Time;RPM;Lambda\ns;rpm;\n0.0;800;1.0\n0.1;fast;1.0\n",
         r"line 4, column 'RPM': every value must be a number"),
        ("Time;RPM;RPM\ns;rpm;rpm\n", r"line 1: channel names must be unique"),
        ("Zeit;RPM;Lambda\ns;rpm;\n0.0;800;1.0\n", r"no 'Time' column"),
    ],
    ids=["empty", "header-only", "no-units-row", "no-units-eof", "cells", "not-a-number",
         "duplicate", "no-time"],
)
def test_bad_text_logs_name_the_line(text, match):
    with pytest.raises(LogFormatError, match=match):
        read_text_log(text=text, name="bad.csv")


def test_binary_file_that_is_not_mlg_is_refused(tmp_path):
    path = tmp_path / "log.dat"
    path.write_bytes(b"PAR1\x00\x01\x02" * 10)
    with pytest.raises(LogFormatError, match=r"log.dat: byte 0: is binary but neither"):
        read_log(path)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(LogFormatError, match=r"no such file"):
        read_log(tmp_path / "nope.mlg")
