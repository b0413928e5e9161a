"""The leaderboard as one self-contained static page: ``index.html`` beside ``leaderboard.json``.

Everything the page needs is inside it (styles, the sorting script, the figures as base64
PNG), so it opens from a file, an e-mail attachment or a CI artefact with no network. It shows
the ranking with intervals, the bearing z-force per group, the Te p-p reduction per entry, one
table per entry with every metric, a card per policy (kind, what it was trained on, the spec
that was run, its hash and the command that reproduces its row) and the figures. Every table
sorts by any column on a click on its header (numbers by value, intervals by their centre).
Rows that
``ieds-gym leaderboard --against-published`` added to the published table (``"added": true``
in ``overall``) carry the class ``added`` and a "new" badge.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

#: The per-entry columns, in the order of ``leaderboard.md``.
ENTRY_COLUMNS: tuple[str, ...] = (
    "Te_pp", "Te_pp_reduction_pct", "Te_ac_rms", "Te_line_f_s", "Te_line_6f_s",
    "Te_line_12f_s", "Fb1z_ac_rms", "Fb2z_ac_rms", "Fb3z_ac_rms", "F_mesh1_ac_rms",
    "F_mesh2_ac_rms", "Te_mean_error", "comp_rms", "score",
)
#: Figures embedded when present in the output directory (in this order, then any other PNG).
FIGURES: tuple[str, ...] = ("ranking.png", "spectra_condition1.png", "spectra_sensor_offset.png")

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:1.5rem auto;
max-width:1400px;padding:0 1rem;color:#1b1f23;background:#fff}
h1{font-size:1.5rem;margin-bottom:.2rem}h2{font-size:1.2rem;margin-top:2rem;
border-bottom:1px solid #d0d7de;padding-bottom:.2rem}h3{font-size:1rem;margin:1.2rem 0 .3rem}
.meta{color:#57606a;font-size:.9rem}.wrap{overflow-x:auto}
table{border-collapse:collapse;font-size:.85rem;margin:.4rem 0}
th,td{border:1px solid #d0d7de;padding:.25rem .5rem;text-align:right;white-space:nowrap}
th{background:#f6f8fa;cursor:pointer;user-select:none;position:relative;padding-right:1.2rem}
th::after{content:"\\2195";position:absolute;right:.3rem;color:#8c959f;font-size:.75rem}
th.asc::after{content:"\\25B2";color:#0969da}th.desc::after{content:"\\25BC";color:#0969da}
td.name,th.name{text-align:left}tbody tr:nth-child(even){background:#fafbfc}
tr.added{background:#fff8c5!important}.badge{display:inline-block;font-size:.7rem;
padding:0 .35rem;margin-left:.3rem;border-radius:.6rem;background:#bf8700;color:#fff}
.kind{font-size:.75rem;color:#57606a}.ci{color:#57606a}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(330px,1fr));gap:.8rem}
.card{border:1px solid #d0d7de;border-radius:6px;padding:.6rem .8rem;font-size:.85rem}
.card.added{border-color:#bf8700;background:#fffbe6}.card h3{margin:0 0 .4rem}
.card dl{display:grid;grid-template-columns:max-content 1fr;gap:.15rem .6rem;margin:0}
.card dt{color:#57606a}.card dd{margin:0;overflow-wrap:anywhere}
code{font-family:ui-monospace,SFMono-Regular,Menlo,monospace;font-size:.8rem;
background:#f6f8fa;padding:0 .2rem;border-radius:3px}
figure{margin:1rem 0}figure img{max-width:100%;border:1px solid #d0d7de}
figcaption{font-size:.85rem;color:#57606a}
"""

