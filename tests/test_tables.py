"""Paper-shaped tables: bold best per row and in the mean row, failed/lost/missing cells, means."""
import numpy as np
import pytest

from hybrid_tio.eval import tables as tb


def _rows(md: str) -> dict[str, list[str]]:
    out = {}
    for line in md.splitlines():
        if line.startswith("| ") and not line.startswith("|  |"):
            parts = [p.strip() for p in line.strip("|").split("|")]
            out[parts[0]] = parts[1:]
    return out


def _paper_table_iv():
    """DeepTIO's Table IV values, with ROVIO in the VIO column."""
    C = tb.Cell
    data = {
        "Corridor 1": [C(6.2496, "lost"), C(1.8825), C(2.1975), C(1.9333)],
        "Corridor 2": [C(0.3343), C(1.1036), C(0.7122), C(0.5267)],
        "Large Office": [C(status="failed"), C(4.4359), C(3.3088), C(3.2648)],
        "Library 1": [C(status="failed"), C(5.2647), C(2.5698), C(2.0532)],
        "Library 2": [C(status="failed"), C(1.6812), C(1.5741), C(0.5735)],
    }
    cols = ["VIO", "VINet", "Vanilla DeepTIO", "DeepTIO"]
    cells = {(r, c): v for r, vals in data.items() for c, v in zip(cols, vals)}
    return tb.build_table(tb.HANDHELD, cells, row_marks={"Large Office": "*"}, footnotes=["* time misalignment"])


def test_table_iv_reproduces_paper_means_and_bold():
    t = _paper_table_iv()
    means = t.column_means()
    assert means["VIO"] == (pytest.approx(3.29195), 2)
    assert means["DeepTIO"][0] == pytest.approx(1.67030, abs=1e-4)
    # The paper prints 1.7502 for Vanilla DeepTIO, but its own five values average 2.0725.
    assert means["Vanilla DeepTIO"][0] == pytest.approx(2.07248, abs=1e-4)
    assert means["hybrid-tio graph"] == (None, 0)
    md = tb.to_markdown(t)
    rows = _rows(md)
    header = [p.strip() for p in md.splitlines()[2].strip("|").split("|")][1:]
    assert header == ["VIO", "VINet", "Vanilla DeepTIO", "DeepTIO", "hybrid-tio graph"]
    assert rows["Corridor 1"] == ["6.2496†", "**1.8825**", "2.1975", "1.9333", "–"]
    assert rows["Corridor 2"][0] == "**0.3343**"
    assert rows["Large Office*"][:2] == ["failed", "4.4359"] and rows["Large Office*"][3] == "**3.2648**"
    # The partial VIO mean (3.29195 in binary floating point rounds down) shows its count and never competes.
    assert rows["Mean"] == ["3.2919 (2/5)", "2.8736", "2.0725", "**1.6703**", "–"]
    assert "† the method reported itself lost" in md and "(k/N)" in md and "* time misalignment" in md


def test_robot_shape_reference_column_never_bold_and_extras_appended():
    C = tb.Cell
    cells = {("CPS Lab 1", "VINet"): C(1.3619), ("CPS Lab 1", "DeepTIO"): C(0.3824),
             ("CPS Lab 1", "Inertial+Wheel"): C(0.0931), ("CPS Lab 1", "ZUPT-INS"): C(0.5)}
    t = tb.build_table(tb.ROBOT, cells)
    assert t.columns == ["VINet", "DeepTIO", "hybrid-tio graph", "ZUPT-INS", "Inertial+Wheel"]
    rows = _rows(tb.to_markdown(t))
    assert rows["CPS Lab 1"] == ["1.3619", "**0.3824**", "–", "0.5000", "0.0931"]
    assert rows["Mean"][1] == "**0.3824**" and rows["Mean"][4] == "0.0931"


def test_ties_all_bold_and_na_cells():
    C = tb.Cell
    cells = {("s", "VIO"): C(1.0), ("s", "VINet"): C(1.0), ("s", "DeepTIO"): C(status="n/a", note="degenerate")}
    md = tb.to_markdown(tb.build_table(tb.HANDHELD, cells), decimals=2)
    rows = _rows(md)
    assert rows["s"][:4] == ["**1.00**", "**1.00**", "–", "n/a"]
    assert "n/a: no value could be computed" in md
    no_mean = tb.to_markdown(tb.build_table(tb.HANDHELD, cells, mean_row=False))
    assert "| Mean |" not in no_mean and "| s |" in no_mean
    d = tb.to_dict(tb.build_table(tb.HANDHELD, cells))
    assert d["cells"]["s"]["DeepTIO"] == {"value": None, "status": "n/a", "note": "degenerate"}
    assert d["means"]["VIO"] == {"mean": 1.0, "n": 1}


def test_best_per_column_and_fixed_row_order():
    C = tb.Cell
    shape = tb.TableShape("ablation", ("t (m)", "r (deg)", "ATE (m)"))
    cells = {("Thermal", "t (m)"): C(0.1497), ("Thermal", "r (deg)"): C(6.5839), ("Thermal", "ATE (m)"): C(6.8347),
             ("IMU", "t (m)"): C(0.1204), ("IMU", "r (deg)"): C(5.0151), ("IMU", "ATE (m)"): C(1.7779)}
    t = tb.build_table(shape, cells, mean_row=False, best_per="column", rows=["Thermal", "IMU"])
    rows = _rows(tb.to_markdown(t))
    assert list(rows) == ["Thermal", "IMU"]
    assert rows["IMU"] == ["**0.1204**", "**5.0151**", "**1.7779**"]
    assert rows["Thermal"] == ["0.1497", "6.5839", "6.8347"]


def test_number_text_formats_finite_numbers_and_marks_the_rest():
    assert tb.number_text(0.123456) == "0.1235" and tb.number_text(3, ".1f") == "3.0"
    assert tb.number_text(np.float32(2.5), ".2f") == "2.50" and tb.number_text(np.int64(7), ".0f") == "7"
    assert tb.number_text(12, "d") == "12" and tb.number_text(np.int64(12), "d") == "12"
    for missing in (None, float("nan"), float("inf"), "0.5", True):
        assert tb.number_text(missing) == tb.NO_NUMBER
    assert tb.is_number(np.float64(1.0)) and not tb.is_number(float("-inf")) and not tb.is_number(None)
