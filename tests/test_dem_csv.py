"""The DEM CSV loader reads what spreadsheets write and refuses rows it would misread.

* a UTF-8 byte-order mark (Excel's and LibreOffice's "CSV UTF-8" export) is
  not part of the first column's name: the file loads as without it (before,
  "\\ufeffdim" was an unknown column);
* a row with more values than the header has columns is refused, naming the
  file's line (before, csv.DictReader kept the extra values under the key None
  and the loader dropped them silently);
* a row with fewer values is read with the missing ones empty, which the
  loader's own checks report (a missing stress here).
"""

from __future__ import annotations

import pytest

from granular_fem.calibration import load_dem_csv

HEADER = "dim,r_g,T11,T12,T22,A11,A12,A22"
ROW = "2,0.5,-2.28,-0.98,-2.0,0.8,-0.15,0.2"


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    plain, marked = tmp_path / "plain.csv", tmp_path / "marked.csv"
    plain.write_text(f"{HEADER}\n{ROW}\n", encoding="utf-8")
    marked.write_bytes(b"\xef\xbb\xbf" + f"{HEADER}\r\n{ROW}\r\n".encode())  # a spreadsheet's export
    (a,), (b,) = load_dem_csv(plain), load_dem_csv(marked)
    assert (b.dim, b.r_g, b.T11, b.T12, b.T22) == (2, 0.5, -1.14, -0.49, -1.0)
    assert (a.dim, a.r_g, a.T11, a.T12, a.T22) == (b.dim, b.r_g, b.T11, b.T12, b.T22)
    assert (a.A == b.A).all()


def test_a_row_with_more_values_than_columns_is_refused_with_its_line(tmp_path):
    p = tmp_path / "extra.csv"
    # line 1 a comment, 2 the header, 3 a good row, 4 blank, 5 the row with two values too many
    p.write_text(f"# source: made up\n{HEADER}\n{ROW}\n\n{ROW},0.1,7\n")
    with pytest.raises(
        ValueError, match=r"extra.csv\), data row 2 \(line 5\): 2 more values than the 8 columns"
    ):
        load_dem_csv(p)


def test_a_row_with_fewer_values_is_reported_missing(tmp_path):
    p = tmp_path / "short.csv"
    p.write_text(f"{HEADER}\n2,0.5,-2.28,-0.98\n")
    with pytest.raises(ValueError, match=r"data row 1 \(line 2\): missing \['T22'\]"):
        load_dem_csv(p)
