"""The report page: one self-contained HTML document (inline CSS, images as data: URIs).

Numbers come from the sidecar dict (``build.report_data``); each number cell also carries the
raw value in ``data-value`` so the page can be checked against the summaries it came from.
"""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from urllib.parse import quote

from rvops.replay.state_style import state_color
from rvops.report.format import (
    NONE,
    fmt_duration,
    fmt_fraction,
    fmt_int,
    fmt_met,
    fmt_probability,
)
from rvops.safety.states import STATE_NAMES

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:0;color:#1d2433;background:#f5f6f8}
header{background:#1d2433;color:#fff;padding:18px 28px}
header h1{margin:0 0 10px;font-size:22px}
.cards{display:flex;gap:14px;flex-wrap:wrap}
.card{background:#2c3547;border-radius:6px;padding:8px 14px;min-width:140px}
.card b{display:block;font-size:20px}
.card span{font-size:12px;color:#c6cbd6}
.card.alert{background:#8c1c13}
main{padding:8px 28px 40px}
section{background:#fff;border-radius:6px;padding:12px 18px;margin:16px 0;box-shadow:0 1px 2px #0002}
h2{font-size:18px;margin:6px 0 10px}
h3{font-size:16px;margin:4px 0 8px}
table{border-collapse:collapse;font-size:13px;width:100%}
th,td{border-bottom:1px solid #e3e6ea;padding:4px 6px;text-align:left;vertical-align:top}
th{background:#eef0f3;position:sticky;top:0}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
td.rec{min-width:300px}
td.rec code{word-break:normal;white-space:nowrap}
.scroll{overflow-x:auto}
code{font-size:12px;background:#f0f1f4;padding:1px 4px;border-radius:3px;word-break:break-all}
.state{padding:1px 6px;border-radius:3px;color:#fff;font-size:12px}
img{max-width:100%;height:auto;display:block;margin:6px 0}
.note{color:#666;font-size:12px;font-style:italic}
dl{display:grid;grid-template-columns:max-content auto;gap:2px 14px;font-size:13px;margin:4px 0 8px}
dt{color:#555}
.err{color:#8c1c13;font-family:monospace;font-size:12px}
"""


def state_css() -> str:
    """A badge colour class per safety state (every state of rvops.safety.states)."""
    return "".join(f".{name}{{background:{state_color(name)}}}" for name in STATE_NAMES)


def esc(v) -> str:
    return html.escape("" if v is None else str(v))


def num_cell(value, text: str) -> str:
    raw = "" if value is None else json.dumps(value)
    return f'<td class="num" data-value="{esc(raw)}">{text}</td>'


def state_badge(state: str | None) -> str:
    return NONE if state is None else f'<span class="state {esc(state)}">{esc(state)}</span>'


def verdict_badge(r: dict) -> str:
    """The worst-state badge of a pass, marked when the monitor never armed (no verdict)."""
    badge = state_badge(r["worst_state"])
    if r.get("armed_time_s") == 0:
        badge += ' <span class="note">never armed: no collision verdict</span>'
    return badge


def anchor(name: str) -> str:
    return "run-" + "".join(c if c.isalnum() else "-" for c in name)


def data_uri_png(b64: str) -> str:
    return f"data:image/png;base64,{b64}"


def _png(png: bytes, alt: str) -> str:
    return f'<img alt="{esc(alt)}" src="{data_uri_png(base64.b64encode(png).decode("ascii"))}">'


def header(data: dict) -> str:
    h = data["header"]
    worst = h["worst_total_collision_probability"]
    cards = [
        (fmt_int(h["passes"]), "passes analysed", False),
        (fmt_int(h["failures"]), "failed files", h["failures"] > 0),
        (
            fmt_probability(worst),
            f"worst total collision probability ({esc(h['worst_run'] or NONE)})",
            False,
        ),
    ]
    body = "".join(
        f'<div class="card{" alert" if alert else ""}"><b>{value}</b><span>{label}</span></div>'
        for value, label, alert in cards
    )
    return f'<header><h1>rvops nightly report — {esc(data["date"])}</h1><div class="cards">{body}</div></header>'


SUMMARY_COLUMNS = (
    "run",
    "scenario",
    "model",
    "epochs",
    "total P<sub>c</sub> Goggin eq. 12",
    "total P<sub>c</sub> Breger eq. 21",
    "peak P<sub>c</sub>",
    "peak at",
    "on collision trajectory",
    "first WARNING",
    "ABORT",
    "CAPTURED",
    "worst state",
    "final state",
    "NAV_DEGRADED",
    "NIS inside 95 % bounds",
    "recording",
)


def summary_row(r: dict, link: str) -> str:
    f = r["total_collision_probability_formulas"]
    breger = f.get("breger_eq21_exact")
    cells = [
        f'<td><a href="#{anchor(r["name"])}">{esc(r["name"])}</a></td>',
        f"<td>{esc(r['scenario'])}</td>",
        f"<td>{esc(r['model'])}</td>",
        num_cell(r["epochs"], fmt_int(r["epochs"])),
        num_cell(
            r["total_collision_probability"], fmt_probability(r["total_collision_probability"])
        ),
        num_cell(breger, fmt_probability(breger)),
        num_cell(r["peak_pc"], fmt_probability(r["peak_pc"])),
        num_cell(r["peak_pc_time_s"], fmt_met(r["peak_pc_time_s"])),
        num_cell(
            r["time_on_collision_trajectory_s"], fmt_duration(r["time_on_collision_trajectory_s"])
        ),
        num_cell(r["first_warning_time_s"], fmt_met(r["first_warning_time_s"])),
        num_cell(r["abort_time_s"], fmt_met(r["abort_time_s"])),
        num_cell(r["captured_time_s"], fmt_met(r["captured_time_s"])),
        f"<td>{verdict_badge(r)}</td>",
        f"<td>{state_badge(r['final_state'])}</td>",
        num_cell(r["nav_degraded_time_s"], fmt_duration(r["nav_degraded_time_s"])),
        num_cell(r["nis_fraction_inside"], fmt_fraction(r["nis_fraction_inside"])),
        f'<td class="rec"><a href="{esc(link)}">{esc(Path(r["rrd"]).name)}</a><br><code>{esc(r["view_command"])}</code></td>',
    ]
    return f'<tr data-run="{esc(r["name"])}">{"".join(cells)}</tr>'


def summary_table(data: dict, links: list[str]) -> str:
    if not data["runs"]:
        return '<section><h2>Passes</h2><p class="note">No analysed passes in this folder.</p></section>'
    head = "".join(f"<th>{c}</th>" for c in SUMMARY_COLUMNS)
    rows = "".join(summary_row(r, link) for r, link in zip(data["runs"], links, strict=True))
    level = data["runs"][0].get("collision_trajectory_pc")
    return (
        "<section><h2>Passes, riskiest first (worst state, then total probability)</h2>"
        f'<div class="scroll"><table id="summary"><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table></div>'
        '<p class="note">Total collision probability: Goggin eq. 12, 1 − ∏(1 − P<sub>F</sub> P<sub>c</sub>) '
        "over the counted epochs, and Breger eq. 21 (exact fault-tree form). Peak P<sub>c</sub>: "
        "largest instantaneous one-revolution-ahead P<sub>c</sub> of the pass. On collision trajectory: "
        f"time with P<sub>c</sub> ≥ {esc(level)}. NIS: fraction of the filter's normalised innovations "
        "inside the two-sided 95 % χ²(3) interval (≈ 95 % for a consistent filter). Times are mission "
        "elapsed time. Worst state: the most severe state of the pass after the monitor is armed "
        "(NAV_DEGRADED at any time); the badge of each pass.</p></section>"
    )


def screenshot_caption(r: dict, shot_note: str | None) -> str:
    """What the embedded viewer screenshot shows; a note about a missing screenshot (left by
    a batch that did not render one) never captions a screenshot rendered since."""
    if shot_note and shot_note.startswith("Rerun viewer"):
        return shot_note
    return f"Rerun viewer at the peak-Pc instant ({fmt_met(r['peak_pc_time_s'])})"


def run_section(r: dict, fig, shot_uri: str | None, shot_note: str | None, link: str) -> str:
    f = r["total_collision_probability_formulas"]
    details = [
        ("input", f"<code>{esc(r['input'])}</code>"),
        ("run id", esc(r["run_id"])),
        ("total, Goggin eq. 12", fmt_probability(f.get("goggin_eq12"))),
        ("total, Breger eq. 21 (exact)", fmt_probability(f.get("breger_eq21_exact"))),
        ("total, Breger eq. 22 (overbound)", fmt_probability(f.get("breger_eq22_overbound"))),
        ("final state", state_badge(r["final_state"])),
        ("rejected measurements", fmt_int(r["rejected_measurements"])),
        ("time NAV_DEGRADED", fmt_duration(r["nav_degraded_time_s"])),
        ("abort recommendations", fmt_int(r["abort_recommendations"])),
        (
            "NIS samples / 95 % bounds",
            f"{fmt_int(r['nis_samples'])} in "
            f"[{r['nis_bounds'][0]:.3g}, {r['nis_bounds'][1]:.3g}]: {fmt_fraction(r['nis_fraction_inside'])} inside",
        ),
        (
            "recording",
            f'<a href="{esc(link)}">{esc(Path(r["rrd"]).name)}</a> — open it with '
            f"<code>{esc(r['view_command'])}</code> (a window) or "
            f"<code>{esc(r['view_command'])} --web</code> (in a browser)",
        ),
    ]
    dl = "".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in details)
    if shot_uri:
        shot = f'<img alt="Rerun viewer at the peak-Pc instant" src="{shot_uri}"><p class="note">{esc(screenshot_caption(r, shot_note))}</p>'
    else:
        shot = f'<p class="note">{esc(shot_note or "no viewer screenshot (rvops report --screenshots renders one)")}</p>'
    return (
        f'<section id="{anchor(r["name"])}"><h3>{esc(r["name"])} — {esc(r["scenario"])} '
        f"({esc(r['model'])}) {verdict_badge(r)}</h3><dl>{dl}</dl>"
        f"{_png(fig.risk_png, 'range and Pc versus time')}"
        f"{_png(fig.trajectory_png, 'trajectory in the RIC planes')}{shot}</section>"
    )


def trends_section(data: dict, trend_png: bytes | None, history_path) -> str:
    if not data["trends"]:
        where = f" ({esc(history_path)})" if history_path else ""
        return f'<section><h2>Trends per night</h2><p class="note">No history table{where}.</p></section>'
    rows = "".join(
        f"<tr><td>{esc(t['date'])}</td>{num_cell(t['passes'], fmt_int(t['passes']))}"
        f"{num_cell(t['worst_total_collision_probability'], fmt_probability(t['worst_total_collision_probability']))}"
        f"{num_cell(t['worst_peak_pc'], fmt_probability(t['worst_peak_pc']))}</tr>"
        for t in data["trends"]
    )
    return (
        f"<section><h2>Trends per night</h2>{_png(trend_png, 'trends per night')}"
        '<table id="trends"><thead><tr><th>night</th><th>passes</th><th>worst total collision '
        f"probability</th><th>worst peak P<sub>c</sub></th></tr></thead><tbody>{rows}</tbody></table></section>"
    )


def failures_section(data: dict) -> str:
    if not data["failures"]:
        return '<section><h2>Failures</h2><p class="note">No failure: every file was analysed.</p></section>'
    rows = "".join(
        f'<tr><td><code>{esc(f.get("file"))}</code></td><td class="err">{esc(f.get("error"))}</td></tr>'
        for f in data["failures"]
    )
    return (
        '<section><h2>Failures</h2><table id="failures"><thead><tr><th>file</th><th>error</th>'
        f"</tr></thead><tbody>{rows}</tbody></table></section>"
    )


def rrd_link(rrd: str, out_dir: Path) -> str:
    return quote(os.path.relpath(rrd, out_dir.resolve()))


def render_page(
    data, runs, figures, shots, notes, trend_png, out_dir: Path, history_path=None
) -> str:
    links = [rrd_link(r["rrd"], out_dir) for r in data["runs"]]
    per_run = "".join(
        run_section(r, fig, shot, note, link)
        for r, fig, shot, note, link in zip(data["runs"], figures, shots, notes, links, strict=True)
    )
    body = (
        header(data)
        + "<main>"
        + summary_table(data, links)
        + (f"<h2>Per pass</h2>{per_run}" if per_run else "")
        + trends_section(data, trend_png, history_path)
        + failures_section(data)
        + "</main>"
    )
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>rvops report {esc(data['date'])}</title><style>{CSS}{state_css()}</style></head>"
        f"<body>{body}</body></html>\n"
    )
