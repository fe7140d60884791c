"""``planetmill reproduce`` end to end (the --tiny preset) and the markdown renderer."""

import json

import pytest

from planetmill import cli
from planetmill import report as report_mod
from planetmill.report import PRESETS, SECTIONS, markdown_to_html

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("5", "6", "7", "8", "10", "11", "12", "13")
SPEED_KEYS = ("calibrated_viscous", "power_w", "measured_power_w", "relative_error_pct", "kinetic_per_ball_j",
              "kinetic_rel_per_ball_j", "friction_fraction", "energy_residual")


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    store = out / "runs.sqlite"
    rc = cli.main(["reproduce", "--tiny", "--out", str(out), "--no-progress", "--store", str(store)])
    assert rc == 0
    return out, store


def test_reproduce_writes_every_file(tiny_report):
    out, _ = tiny_report
    for name in ("report.md", "report.html", "summary.json"):
        assert (out / name).stat().st_size > 0
    for fig in FIGURES:
        assert (out / f"fig{fig}.png").read_bytes()[:8] == PNG_MAGIC
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    for fig in FIGURES:
        assert f"](fig{fig}.png)" in md
        assert f'<img src="fig{fig}.png"' in html
    assert html.count("<table>") == md.count("\n|---")


def test_summary_json_contract_and_consistency(tiny_report):
    out, _ = tiny_report
    s = json.loads((out / "summary.json").read_text())
    measured = {"200": 81.4, "300": 114.0, "400": 152.0, "500": 204.0}
    for key, m in measured.items():
        d = s[key]
        for k in SPEED_KEYS:
            assert k in d, (key, k)
        assert d["measured_power_w"] == m
        assert d["relative_error_pct"] == pytest.approx(100 * (d["power_w"] - m) / m)
        assert d["friction_fraction"] == pytest.approx(d["friction_power_w"] / d["power_mean_w"])
        assert 0.0 <= d["calibrated_viscous"] <= max(PRESETS["tiny"].viscous_grid)
        assert 0.0 <= d["energy_residual"] < 0.01
        assert d["paper"]["test_power_w"] == m
    assert set(s["power_law_kinetic"]) >= {"exponent", "r2"}
    assert 0.0 < s["power_law_kinetic"]["r2"] <= 1.0
    # Every run of the study is listed with its dt and residual; the grid is speeds x V grid.
    grid = [r for r in s["runs"] if r["purpose"] == "calibration grid"]
    assert len(grid) == 4 * len(PRESETS["tiny"].viscous_grid)
    assert all(r["dt"] > 0 and r["energy_residual"] < 0.01 for r in s["runs"])


def test_report_states_dt_time_runs_and_residuals(tiny_report):
    out, _ = tiny_report
    md = (out / "report.md").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert f"{s['n_runs']} runs" in md
    assert "time step dt = " in md and "0.04 s milled per run" in md
    every = md.split("## Every run")[1]
    assert every.count("\n| ") == len(s["runs"]) + 2  # header + one row per run + the ball picture
    assert "disagrees with the paper" in md or "every measured power is reached" in md


def test_rerun_with_the_store_reuses_every_run(tiny_report, tmp_path):
    _, store = tiny_report
    rc = cli.main(["reproduce", "--tiny", "--out", str(tmp_path), "--no-progress", "--store", str(store)])
    assert rc == 0
    runs = json.loads((tmp_path / "summary.json").read_text())["runs"]
    assert runs and all(r["reused"] for r in runs)


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--quick", "--tiny"], "--quick and --tiny"),
        (["--tiny", "--seconds", "-1"], "--seconds"),
        (["--tiny", "--workers", "0"], "--workers"),
        (["--tiny", "--speeds", "200"], "at least two"),
        (["--tiny", "--speeds", "200", "250"], "--speeds 250: no measured power"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, argv, msg):
    rc = cli.main(["reproduce", "--out", str(tmp_path), "--no-progress", *argv])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_sections_are_extensible(tiny_report, tmp_path, monkeypatch):
    """A function appended to SECTIONS becomes a section of report.md and report.html (the
    stored runs are reused, so only the report is written again)."""
    _, store = tiny_report
    marker = "Extra section 4f2a"
    monkeypatch.setattr(report_mod, "SECTIONS", [*SECTIONS, lambda study: f"## {marker}\n\n{len(study.runs)} runs."])
    rc = cli.main(["reproduce", "--tiny", "--out", str(tmp_path), "--no-progress", "--store", str(store)])
    assert rc == 0
    md = (tmp_path / "report.md").read_text()
    assert md.rstrip().endswith(" runs.") and f"## {marker}" in md
    assert f"<h2>{marker}</h2>" in (tmp_path / "report.html").read_text()


def test_markdown_to_html_renders_the_reports_constructs():
    md = "# Title *x*\n\nSome `code` and **bold** <b>.\n\n| a | b |\n|---|---|\n| 1 | 2 < 3 |\n\n- one\n- two\n\n![Fig. 6](fig6.png)\n"
    h = markdown_to_html(md)
    assert "<h1>Title <em>x</em></h1>" in h
    assert "<p>Some <code>code</code> and <strong>bold</strong> &lt;b&gt;.</p>" in h
    assert "<tr><th>a</th><th>b</th></tr>" in h and "<tr><td>1</td><td>2 &lt; 3</td></tr>" in h
    assert "---" not in h
    assert "<ul><li>one</li><li>two</li></ul>" in h
    assert '<img src="fig6.png" alt="Fig. 6">' in h
