"""Build a report from results (pure) and write it (the one place in `vebench.report` that
writes files).

OUT/index.html      one self-contained page: every figure (embedded), every table, provenance
OUT/report.md       the same tables in Markdown, the figures linked
OUT/*.png           the figures
OUT/*.csv           the tables (numbers unrounded)
OUT/.vebench-report the names of the files above, so that the next report written into OUT
                    removes those it does not write again (a figure whose data is gone must
                    not stay beside the page); files of anything else in OUT are left alone
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
from pathlib import Path

import pandas as pd

from vebench import results
from vebench.report import claims, coverage, data, figures, stats, timetable
from vebench.report.markdown import markdown_table


@dataclasses.dataclass
class Report:
    figures: dict[str, tuple[object, str]]  # name -> (Figure, caption)
    tables: dict[str, tuple[pd.DataFrame, str]]  # name -> (table as written to CSV, caption)
    missing: list[str]  # what could not be drawn, and why
    source: str


def summary_table(per_run: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration: runs by status, IQM final return and AUC with 95% CIs."""
    rows = []
    config = ["setting", "method_label", "agent", "expansion", "model", "particles", "horizon"]
    for key, g in runs.groupby(config):
        scored = per_run[per_run.run_id.isin(g.run_id)]
        final, auc = (stats.iqm_ci(scored[c].to_numpy(float)) for c in ("final", "auc"))
        rows.append(
            {
                **dict(zip(config, key, strict=True)),
                "runs": len(g),
                "diverged": int((g.status == "diverged").sum()),
                "failed": int((g.status == "failed").sum()),
                "seeds": ",".join(map(str, sorted(g.seed))),
                "final_iqm": final.value,
                "final_ci_low": final.lo,
                "final_ci_high": final.hi,
                "auc_iqm": auc.value,
                "auc_ci_low": auc.lo,
                "auc_ci_high": auc.hi,
            }
        )
    return pd.DataFrame(rows)