# Sorting: a click on a header sorts its table's body by that column, toggling the direction.
# Cells carry data-v (a number, or text); a missing value sorts last in both directions.
_JS = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.querySelectorAll("thead th");
  heads.forEach(function (th, col) {
    th.addEventListener("click", function () {
      var asc = !th.classList.contains("asc");
      heads.forEach(function (h) { h.classList.remove("asc", "desc"); });
      th.classList.add(asc ? "asc" : "desc");
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      function key(row) {
        var v = row.cells[col].getAttribute("data-v");
        if (v === null || v === "") { return null; }
        var x = Number(v);
        return isNaN(x) ? v.toLowerCase() : x;
      }
      rows.sort(function (a, b) {
        var ka = key(a), kb = key(b);
        if (ka === null) { return kb === null ? 0 : 1; }
        if (kb === null) { return -1; }
        var c = ka < kb ? -1 : (ka > kb ? 1 : 0);
        return asc ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and math.isfinite(float(x)):
        return float(x)
    return None


def _cell(value: Any, text: str | None = None, cls: str = "") -> str:
    """A ``<td>`` whose ``data-v`` is the sort key (numbers raw, text lower-cased by the JS)."""
    v = _num(value)
    key = repr(v) if v is not None else ("" if value is None else str(value))
    shown = text if text is not None else ("-" if value is None else str(value))
    c = f' class="{cls}"' if cls else ""
    return f'<td{c} data-v="{_e(key)}">{_e(shown)}</td>'


def _interval(m: Any, lo: Any, hi: Any, digits: int) -> tuple[float | None, str]:
    mv = _num(m)
    if mv is None:
        return None, "-"
    lv, hv = _num(lo), _num(hi)
    if lv is None or hv is None or (lv == mv == hv):
        return mv, f"{mv:.{digits}f}"
    return mv, f"{mv:.{digits}f} [{lv:.{digits}f}, {hv:.{digits}f}]"


def _table(head: Sequence[str], rows: Sequence[tuple[str, Sequence[str]]], tid: str) -> str:
    """``rows``: (tr class, cells); the first header is the name column."""
    th = "".join(f'<th class="name">{_e(h)}</th>' if i == 0 else f"<th>{_e(h)}</th>"
                 for i, h in enumerate(head))
    body = "".join(f'<tr class="{cls}">{"".join(cells)}</tr>' if cls else
                   f'<tr>{"".join(cells)}</tr>' for cls, cells in rows)
    return (f'<div class="wrap"><table class="sortable" id="{_e(tid)}"><thead><tr>{th}'
            f"</tr></thead><tbody>{body}</tbody></table></div>")


def _name_cell(row: dict[str, Any]) -> str:
    badge = '<span class="badge">new</span>' if row.get("added") else ""
    return (f'<td class="name" data-v="{_e(row["policy"])}"><a href="#card-{_e(row["policy"])}">'
            f'{_e(row["policy"])}</a>{badge}</td>')


def ranked(result: dict[str, Any]) -> list[dict[str, Any]]:
    """``overall`` rows by descending normalised score (rows without a score last)."""
    return sorted(result["overall"], key=lambda o: -(_num(o.get("score_iqm")) or -math.inf))


def ranking_table(result: dict[str, Any]) -> str:
    """The ranking table (score and Te p-p reduction IQM with their intervals)."""
    rows = []
    for i, o in enumerate(ranked(result), 1):
        sm, st = _interval(o.get("score_iqm"), o.get("score_ci95_low"),
                           o.get("score_ci95_high"), 2)
        rm, rt = _interval(o.get("reduction_iqm"), o.get("reduction_ci95_low"),
                           o.get("reduction_ci95_high"), 1)
        pm, pt = _interval(o.get("p_better_score"), o.get("p_better_score_ci95_low"),
                           o.get("p_better_score_ci95_high"), 2)
        cells = [_name_cell(o), _cell(i), _cell(o.get("kind", "")),
                 _cell(sm, st), _cell(o.get("score_ci95_low"),
                                      _fmt_num(o.get("score_ci95_low"), 2)),
                 _cell(o.get("score_ci95_high"), _fmt_num(o.get("score_ci95_high"), 2)),
                 _cell(rm, rt), _cell(pm, pt), _cell(o.get("n_diverged", 0))]
        rows.append(("added" if o.get("added") else "", cells))
    vs = result["meta"].get("p_better_vs", {}).get("score", "the best classical")
    head = ["policy", "rank", "kind", "score IQM [95 % CI]", "score CI low",
            "score CI high", "Te p-p reduction IQM [%]", f"P(better than {vs})", "diverged"]
    return _table(head, rows, "ranking")


def bearing_table(result: dict[str, Any]) -> str:
    """The bearing z-force AC RMS per suite group (IQM [95 % CI] over the group's entries and
    seeds, the mean of shafts 1-3) and the probability of being lower than the group's best
    classical policy: the Markdown's table of the same name, rows in the ranking's order.
    """
    groups = [g for g in dict.fromkeys(r.get("group") for r in result["records"])
              if any(f"bearing_z_{g}_iqm" in o for o in result["overall"])]
    vs = result["meta"].get("p_better_vs", {})
    rows = []
    for o in ranked(result):
        if not any(f"bearing_z_{g}_iqm" in o for g in groups):
            continue
        cells = [_name_cell(o), _cell(o.get("kind", ""))]
        for key, digits in [(f"bearing_z_{g}_iqm", 3) for g in groups] + \
                [(f"p_better_bearing_z_{g}", 2) for g in groups]:
            stem = key.removesuffix("_iqm")
            cells.append(_cell(*_interval(o.get(key), o.get(f"{stem}_ci95_low"),
                                          o.get(f"{stem}_ci95_high"), digits)))
        rows.append(("added" if o.get("added") else "", cells))
    head = ["policy", "kind", *[f"{g} [N]" for g in groups],
            *[f"P(lower than {vs.get(f'bearing_z_{g}', '-')}), {g}" for g in groups]]
    return _table(head, rows, "bearing")


def _fmt_num(x: Any, digits: int) -> str:
    v = _num(x)
    return "-" if v is None else f"{v:.{digits}f}"


def _records(result: dict[str, Any]) -> dict[tuple[str, str, str], dict[str, Any]]:
    return {(r["policy"], r["scenario"], r["metric"]): r for r in result["records"]}


def _rec_cell(rec: dict[str, Any] | None, digits: int) -> str:
    if rec is None:
        return _cell(None)
    m, text = _interval(rec.get("mean"), rec.get("ci95_low"), rec.get("ci95_high"), digits)
    if rec.get("n_diverged"):
        text += f" ({rec['n_diverged']} div.)"
    return _cell(m, text)


def reduction_table(result: dict[str, Any]) -> str:
    """Te p-p reduction against no compensation, one column per entry."""
    recs = _records(result)
    entries = result["meta"]["entries"]
    rows = []
    for o in ranked(result):
        cells = [_name_cell(o)] + [_rec_cell(recs.get((o["policy"], e, "Te_pp_reduction_pct")),
                                             1) for e in entries]
        rows.append(("added" if o.get("added") else "", cells))
    return _table(["policy", *entries], rows, "reduction")


def entry_tables(result: dict[str, Any]) -> str:
    """One table per entry with every metric (mean [95 % CI])."""
    recs = _records(result)
    units = {r["metric"]: r.get("unit", "") for r in result["records"]}
    parts = []
    for e in result["meta"]["entries"]:
        cols = [c for c in ENTRY_COLUMNS if any((o["policy"], e, c) in recs
                                                for o in result["overall"])]
        rows = []
        for o in ranked(result):
            cells = [_name_cell(o)] + [_rec_cell(recs.get((o["policy"], e, c)), 3)
                                       for c in cols]
            rows.append(("added" if o.get("added") else "", cells))
        group = next((r.get("group") for r in result["records"] if r["scenario"] == e), "")
        head = ["policy", *[f"{c} [{units.get(c, '')}]" for c in cols]]
        parts.append(f'<h3 id="entry-{_e(e)}">{_e(e)} <span class="kind">{_e(group)}</span>'
                     f"</h3>{_table(head, rows, f'entry-table-{e}')}")
    return "".join(parts)


def reproduce_command(row: dict[str, Any], meta: dict[str, Any]) -> str:
    """The command that reproduces one policy's row (``row["command"]`` when recorded)."""
    if row.get("command"):
        return str(row["command"])
    name = row["policy"]
    seeds = meta.get("seeds") or []
    seed_arg = ""
    if seeds and list(seeds) != list(range(20_000, 20_010)):
        seed_arg = " --seeds " + " ".join(str(s) for s in seeds)
    if row.get("kind") == "user":
        spec = row.get("spec") or row.get("source") or name
        how = " --against-published" if row.get("added") and not seed_arg else seed_arg
        return f"ieds-gym leaderboard --user-policy {name}={spec}{how}"
    return f"ieds-gym leaderboard --policies {name}{seed_arg}"


def policy_cards(result: dict[str, Any]) -> str:
    """A card per policy: kind, trained on, spec, source, hash, reproducing command."""
    meta = result["meta"]
    parts = []
    for o in ranked(result):
        fields = [("kind", o.get("kind", "-")),
                  ("trained on", o.get("trained_on") or
                   ("-" if o.get("kind") in ("reference", "classical") else "not recorded")),
                  ("spec", o.get("spec") or o.get("source") or "-"),
                  ("hash", o.get("hash") or "-"),
                  ("reproduce", reproduce_command(o, meta))]
        if o.get("spec") and o.get("source") and o["source"] != o["spec"]:
            fields.insert(3, ("source", o["source"]))
        dl = "".join(f"<dt>{_e(k)}</dt><dd><code>{_e(v)}</code></dd>" if k in
                     ("spec", "hash", "reproduce", "source") else
                     f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in fields)
        cls = "card added" if o.get("added") else "card"
        badge = '<span class="badge">new</span>' if o.get("added") else ""
        parts.append(f'<div class="{cls}" id="card-{_e(o["policy"])}"><h3>{_e(o["policy"])}'
                     f"{badge}</h3><dl>{dl}</dl></div>")
    return f'<div class="cards">{"".join(parts)}</div>'


def figures_html(out_dir: Path) -> str:
    """The PNG figures of ``out_dir`` inline (base64), :data:`FIGURES` first."""
    names = [n for n in FIGURES if (out_dir / n).is_file()]
    names += sorted(p.name for p in out_dir.glob("*.png")
                    if p.name not in names and p.name != "index.png")
    parts = []
    for n in names:
        data = base64.b64encode((out_dir / n).read_bytes()).decode("ascii")
        parts.append(f'<figure><img alt="{_e(n)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{_e(n)}</figcaption></figure>")
    return "".join(parts) or "<p>No figures in this output directory.</p>"


def render_page(result: dict[str, Any], out_dir: Path | None = None) -> str:
    """The page as a string; figures are read from ``out_dir`` (PNG files) when given."""
    meta = result["meta"]
    seeds = meta.get("seeds") or []
    seed_text = (f"{seeds[0]}-{seeds[-1]} ({len(seeds)})" if seeds else "-")
    added = [o["policy"] for o in result["overall"] if o.get("added")]
    note = ""
    if added:
        note = ('<p class="meta">Rows marked <span class="badge">new</span> '
                f'({_e(", ".join(added))})'
                " were evaluated now and ranked in the published table"
                f"{' of ' + _e(meta['published_from']) if meta.get('published_from') else ''}"
                ".</p>")
    wall = f", {meta['wall_s']:.0f} s" if _num(meta.get("wall_s")) is not None else ""
    body = f"""
<h1>ieds-gym leaderboard</h1>
<p class="meta">suite {_e(meta.get('suite_version', '-'))}, package
{_e(meta.get('package_version', '-'))}, <code>{_e(meta.get('env_id', '-'))}</code>; seeds
{_e(seed_text)}; {len(meta.get('entries', []))} entries; {_e(meta.get('machine', ''))}{_e(wall)}</p>
<p class="meta">Mean [95 % bootstrap CI] over seeds; metrics from the true electromagnetic
torque and the simulated forces, never from the reward. Click a column header to sort.</p>
{note}
<h2 id="ranking-h">Ranking: normalised score (0 = no compensation, 1 = QPMR+FFHC; -1 on an
entry where QPMR+FFHC is worse than none), IQM over all entries and seeds</h2>
{ranking_table(result)}
<h2>Bearing z-force AC RMS per group [N] (mean of shafts 1-3; IQM over the group's entries and
seeds; lower is better)</h2>
{bearing_table(result)}
<h2>Te peak-to-peak reduction vs no compensation [%], per entry</h2>
{reduction_table(result)}
<h2>Policies</h2>
{policy_cards(result)}
<h2>Figures</h2>
{figures_html(out_dir) if out_dir is not None else ''}
<h2>Per-entry tables</h2>
{entry_tables(result)}
"""
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>ieds-gym leaderboard {_e(meta.get('suite_version', ''))}</title>"
            f"<style>{_CSS}</style></head><body>{body}<script>{_JS}</script></body></html>\n")


def write_page(result: dict[str, Any], out_dir: str | Path) -> Path:
    """Write ``out_dir/index.html`` from a leaderboard result and the PNGs in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "index.html"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(render_page(result, out), encoding="utf-8")
    tmp.replace(path)  # a reader never sees half a page
    return path
