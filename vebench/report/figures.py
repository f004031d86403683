"""The report's figures, each a function of DataFrames that returns a matplotlib Figure (or
None when the data hold nothing to draw). Nothing here writes files (see `write.py`).

Curves are the mean and standard deviation over the seeds of a configuration whose runs did not
diverge; each diverged run is drawn on its own as a dashed line ending in an x, labelled
"diverged", so it is visible and never averaged in. Lines are labelled "H=5 (n=3)" and so on;
horizons share one sequential colour scale (viridis) across a figure.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from vebench.report import stats
from vebench.report.data import (
    ABLATED_FIELDS,
    EXPANSION_SHORT,
    METHOD_ROWS,
    ROW_LABEL,
    h0_sources,
    in_paper_order,
)

PANEL = (3.4, 2.5)  # inches per panel
MAIN_FIGURE_WIDTH = 7.0  # inches: the README shows the horizon figure, one column per environment
GRADIENT_METRICS = ("critic_grad_mean", "critic_grad_std", "actor_grad_mean", "actor_grad_std")
MODEL_METRICS = (
    ("model_error", "one-step error (held out)"),
    ("model_error_h", "H-step error vs the oracle"),
)
TV_PANELS = (
    ("eval_return", "evaluation return"),
    ("wasserstein", "Wasserstein distance"),
    ("target_mean", "target mean"),
    ("target_var", "target variance"),
)


def _grid(rows: int, cols: int, title: str, min_width: float = 0.0):
    # A bare Figure (no pyplot): drawing needs no backend and sets no global state.
    width = max(PANEL[0] * cols, min_width)
    fig = Figure(figsize=(width, PANEL[1] * rows + 0.6))
    axes = fig.subplots(rows, cols, squeeze=False)
    _title(fig, title)
    return fig, axes


def _title(fig, title: str) -> None:
    fig.suptitle(textwrap.fill(title, width=int(fig.get_figwidth() * 13)), fontsize=9)


def _decorate(
    ax, title_lines: list[str], xlabel: str, ylabel: str | None = None, empty: str = "no runs"
) -> None:
    """Title (each line wrapped to the panel's width), axis labels, small ticks, and a legend,
    or `empty` on a panel with nothing drawn (by default 'no runs': a method not run there)."""
    ax.set_title("\n".join(textwrap.fill(line, 44) for line in title_lines), fontsize=7)
    ax.set_xlabel(xlabel, fontsize=7)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(which="both", labelsize=6)
    if ax.lines:
        ax.legend(fontsize=5)
    else:
        ax.text(
            0.5,
            0.5,
            empty,
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=8,
            color="grey",
        )


def _colours(horizons) -> dict[int, tuple]:
    horizons = sorted(set(int(h) for h in horizons))
    cmap = matplotlib.colormaps["viridis"]
    span = max(len(horizons) - 1, 1)
    return {h: cmap(0.9 * i / span) for i, h in enumerate(horizons)}


def _series(ax, frame: pd.DataFrame, label: str, colour) -> None:
    """Mean +- std over the non-diverged runs of `frame` (run_id, env_step, value, status) and
    each diverged run on its own."""
    ok = frame[frame.status != "diverged"]
    if not ok.empty:
        g = ok.groupby("env_step").value
        mean, std = g.mean(), g.std(ddof=0)
        n = ok.run_id.nunique()
        ax.plot(mean.index, mean.to_numpy(), color=colour, label=f"{label} (n={n})", lw=1.5)
        ax.fill_between(
            mean.index,
            (mean - std).to_numpy(),
            (mean + std).to_numpy(),
            color=colour,
            alpha=0.2,
            lw=0,
        )
    for _, run in frame[frame.status == "diverged"].groupby("run_id"):
        ax.plot(run.env_step, run.value, color=colour, ls="--", lw=0.8, label=f"{label} diverged")
        ax.plot(run.env_step.iloc[-1], run.value.iloc[-1], "x", color=colour)


def _method_frames(
    frame: pd.DataFrame, setting: str | None, agent: str, exp: str, model: str, particles: int
) -> dict[int, pd.DataFrame]:
    """H -> the rows of that method (in `setting`; None: all of `frame`), the H = 0 point from
    `data.h0_sources`."""
    c = frame[(frame.agent == agent) & (frame.particles == particles)]
    if setting is not None:
        c = c[c.setting == setting]
    own = c[(c.expansion == exp) & (c.model == model) & (c.horizon > 0)]
    frames = {int(h): g for h, g in own.groupby("horizon")}
    for e, m in h0_sources(exp, model):
        h0 = c[(c.expansion == e) & (c.model == m) & (c.horizon == 0)]
        if not h0.empty:
            frames[0] = h0
            break
    return dict(sorted(frames.items()))


def _rows(curves: pd.DataFrame, agent: str, many_particles: bool) -> list[tuple[str, str, int]]:
    """(expansion, model, particles) rows present for `agent`, in the paper's order."""
    c = curves[(curves.agent == agent) & (curves.expansion != "none")]
    c = c[c.particles > 1] if many_particles else c[c.particles == 1]
    present = set(zip(c.expansion, c.model, c.particles, strict=True))
    return [
        (e, m, p)
        for e, m, _ in METHOD_ROWS
        for p in sorted({p for *_, p in present})
        if (e, m, p) in present
    ]


def _settings_with_rows(frame: pd.DataFrame, agent: str, many_particles: bool) -> list[str]:
    """The settings in which `agent` has a method row (more than its plain H = 0 run)."""
    return in_paper_order(
        setting
        for setting, g in frame[frame.agent == agent].groupby("setting")
        if _rows(g, agent, many_particles)
    )


def learning_curves(curves: pd.DataFrame, agent: str, many_particles: bool = False):
    """Evaluation return against real environment steps: one row per method (CE oracle, CE
    learned, Retrace, AE oracle, AE learned; with P > 1 when `many_particles`), one column per
    setting, one line per H; a method not run at H > 0 in a setting has an empty panel there
    that says so. curves: `data.metric_frame(res, 'eval_return')`."""
    rows = _rows(curves, agent, many_particles)
    if not rows:
        return None
    settings = _settings_with_rows(curves, agent, many_particles)
    colours = _colours(curves.horizon)
    kind = "particles" if many_particles else "one particle"
    fig, axes = _grid(
        len(rows),
        len(settings),
        f"{agent.upper()} learning curves ({kind}): mean and std over seeds",
    )
    for i, (exp, model, p) in enumerate(rows):
        name = f"{agent.upper()} {ROW_LABEL[(exp, model)]}" + (f" P={p}" if p > 1 else "")
        for j, setting in enumerate(settings):
            ax = axes[i, j]
            frames = _method_frames(curves, setting, agent, exp, model, p)
            if not any(h > 0 for h in frames):  # its H = 0 curve is in the other rows' panels
                ax.set_axis_off()
                ax.text(
                    0.5,
                    0.5,
                    f"{name}\n{setting}\nnot run at H > 0",
                    ha="center",
                    va="center",
                    fontsize=7,
                    transform=ax.transAxes,
                )
                continue
            for h, frame in frames.items():
                _series(ax, frame, f"H={h}", colours[h])
            _decorate(ax, [name, setting], "environment steps", "return")
    fig.tight_layout()
    return fig


def _horizon_estimates(
    summary: pd.DataFrame, setting: str | None, agent: str, exp: str, model: str, p: int, score: str
) -> pd.DataFrame:
    """Per H of a method: the IQM of `score` over seeds with its interval (`_method_frames`)."""
    frames = _method_frames(summary, setting, agent, exp, model, p)
    rows = [
        {"horizon": h, "estimate": stats.iqm_ci(f[score].to_numpy(float))}
        for h, f in frames.items()
    ]
    return pd.DataFrame(rows)


@dataclass
class Drawn:
    """What `_errorbar` drew that a figure's title must explain."""

    hollow: int = 0  # points of fewer seeds than their study's other configurations
    dotted: int = 0  # joins across horizons of the panel this line was not run at

    def __iadd__(self, other: Drawn) -> Drawn:
        self.hollow += other.hollow
        self.dotted += other.dotted
        return self

    def retitle(self, fig, title: str) -> None:
        """Give `fig` the title `title` with the notes appended, when there are any."""
        if self.notes():
            _title(fig, title + self.notes())

    def notes(self) -> str:
        """The title's explanation of hollow points and dotted joins, '' when there are none."""
        return (
            "; hollow: fewer seeds so far than the setting's other configurations"
            if self.hollow
            else ""
        ) + ("; dotted: across horizons not run yet for that line" if self.dotted else "")


def _errorbar(ax, xs, estimates, label, full_n: int = 0, grid=(), **style) -> Drawn:
    """Points with their intervals, in order of x; a point of fewer than `full_n` seeds (a
    configuration not yet run on all the seeds of its study) is drawn hollow. Consecutive
    points are joined by a solid line, or a dotted one where `grid` (the horizons run for any
    line of the panel) holds horizons between them: a straight line there would read as
    measured."""
    order = np.argsort(np.asarray(xs))
    estimates = list(estimates)
    xs, estimates = np.asarray(xs)[order], [estimates[i] for i in order]
    values = np.array([e.value for e in estimates])
    lo = np.array([e.value - e.lo if e.has_interval else 0.0 for e in estimates])
    hi = np.array([e.hi - e.value if e.has_interval else 0.0 for e in estimates])
    bars = ax.errorbar(
        xs, values, yerr=[lo, hi], label=label, capsize=2, marker="o", ms=3, ls="none", **style
    )
    color = bars.lines[0].get_color()
    grid = np.asarray(grid)
    drawn = Drawn()
    for i in range(len(xs) - 1):
        skips = bool(((grid > xs[i]) & (grid < xs[i + 1])).any())
        drawn.dotted += skips
        ax.plot(xs[i : i + 2], values[i : i + 2], color=color, lw=1.5, ls=":" if skips else "-")
    partial = np.array([e.n < full_n for e in estimates], bool)
    if partial.any():
        ax.plot(xs[partial], values[partial], "o", ms=3, mfc="white", mec=color, zorder=3)
    drawn.hollow = int(partial.sum())
    return drawn


# field -> (its values in a title, the figure's name) of each ablation figure.
ABLATION_FIGURE = {
    "discount": ("discounts", "discount-ablation"),
    "model_schedule": ("model schedules", "model-schedule-ablation"),
}


def _ablated(summary: pd.DataFrame, field: str) -> set[tuple]:
    """(setting_but_<field>, agent, expansion, model, particles) of the methods run at H > 0
    at two or more values of `field` (a `data.ABLATED_FIELDS` name): the panels of
    `ablation(summary, field)`."""
    out = set()
    for base, g in summary.groupby(f"setting_but_{field}"):
        at_h = g[g.horizon > 0].groupby(["agent", "expansion", "model", "particles"])
        values = at_h[field].nunique()
        out |= {(base, *key) for key in values[values >= 2].index}
    return out


def _drawn_by_ablation(summary: pd.DataFrame, agent: str, field: str) -> set[str]:
    """The settings of `agent` that differ from their environment's main setting (the one of
    most runs among those equal but for `field`) only by `field`, and whose every method run at
    H > 0 the ablation figure of `field` draws."""
    ablated = _ablated(summary, field)
    s = summary[summary.agent == agent]
    out = set()
    for base, g in s.groupby(f"setting_but_{field}"):
        main = g.setting.value_counts().idxmax()
        for setting, gs in g[g.setting != main].groupby("setting"):
            methods = gs[gs.horizon > 0][["expansion", "model", "particles"]].drop_duplicates()
            if all((base, agent, *m) in ablated for m in methods.itertuples(index=False)):
                out.add(setting)
    return out


def horizon_summary(summary: pd.DataFrame, agent: str):
    """Final return (top row) and area under the learning curve (bottom row) against H: IQM
    over seeds with its 95% bootstrap interval, one line per method, one column per setting;
    settings that are the main setting at another discount or model schedule, drawn by
    `ablation`, are left to it (the title says so). summary: `data.per_run` rows."""
    s = summary[summary.agent == agent]
    rows = _rows(s, agent, False) + _rows(s, agent, True)
    if not rows:
        return None
    with_rows = set(_settings_with_rows(s, agent, False)) | set(_settings_with_rows(s, agent, True))
    title = f"{agent.upper()}: return against horizon (IQM, 95% bootstrap CI over seeds)"
    settings = with_rows
    for field in ABLATED_FIELDS:
        elsewhere = settings & _drawn_by_ablation(summary, agent, field)
        settings = settings - elsewhere
        if elsewhere:
            values, figure = ABLATION_FIGURE[field]
            title += f"; other {values} ({len(elsewhere)}): see the {figure} figure"
    settings = in_paper_order(settings)
    fig, axes = _grid(2, len(settings), title, min_width=MAIN_FIGURE_WIDTH)
    cmap = matplotlib.colormaps["tab10"]
    # A setting's seeds per configuration: the most any of its configurations has so far.
    configs = s.groupby(["setting", "expansion", "model", "particles", "horizon"]).size()
    full_n = configs.groupby(level="setting").max()
    grids = s.groupby("setting").horizon.unique()  # the horizons run in each setting
    drawn = Drawn()
    for i, (score, name) in enumerate(
        (("final", "final return"), ("auc", "mean return over training"))
    ):
        for j, setting in enumerate(settings):
            ax = axes[i, j]
            for k, (exp, model, p) in enumerate(rows):
                est = _horizon_estimates(s, setting, agent, exp, model, p, score)
                if est.empty or (est.horizon > 0).sum() == 0:
                    continue
                label = ROW_LABEL[(exp, model)] + (f" P={p}" if p > 1 else "")
                drawn += _errorbar(
                    ax,
                    est.horizon,
                    est.estimate,
                    label,
                    full_n=full_n[setting],
                    grid=grids[setting],
                    color=cmap(k % 10),
                )
            _decorate(ax, [setting], "horizon H", name)
    drawn.retitle(fig, title)
    fig.tight_layout()
    return fig


def oracle_vs_learned(summary: pd.DataFrame):
    """IQM final return of the oracle minus the learned model at equal H, with its 95% bootstrap
    interval, for CE and AE of each agent; one column per setting."""
    lines = []
    for (setting, agent, exp, p), g in summary[summary.expansion.isin(["critic", "actor"])].groupby(
        ["setting", "agent", "expansion", "particles"]
    ):
        for h, gh in g.groupby("horizon"):
            o, l_ = gh[gh.model == "oracle"].final, gh[gh.model == "learned"].final
            if len(o) and len(l_):
                line = f"{agent.upper()} {EXPANSION_SHORT[exp]}" + (f" P={p}" if p > 1 else "")
                lines.append(
                    {
                        "setting": setting,
                        "line": line,
                        "horizon": h,
                        "estimate": stats.iqm_difference(o, l_),
                    }
                )
    if not lines:
        return None
    df = pd.DataFrame(lines)
    settings = in_paper_order(df.setting.unique())
    title = "oracle minus learned model, final return at equal H (IQM difference, 95% bootstrap CI)"
    fig, axes = _grid(1, len(settings), title)
    drawn = Drawn()
    for j, setting in enumerate(settings):
        ax = axes[0, j]
        panel = df[df.setting == setting]
        for k, (line, g) in enumerate(panel.groupby("line")):
            drawn += _errorbar(
                ax,
                g.horizon,
                g.estimate,
                line,
                grid=panel.horizon.unique(),
                color=matplotlib.colormaps["tab10"](k % 10),
            )
        _decorate(ax, [setting], "horizon H", "oracle - learned")
        ax.axhline(0.0, color="grey", lw=0.8)
    drawn.retitle(fig, title)
    fig.tight_layout()
    return fig


def divergence_rates(runs: pd.DataFrame):
    """The share of runs that diverged against H, one line per method row (agent and
    expansion), one column per setting, labelled with the runs per point. runs: `Results.runs`
    (status 'failed' runs are left out: they did not train). None when no run diverged."""
    trained = runs[runs.status.isin(["complete", "diverged"]) & (runs.expansion != "none")]
    if trained.empty or not (trained.status == "diverged").any():
        return None
    settings = in_paper_order(trained.setting.unique())
    fig, axes = _grid(1, len(settings), "runs that diverged (and stopped), by horizon")
    for j, setting in enumerate(settings):
        ax = axes[0, j]
        lines = trained[trained.setting == setting].groupby(
            ["agent", "expansion", "model", "particles"]
        )
        for k, ((agent, exp, model, p), g) in enumerate(lines):
            rate = g.groupby("horizon").status.agg(lambda s: (s == "diverged").mean())
            n = g.groupby("horizon").size()
            label = f"{agent.upper()} {ROW_LABEL[(exp, model)]}" + (f" P={p}" if p > 1 else "")
            ax.plot(
                rate.index,
                rate.to_numpy(),
                marker="o",
                label=f"{label} (n={n.max()})",
                color=matplotlib.colormaps["tab10"](k % 10),
            )
        _decorate(ax, [setting], "horizon H", "share diverged")
        ax.set_ylim(-0.05, 1.05)
    fig.tight_layout()
    return fig


def gradients(frames: dict[str, pd.DataFrame], setting: str, agent: str):
    """Critic and actor gradient mean and std along training (rows), one column per method
    row, one line per H. frames: metric name -> `data.metric_frame` of that metric."""
    base = frames[GRADIENT_METRICS[0]]
    base = base[(base.setting == setting) & (base.agent == agent)]
    rows = _rows(base, agent, False) + _rows(base, agent, True)
    if not rows:
        return None
    colours = _colours(base.horizon)
    fig, axes = _grid(
        len(GRADIENT_METRICS),
        len(rows),
        f"{agent.upper()} gradient statistics on {setting}: mean and std over seeds",
    )
    for i, metric in enumerate(GRADIENT_METRICS):
        for j, (exp, model, p) in enumerate(rows):
            ax = axes[i, j]
            for h, frame in _method_frames(frames[metric], setting, agent, exp, model, p).items():
                _series(ax, frame, f"H={h}", colours[h])
            _decorate(
                ax,
                [f"{ROW_LABEL[(exp, model)]}" + (f" P={p}" if p > 1 else "")],
                "environment steps",
                metric.replace("_", " "),
            )
    fig.tight_layout()
    return fig


def model_errors(frames: dict[str, pd.DataFrame]):
    """How wrong the learned model is along training: its held-out one-step error and its
    H-step open-loop error against the oracle (rows), one column per setting and learned-model
    method, one line per H. frames: metric name -> `data.metric_frame` of that metric."""
    base = frames["model_error"]
    base = base[(base.model == "learned") & base.value.notna()]
    found = set(zip(base.setting, base.agent, base.expansion, base.particles, strict=True))
    order = {s: i for i, s in enumerate(in_paper_order({s for s, *_ in found}))}
    columns = sorted(found, key=lambda c: (order[c[0]], *c[1:]))
    if not columns:
        return None
    # A column run only at H = 0 has no H-step rollout to compare with the oracle.
    ran = base.groupby(["setting", "agent", "expansion", "particles"]).horizon.agg(set)
    colours = _colours(base.horizon)
    fig, axes = _grid(
        len(MODEL_METRICS),
        len(columns),
        "learned model error along training "
        "(mean squared error of the next observation; mean and std over seeds)",
    )
    for i, (metric, name) in enumerate(MODEL_METRICS):
        f = frames[metric]
        for j, (setting, agent, exp, p) in enumerate(columns):
            ax = axes[i, j]
            g = f[
                (f.setting == setting)
                & (f.agent == agent)
                & (f.expansion == exp)
                & (f.model == "learned")
                & (f.particles == p)
                & f.value.notna()
            ]
            for h, frame in g.groupby("horizon"):
                _series(ax, frame, f"H={h}", colours[h])
            if ax.lines:
                ax.set_yscale("log")
            _decorate(
                ax,
                [
                    f"{agent.upper()} {ROW_LABEL[(exp, 'learned')]}" + (f" P={p}" if p > 1 else ""),
                    setting,
                ],
                "environment steps",
                name,
                empty="only H = 0 so far: no rollout"
                if ran[(setting, agent, exp, p)] == {0}
                else "no runs",
            )
    fig.tight_layout()
    return fig


def target_variance(tv: pd.DataFrame, returns: pd.DataFrame):
    """The appendix figure: per checkpoint, evaluation return, Wasserstein distance between the
    H-step target particles and Monte-Carlo returns, target mean and target variance, one line
    per H; one row per setting. tv: `data.target_variance_frame`; returns: `metric_frame` of
    eval_return for the same runs."""
    if tv.empty:
        return None
    settings = in_paper_order(tv.setting.unique())
    colours = _colours(tv.h)
    fig, axes = _grid(
        len(settings),
        len(TV_PANELS),
        "target variance along SAC training (oracle rollouts; mean and std over seeds)",
    )
    for i, setting in enumerate(settings):
        for j, (kind, name) in enumerate(TV_PANELS):
            ax = axes[i, j]
            if kind == "eval_return":
                r = returns[returns.run_id.isin(tv[tv.setting == setting].run_id)]
                _series(ax, r, "SAC", "black")
            else:
                g = tv[(tv.setting == setting) & (tv.kind == kind)]
                for h, frame in g.groupby("h"):
                    _series(ax, frame, f"H={h}", colours[h])
                if kind != "target_mean" and len(ax.lines):
                    ax.set_yscale("log")
            _decorate(ax, [name, setting], "environment steps")
    fig.tight_layout()
    return fig


def ablation(summary: pd.DataFrame, field: str):
    """Final return (IQM, 95% CI) against H, one line per value of `field` (a
    `data.ABLATED_FIELDS` name: the discount, the model schedule), one panel per setting and
    method that was run at H > 0 at several values (a method of the setting's main grid run at
    one value only has no panel, though its H = 0 runs are shared). None without such a method."""
    panels = []
    ablated = _ablated(summary, field)
    for base, g in summary.groupby(f"setting_but_{field}"):
        for agent in sorted(g.agent.unique()):
            panels += [
                (g, agent, exp, model, p)
                for exp, model, p in _rows(g, agent, False)
                if (base, agent, exp, model, p) in ablated
            ]
    if not panels:
        return None
    title = (
        f"{ABLATION_FIGURE[field][1].replace('-', ' ')}: final return against H (IQM, 95% "
        "bootstrap CI)"
    )
    fig, axes = _grid(1, len(panels), title)
    drawn = Drawn()
    for j, (g, agent, exp, model, p) in enumerate(panels):
        ax = axes[0, j]
        values = sorted(g[field].unique())
        cmap = matplotlib.colormaps["plasma"]
        estimates = {
            v: _horizon_estimates(g[g[field] == v], None, agent, exp, model, p, "final")
            for v in values
        }
        grid = np.unique(np.concatenate([e.horizon.to_numpy() for e in estimates.values()]))
        for k, (v, est) in enumerate(estimates.items()):
            if not est.empty:
                drawn += _errorbar(
                    ax,
                    est.horizon,
                    est.estimate,
                    f"{field}={v}",
                    grid=grid,
                    color=cmap(0.85 * k / max(len(values) - 1, 1)),
                )
        _decorate(
            ax,
            [f"{agent.upper()} {ROW_LABEL[(exp, model)]}", g.env.iloc[0]],
            "horizon H",
            "final return",
        )
    drawn.retitle(fig, title)
    fig.tight_layout()
    return fig