def provenance_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Runs grouped by where and how they were made: store, suite, scale, commit, versions,
    device, host CPU (`vebench.hostspeed.cpu_model`; runs from before it named the model record
    the machine type); with their seeds, statuses and time span."""
    keys = ["store", "suite", "scale", "git_commit", "versions", "device", "host_cpu"]
    rows = []
    for key, g in runs.fillna({"suite": "", "scale": "", "host_cpu": ""}).groupby(keys):
        rows.append(
            {
                **dict(zip(keys, key, strict=True)),
                "runs": len(g),
                "seeds": ",".join(map(str, sorted(set(g.seed)))),
                "status": ", ".join(f"{n} {s}" for s, n in g.status.value_counts().items()),
                "first_started": g.started_at.min(),
                "last_finished": g.finished_at.max(),
            }
        )
    return pd.DataFrame(rows)


# Why a figure is missing from a report, by figure.
MISSING_BECAUSE = {
    "horizon": "no method run at a horizon H > 0",
    "oracle_vs_learned": "no configuration run with both the oracle and the learned model at "
    "equal H",
    "gradients": "no gradient statistics recorded",
    "model_error": "no run with the learned model (suites model-accuracy, diminishing-horizon)",
    "target_variance": "no target-variance results (tv_* metrics; suite target-variance)",
    "discount_ablation": "no setting run at two or more discounts (suite discount-ablation)",
    "model_schedule_ablation": "no setting run on two or more model schedules (suite "
    "model-schedule)",
    "divergence": "no run diverged",
}


def build(res: data.Results, source: str) -> Report:
    """Every figure and table of the report of `res` (nothing is written)."""
    rep = Report({}, {}, list(res.damaged), source)
    if res.empty:
        rep.missing.append(
            f"{source} holds no runs: run `vebench run SUITE --scale SCALE --out {source}` first"
        )
        return rep
    reasons = MISSING_BECAUSE
    per_run = data.per_run(res)
    curves = data.metric_frame(res, "eval_return")

    def add(name: str, fig, caption: str, reason: str) -> None:
        if fig is None:
            rep.missing.append(f"{name}: {reason}")
        else:
            rep.figures[name] = (fig, caption)

    # The paper's main figure first: SAC (then the other agents), return against H, then the
    # learning curves behind it.
    for agent in sorted(res.runs.agent.unique(), key=lambda a: (a != "sac", a)):
        add(
            f"horizon_{agent}",
            figures.horizon_summary(per_run, agent),
            f"{agent.upper()}: final return and mean return over training against H "
            "(IQM, 95% bootstrap CI)",
            reasons["horizon"],
        )
        add(
            f"learning_curves_{agent}",
            figures.learning_curves(curves, agent),
            f"{agent.upper()} learning curves by method and horizon",
            reasons["horizon"],
        )
        if (res.runs[res.runs.agent == agent].particles > 1).any():
            add(
                f"learning_curves_{agent}_particles",
                figures.learning_curves(curves, agent, many_particles=True),
                f"{agent.upper()} learning curves with P > 1 particles",
                reasons["horizon"],
            )
    add(
        "divergence",
        figures.divergence_rates(res.runs),
        "share of runs per configuration "
        "that diverged and stopped, against H (scored by the diverged-run rule: the return of "
        "the policy each stopped with, held to the end of the budget)",
        reasons["divergence"],
    )
    add(
        "oracle_vs_learned",
        figures.oracle_vs_learned(per_run),
        "oracle minus learned model at equal H",
        reasons["oracle_vs_learned"],
    )
    grads = {m: data.metric_frame(res, m) for m in figures.GRADIENT_METRICS}
    drawn = False
    for setting in data.in_paper_order(res.runs.setting.unique()):
        for agent in sorted(res.runs.agent.unique(), key=lambda a: (a != "sac", a)):
            fig = figures.gradients(grads, setting, agent)
            if fig is not None:
                drawn = True
                safe = "".join(ch if ch.isalnum() else "_" for ch in setting).strip("_")
                rep.figures[f"gradients_{agent}_{safe}"] = (
                    fig,
                    f"{agent.upper()} critic and actor gradient statistics on {setting}",
                )
    if not drawn:
        rep.missing.append(f"gradients: {reasons['gradients']}")
    errors = {m: data.metric_frame(res, m) for m, _ in figures.MODEL_METRICS}
    add(
        "model_error",
        figures.model_errors(errors),
        "how wrong the learned model is: one-step and H-step prediction error along training, by H",
        reasons["model_error"],
    )
    tv = data.target_variance_frame(res.metrics, res.runs)
    add(
        "target_variance",
        figures.target_variance(tv, curves),
        "targets along training: return, Wasserstein distance to Monte-Carlo returns, target "
        "mean and variance by H",
        reasons["target_variance"],
    )
    add(
        "discount_ablation",
        figures.ablation(per_run, "discount"),
        "discount ablation: final return against H by discount",
        reasons["discount_ablation"],
    )
    add(
        "model_schedule_ablation",
        figures.ablation(per_run, "model_schedule"),
        "model-schedule ablation: final return against H by the learned model's schedule",
        reasons["model_schedule_ablation"],
    )

    cells = claims.all_cells(per_run, res.metrics, res.timings)
    rep.tables["claims"] = (
        claims.table(cells),
        "the paper's conclusions, tested on these results, on the final return and on the mean "
        "return over training: one pooled test per claim (each cell's contrast over its "
        "setting's return scale, averaged, seed by seed; 95% interval of Yuen's test for "
        "dependent trimmed means over the common seeds; margin "
        f"{claims.MARGIN:.0%} of the return scale), n = the fewest seeds a cell's "
        "configurations have in common, cells counted when they hold on their own after "
        "Holm's correction "
        f"(cells of a configuration with fewer than {claims.MIN_SEEDS} seeds so far are left "
        "out, and counted apart), "
        "seeds_for_power = the seeds per configuration the pooled test would need to decide "
        f"with {stats.POWER:.0%} power were the observed effect and spreads the truth (a "
        "projection for planning, not a result) (vebench/report/claims/)",
    )
    rep.tables["claims_cells"] = (
        claims.cells_table(cells),
        "every comparison behind the claims table",
    )
    rep.tables["summary"] = (
        summary_table(per_run, res.runs),
        "per configuration: IQM and 95% "
        "bootstrap CI over seeds of the final return and of the mean "
        "return over training (AUC)",
    )
    times = timetable.with_paper(timetable.measured(per_run))
    rep.tables["time_table"] = (times, timetable.NOTE + timetable.PAPER_NOTE)
    if not res.timings.empty:
        timed = timetable.timed(res.timings)
        rep.tables["time_table_timed"] = (
            timetable.with_paper(timed),
            timetable.TIMED_NOTE + timetable.PAPER_NOTE,
        )
        check = timetable.timing_check(timed, timetable.measured(per_run))
        if not check.empty:
            rep.tables["timing_check"] = (check, timetable.CHECK_NOTE)
    rep.tables["provenance"] = (provenance_table(res.runs), "where every run comes from")
    plan, notes = coverage.coverage(res.runs, res.timings)
    rep.missing.extend(notes)
    if not plan.empty:
        rep.tables["coverage"] = (
            plan,
            "how much of each suite's plan these results hold, per environment: seed groups "
            "and runs recorded (complete or diverged) of the plan's, hours_done, the training "
            "hours of the recorded runs, the groups still to run, a partly recorded one with "
            "the seeds it lacks (`vebench run SUITE --scale SCALE --out DIR` trains them, a "
            "group's seeds together in one program, or with `--seeds-apart` a seed at a "
            "time), and est_hours, the group hours they would take: for a partly recorded "
            "group whose recorded seeds were each trained alone, their programs' mean wall "
            "per seed left; for the `timed` groups their estimated training "
            "time measured by `vebench time` (time_table_timed) times their method's median "
            "ratio of recorded wall to measurement where two or more of its groups have both "
            "(the level of the recorded runs, the shape in H of the measurement), for the "
            "others a line in H "
            "through the walls of the same method's recorded groups (on the devices and load "
            "these ran on), for all but the `unestimated` groups (none of these applies)",
        )
    failed = res.runs[res.runs.status == "failed"]
    for _, row in failed.iterrows():
        first = str(row.get("error", "")).splitlines()[0] if row.get("error") else "?"
        rep.missing.append(
            f"run {row.run_id} ({row.method_label} H={row.horizon} seed {row.seed}) failed: {first}"
        )
    return rep


WIDE_TABLES = ("time_table", "time_table_timed")


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return buffer.getvalue()


# Significant digits of a table's floats. The last digits of a sum or a matrix product depend
# on the CPU's vector kernels (BLAS on AVX2 or AVX-512), so the same results regenerated on
# another machine would otherwise differ in the 16th digit.
TABLE_DIGITS = 10


def write_table(table: pd.DataFrame, path: Path) -> None:
    """One table as CSV, floats to `TABLE_DIGITS` significant digits (`vebench time-table
    --csv`)."""
    results.atomic_write(Path(path), table.to_csv(index=False, float_format=f"%.{TABLE_DIGITS}g"))


# The page checks itself once loaded: every figure decoded, nothing wider than the window
# (wide tables scroll inside their own box). A browser test reads the result from
# <body data-selfcheck="...">, as does anyone with the developer tools open.
SELF_CHECK = """
<script>
window.addEventListener("load", function () {
  var images = Array.from(document.images);
  var broken = images.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });
  var width = document.documentElement.clientWidth;
  var wide = Array.from(document.body.children).filter(function (e) {
    return e.getBoundingClientRect().right > width + 1;
  });
  document.body.dataset.selfcheck = JSON.stringify({
    images: images.length, broken: broken.map(function (i) { return i.alt; }),
    overflowing: wide.map(function (e) { return e.tagName + (e.id ? "#" + e.id : ""); }),
    page_width: document.documentElement.scrollWidth, window_width: width});
});
</script>
"""
STYLE = (
    "body{font-family:sans-serif;margin:2em;max-width:100%}"
    "table{border-collapse:collapse;font-size:12px}"
    "td,th{border:1px solid #ccc;padding:2px 6px;vertical-align:top;max-width:40em;"
    "overflow-wrap:anywhere}"
    ".table{overflow-x:auto;max-width:100%}img{max-width:100%;height:auto}"
)


MANIFEST = ".vebench-report"


def _previous_files(out: Path) -> set[str]:
    """The files the report last written into `out` wrote (none if it has no manifest)."""
    try:
        names = (out / MANIFEST).read_text().split("\n")
    except (OSError, UnicodeDecodeError):
        return set()
    return {n for n in names if n and "/" not in n and n != MANIFEST}


def write(rep: Report, out: Path) -> Path:
    """Write `rep` into `out` (files of an earlier report there are replaced); returns the
    path of index.html. The page reads in the order a person asks: the claims, what is
    missing and how much of each suite's plan is run, the figures (the paper's layout: method
    rows by environment columns), then the tables behind them and the provenance."""
    out = Path(out)
    pngs = {name: _png(fig) for name, (fig, _) in rep.figures.items()}
    md = ["# vebench report", f"results: `{rep.source}`", ""]
    body = [f"<h1>vebench report</h1><p>results: <code>{html.escape(rep.source)}</code></p>"]

    written = {"report.md", "index.html"}

    def table_section(name: str) -> None:
        df, caption = rep.tables[name]
        write_table(df, out / f"{name}.csv")
        written.add(f"{name}.csv")
        shown = (
            timetable.wide(df, compare_paper=True) if name in WIDE_TABLES and not df.empty else df
        )  # the time tables are shown as the paper's (H columns), kept long in CSV
        md.extend([f"## {name}", caption, "", markdown_table(shown), ""])
        body.append(
            f"<h2 id='{name}'>{name}</h2><p>{html.escape(caption)}</p><div class='table'>"
            + shown.to_html(index=False, na_rep="", float_format=lambda v: f"{v:.4g}")
            + "</div>"
        )

    if "claims" in rep.tables:
        table_section("claims")
    if rep.missing:
        md += ["## Missing", *[f"- {m}" for m in rep.missing], ""]
        body.append(
            "<h2 id='missing'>Missing</h2><ul>"
            + "".join(f"<li>{html.escape(m)}</li>" for m in rep.missing)
            + "</ul>"
        )
    if "coverage" in rep.tables:
        table_section("coverage")
    for name, (_, caption) in rep.figures.items():
        results.atomic_write(out / f"{name}.png", pngs[name])
        written.add(f"{name}.png")
        md += [f"## {name}", caption, "", f"![{name}]({name}.png)", ""]
        encoded = base64.b64encode(pngs[name]).decode()
        body.append(
            f"<h2 id='{name}'>{name}</h2><p>{html.escape(caption)}</p>"
            f'<img alt="{name}" src="data:image/png;base64,{encoded}">'
        )
    for name in ["summary", *WIDE_TABLES, "timing_check", "claims_cells", "provenance"]:
        if name in rep.tables:
            table_section(name)
    results.atomic_write(out / "report.md", "\n".join(md) + "\n")
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>vebench report</title>"
        "<meta name='viewport' content='width=device-width'>"
        f"<style>{STYLE}</style></head><body>" + "".join(body) + SELF_CHECK + "</body></html>"
    )
    results.atomic_write(out / "index.html", page)
    stale = _previous_files(out) - written
    results.atomic_write(out / MANIFEST, "".join(f"{n}\n" for n in sorted(written)))
    for name in sorted(stale):
        (out / name).unlink(missing_ok=True)
    return out / "index.html"
