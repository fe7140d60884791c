"""``planetmill reproduce`` end to end (the --tiny preset) and the markdown renderer."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest
from planetmill import cli
from planetmill import report as report_mod
from planetmill.report import PRESETS, markdown_to_html

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ("5", "6", "7", "8", "10", "11", "12", "13")
SPEED_KEYS = ("calibrated_viscous", "power_w", "measured_power_w", "relative_error_pct", "kinetic_per_ball_j",
              "kinetic_rel_per_ball_j", "friction_fraction", "energy_residual")


#: The matplotlib figures the report drew, by figure id (filled by tiny_report).
DRAWN: dict = {}


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    from planetmill.report import figures

    out = tmp_path_factory.mktemp("report")
    store = out / "runs.sqlite"
    save = figures._save

    def keep(study, where, fig_id, fig, name=None):
        DRAWN[fig_id] = fig
        save(study, where, fig_id, fig, name)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", keep)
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
        # Issue 13 item 2: power_w is the mean, as in every output; the comparison with the
        # measurement uses the steady power beside it.
        assert d["power_w"] == d["power_mean_w"] and d["power_sem_w"] == d["power_mean_sem_w"]
        assert d["relative_error_pct"] == pytest.approx(100 * (d["power_steady_w"] - m) / m)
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


#: The section test_sections_are_extensible looks for in the rerun's report.
EXTRA_SECTION = "Extra section 4f2a"


@pytest.fixture(scope="module")
def tiny_rerun(tiny_report, tmp_path_factory):
    """``reproduce --tiny`` again on the first run's store, with one section appended to
    planetmill.report.SECTIONS, as the docs say to extend the report. One rerun serves the
    reuse test and the section test: each rerun makes the Burgio comparison again."""
    _, store = tiny_report
    out = tmp_path_factory.mktemp("rerun")
    extra = lambda study: f"## {EXTRA_SECTION}\n\n{len(study.runs)} runs."
    report_mod.SECTIONS.append(extra)
    try:
        rc = cli.main(["reproduce", "--tiny", "--out", str(out), "--no-progress", "--store", str(store)])
    finally:
        report_mod.SECTIONS.remove(extra)
    assert rc == 0
    return out


def test_rerun_with_the_store_reuses_every_run(tiny_rerun):
    runs = json.loads((tiny_rerun / "summary.json").read_text())["runs"]
    # Since issue 13 'runs' lists every run, the Burgio comparison's too; those need impact
    # statistics the store does not keep, so they are made again (and say so). Every other run
    # is reused, as before.
    stored = [r for r in runs if r["purpose"] != "Burgio comparison"]
    assert stored and all(r["reused"] for r in stored)
    assert not any(r["reused"] for r in runs if r["purpose"] == "Burgio comparison")


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--quick", "--tiny"], "--quick and --tiny"),
        (["--tiny", "--seconds", "-1"], "--seconds"),
        (["--tiny", "--workers", "0"], "--workers"),
        (["--tiny", "--speeds", "200"], "at least two"),
        (["--tiny", "--speeds", "200", "250"], "--speeds 250: no measured power"),
        (["--tiny", "--seconds", "1e12"], "invalid option: --seconds = 1e+12: the run would take"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, argv, msg):
    rc = cli.main(["reproduce", "--out", str(tmp_path), "--no-progress", *argv])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_sections_are_extensible(tiny_rerun):
    """A function appended to SECTIONS becomes a section of report.md and report.html (the
    stored runs are reused, so only the report is written again)."""
    md = (tiny_rerun / "report.md").read_text()
    assert re.search(rf"## {EXTRA_SECTION}\n\n\d+ runs\.", md)  # the section as its function wrote it
    assert f"<h2>{EXTRA_SECTION}</h2>" in (tiny_rerun / "report.html").read_text()


def test_markdown_to_html_renders_the_reports_constructs():
    md = "# Title *x*\n\nSome `code` and **bold** <b>.\n\n| a | b |\n|---|---|\n| 1 | 2 < 3 |\n\n- one\n- two\n\n![Fig. 6](fig6.png)\n"
    h = re.sub(r">\s+<", "><", markdown_to_html(md))  # line breaks between tags mean nothing in HTML
    assert "<h1>Title <em>x</em></h1>" in h
    assert "<p>Some <code>code</code> and <strong>bold</strong> &lt;b&gt;.</p>" in h
    assert "<tr><th>a</th><th>b</th></tr>" in h and "<tr><td>1</td><td>2 &lt; 3</td></tr>" in h
    assert "---" not in h
    assert "<ul><li>one</li><li>two</li></ul>" in h
    assert '<img src="fig6.png" alt="Fig. 6">' in h


def test_markdown_to_html_is_a_full_commonmark_renderer():
    # What the old hand-written converter got wrong: fenced code (the loop section's account),
    # links, numbered lists, and emphasis with a '*' inside a table cell.
    md = "```\nx < y\n  indented\n```\n\nSee [docs](docs/loop.md).\n\n1. first\n2. second\n\n| a |\n|---|\n| **b** |\n"
    h = re.sub(r">\s+<", "><", markdown_to_html(md))
    assert "<pre><code>x &lt; y\n  indented\n</code></pre>" in h
    assert '<a href="docs/loop.md">docs</a>' in h
    assert "<ol><li>first</li><li>second</li></ol>" in h
    assert "<td><strong>b</strong></td>" in h


def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


#: Appended to a copy of report.html beside it: after the page loads, write what loaded into the page.
CHECK_SCRIPT = """<script>
window.addEventListener("load", () => {
  const imgs = [...document.images].map(i => ({src: i.getAttribute("src"), ok: i.complete && i.naturalWidth > 0}));
  const tables = [...document.querySelectorAll("table")].map(t => ({rows: t.rows.length, cols: t.rows[0].cells.length,
    width: t.getBoundingClientRect().width}));
  const pre = document.createElement("pre"); pre.id = "planetmill-check";
  pre.textContent = JSON.stringify({imgs, tables}); document.body.appendChild(pre);
});
</script>"""


@pytest.mark.skipif(_chromium() is None, reason="no chromium (apt-get install chromium); the browser check is opt-in")
def test_report_html_in_a_headless_browser_every_image_loads_and_tables_render(tiny_report):
    out, _ = tiny_report
    page = (out / "report.html").read_text()
    check = out / "browser-check.html"
    check.write_text(page.replace("</body>", CHECK_SCRIPT + "</body>"))
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000"]
    p = subprocess.run([_chromium(), *flags, "--dump-dom", check.as_uri()], capture_output=True, text=True, timeout=120)
    found = re.search(r'<pre id="planetmill-check">(.*?)</pre>', p.stdout, re.DOTALL)
    assert found, p.stderr[-2000:]
    import html as htmllib

    result = json.loads(htmllib.unescape(found.group(1)))
    md = (out / "report.md").read_text()
    assert len(result["imgs"]) == md.count("![") and result["imgs"]
    assert all(i["ok"] for i in result["imgs"]), [i for i in result["imgs"] if not i["ok"]]
    assert len(result["tables"]) == md.count("\n|---")
    assert all(t["rows"] >= 2 and t["cols"] >= 1 and t["width"] > 0 for t in result["tables"])
    # The screenshot check of docs/reproduce.md: the page renders to a PNG that is not blank.
    shot = out / "report-screenshot.png"
    subprocess.run([_chromium(), *flags, "--window-size=1200,2400", f"--screenshot={shot}", (out / "report.html").as_uri()],
                   capture_output=True, timeout=120)
    from matplotlib.image import imread

    pixels = imread(shot)
    assert pixels.shape[:2] == (2400, 1200) and pixels.reshape(-1, pixels.shape[-1]).std(axis=0).max() > 0.05


def test_header_and_runs_csv_cover_every_run_of_the_study(tiny_report):
    # Issue 13 item 3: the header's count and largest residual left out the loop's and the
    # Burgio comparison's runs.
    import csv

    out, _ = tiny_report
    s = json.loads((out / "summary.json").read_text())
    md = (out / "report.md").read_text()
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    purposes = {r["purpose"] for r in rows}
    assert {"calibration grid", "loop design", "Burgio comparison", "ball picture"} <= purposes
    # The loop's design runs: its own count of them; the Burgio runs: 4 speeds x 2 readings + 4 fillings.
    assert sum(r["purpose"] == "loop design" for r in rows) <= s["loop"]["settings"]["design_runs"]
    assert sum(r["purpose"] == "Burgio comparison" for r in rows) == 12
    assert len(rows) == s["n_runs"] == len(s["runs"]) + 1
    assert f"{s['n_runs']} runs in all" in md
    largest = max(float(r["energy_residual"]) for r in rows)
    assert s["max_energy_residual"] == pytest.approx(largest, rel=1e-12)
    assert f"{largest:.2e} of the wall work" in md
    for r in rows[:-1]:
        assert float(r["power_mean_w"]) == pytest.approx(next(x for x in s["runs"] if x["key"] == r["key"])["power_mean_w"])
    assert "## Definitions and runs" in md and "Steady power" in md


def test_every_run_listed_shows_the_settings_that_tell_it_apart(tiny_report):
    # Issue 24 item 2: the loop's 640 rows showed 16 distinct settings, 40 identical-looking rows
    # each with different powers. Two different runs now differ in a listed setting.
    import csv

    from planetmill.report.command import CSV_COLUMNS

    out, _ = tiny_report
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    outcome = {"key", "power_mean_w", "power_mean_sem_w", "power_steady_w", "power_steady_sem_w", "steady_start_s",
               "energy_residual", "reused"}
    shown = [c for c in CSV_COLUMNS if c not in outcome]
    assert {"seed", "premilled_s", "charge_damping", "air_drag_cd", "rolling_friction", "liner_friction"} <= set(shown)
    seen: dict = {}
    for r in rows:
        if r["purpose"] == "ball picture":
            continue
        settings = tuple(r[c] for c in shown if c != "purpose")
        assert seen.setdefault(settings, r["key"]) == r["key"], settings
    loop_rows = [r for r in rows if r["purpose"] == "loop design"]
    assert {r["premilled_s"] for r in loop_rows} != {"0.0"}  # the loop's runs continue a milled charge
    # summary.json's runs carry the same settings, and the 'Every run' table names them.
    s = json.loads((out / "summary.json").read_text())
    assert all({"seed", "premilled_s", "charge_damping"} <= set(run) for run in s["runs"])
    md = (out / "report.md").read_text()
    assert "| other settings |" in md and "milled start" in md


def test_figures_show_what_their_captions_say(tiny_report):
    # Issue 13 item 8, read from the figures the report drew.
    out, _ = tiny_report
    md = (out / "report.md").read_text()
    for name in ("loop_residual.png", "loop_measured_vs_predicted.png"):
        assert f"]({name})" in md and (out / name).read_bytes()[:8] == PNG_MAGIC
    # Figs. 7 and 12: the full-range panel shows every point, the start-up included.
    for fig_id in ("7", "12"):
        full = DRAWN[fig_id].axes[0]
        ys = np.concatenate([line.get_ydata() for line in full.get_lines() if len(line.get_ydata()) > 2])
        lo, hi = full.get_ylim()
        ys = ys[np.isfinite(ys)]
        assert lo <= ys.min() and ys.max() <= hi
    # Fig. 8: a length scale and the disc-centre direction in every top view.
    texts = [t.get_text() for ax in DRAWN["8"].axes for t in ax.texts]
    k = len(DRAWN["8"].axes) // 2
    assert sum(t.endswith(" mm") for t in texts) == 2 * k and sum("disc" in t for t in texts) == k
    # Fig. 13: error bars on planetmill's friction power.
    from matplotlib.container import ErrorbarContainer

    assert any(isinstance(c, ErrorbarContainer) for c in DRAWN["13"].axes[0].containers)
    # The loop's figures: titles, and the 1:1 line labelled and on y = x.
    for fig_id in ("loop_residual", "loop_measured_vs_predicted"):
        assert DRAWN[fig_id].axes[0].get_title()
    one = [ln for ln in DRAWN["loop_measured_vs_predicted"].axes[0].get_lines() if "1:1" in ln.get_label()]
    assert len(one) == 1 and np.array_equal(one[0].get_xdata(), one[0].get_ydata())
    # Fig. 6: the model with the effect the loop found, at the loop's predicted powers.
    s = json.loads((out / "summary.json").read_text())
    labels = {ln.get_label(): ln for ln in DRAWN["6"].axes[0].get_lines()}
    if s["loop"]["effect"] != "none":
        line = next(ln for lab, ln in labels.items() if "the loop's effect" in lab)
        assert list(line.get_ydata()) == pytest.approx(s["loop"]["predicted_after_w"])
    assert any("loop's base fit" in lab for lab in labels)


def test_fig5_has_no_false_jump_at_the_start(tiny_report):
    # The disc is at rest until milling starts: a sample at t = 0 drew V_x jumping from 0 to its
    # full 1.3 m/s. From just after 0 the curve is the bowl centre's speed omega R throughout.
    vx, vy = DRAWN["5"].axes[0].get_lines()[:2]
    speed = np.hypot(vx.get_ydata(), vy.get_ydata())
    omega_r = 200.0 * 2 * np.pi / 60 * 0.0625  # disc speed x disc radius [m/s]
    assert speed == pytest.approx(np.full_like(speed, omega_r), rel=1e-9)


def test_the_report_defines_its_symbols_and_words_once(tiny_report):
    out, _ = tiny_report
    md = (out / "report.md").read_text()
    for term in ("**V** = V_dn = V_ds", "**L_d**", "**E_w**", "**W_g**", "**chi^2/dof**", "**AICc**",
                 "**Leave-one-out**", "**Likelihood ratio**", "**Catch-all**"):
        assert md.count(term) == 1, term
    assert "issue 16" not in md and "SPEC §" not in md
