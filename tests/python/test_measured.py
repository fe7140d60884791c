"""Measured-data CSVs: the paper's default, every column, and one clear error per bad file."""


import numpy as np
import pytest
from planetmill import DataError
from planetmill.measured import load_measured, parse_measured


def test_paper_data_is_the_default():
    m = load_measured()
    np.testing.assert_array_equal(m.speeds, [200, 300, 400, 500])
    np.testing.assert_array_equal(m.columns["power_w"], [81.4, 114, 152, 204])
    assert m.power_sd is None and m.observables == ["power_w"]


def test_all_columns_and_round_trip():
    text = "# a lab\nspeed_rpm,power_w,power_sd_w,friction_power_w,kinetic_per_ball_j\n200,80,4,5,0.01\n400,150,6,12,0.05\n"
    m = parse_measured(text, "lab.csv")
    assert m.observables == ["power_w", "kinetic_per_ball_j", "friction_power_w"]
    np.testing.assert_array_equal(m.power_sd, [4, 6])
    again = parse_measured(m.to_csv(), "again")
    for k in m.columns:
        np.testing.assert_array_equal(again.columns[k], m.columns[k])
    assert m.without(0).speeds.tolist() == [400]


@pytest.mark.parametrize(
    "text, needle",
    [
        ("", "empty"),
        ("# only a comment\n", "empty"),
        ("speed_rpm\n200\n300\n", "missing column 'power_w'"),
        ("speed_rpm,power_w\n200,80\n200,90\n", "appears twice"),
        # Lines counted one way, as in the file (the header is line 1, comments count).
        ("# mill A\nspeed_rpm,power_w\n200,80\n\n200,90\n", "lines 3 and 5: speed 200 r/min appears twice"),
        ("# mill A\nspeed_rpm,power_w\n200,80\n300,ninety\n", "line 4, column power_w: 'ninety' is not a number"),
        ("speed_rpm,power_w\n200,eighty\n300,90\n", "line 2, column power_w: 'eighty' is not a number"),
        ("speed_rpm,power_w\n200,-5\n300,90\n", "column power_w: -5 must be >= 0"),
        ("speed_rpm,power_w\n-200,5\n300,90\n", "speed_rpm: -200 must be > 0"),
        ("speed_rpm,power_kw\n200,0.08\n300,0.09\n", "'power_kw' is in another unit: give power_w"),
        ("speed_rpm,power_w,notes\n200,80,x\n300,90,y\n", "unknown column 'notes'"),
        ("speed_rpm,power_w\n200,80\n", "at least two speeds"),
        ("speed_rpm,power_w\n200,80,3\n300,90\n", "3 fields, the header has 2"),
        ("speed_rpm,power_w\n200,nan\n300,90\n", "must be finite"),
        ("speed_rpm,power_w,power_sd_w\n200,80,0\n300,90,1\n", "power_sd_w: 0 must be > 0"),
    ],
)
def test_bad_files_get_one_clear_error(text, needle):
    with pytest.raises(DataError, match=needle.replace("(", r"\(")):
        parse_measured(text, "bad.csv")


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_measured(tmp_path / "none.csv")
    p = tmp_path / "b.csv"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DataError, match="not UTF-8"):
        load_measured(p)


def test_loop_cli_exits_2_on_bad_data(tmp_path, monkeypatch, capsys):
    from test_loop import loop_cli_without_runs

    p = tmp_path / "bad.csv"
    p.write_text("speed_rpm,power_w\n200,80\n200,81\n")
    code, err = loop_cli_without_runs(["loop", "--measured", str(p)], monkeypatch, capsys)
    assert code == 2 and "appears twice" in err and "Traceback" not in err
    code, err = loop_cli_without_runs(["loop", "--free", "nothing"], monkeypatch, capsys)
    assert code == 2 and "--free" in err


from hypothesis import given, settings
from hypothesis import strategies as st

CELLS = st.one_of(st.sampled_from(["200", "-1", "nan", "1e400", "", "abc", "0", "3.5", " 7 "]), st.text(max_size=6))
HEADERS = st.lists(st.sampled_from(["speed_rpm", "power_w", "power_sd_w", "friction_power_w", "power_kw", "x"]), max_size=4)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.one_of(st.text(max_size=200), st.builds(
    lambda h, rows: "\n".join([",".join(h)] + [",".join(r) for r in rows]), HEADERS, st.lists(st.lists(CELLS, max_size=4), max_size=5))))
def test_random_text_gives_data_or_a_data_error(text):
    """Random text and random near-CSV tables: parsed, or refused with a DataError; nothing else."""
    try:
        m = parse_measured(text, "fuzz.csv")
    except DataError:
        return
    assert len(m.speeds) >= 2 and np.all(m.speeds > 0) and np.all(m.columns["power_w"] >= 0)
