"""DataFrames as Markdown tables (the report's report.md and the terminal)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def markdown_table(df: pd.DataFrame) -> str:
    """`df` as a Markdown table: floats to 4 significant digits, a missing value (NaN, None) of
    any column empty, '|' in a cell shown as '/', newlines as spaces."""
    if df.empty:
        return "(empty)"
    shown = df.copy()
    for c in shown.columns:
        if shown[c].dtype.kind == "f":
            shown[c] = shown[c].map(lambda v: "" if not np.isfinite(v) else f"{v:.4g}")
    cols = list(shown.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in shown.itertuples(index=False):
        cells = ("" if pd.isna(v) else str(v).replace("|", "/").replace("\n", " ") for v in row)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
