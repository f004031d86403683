"""Reports: the paper's figures and tables from a results directory.

data.py       load the runs and metrics of every store under DIR; per-run summaries
stats.py      interquartile mean, bootstrap intervals, t intervals of IQM contrasts (over common
              seeds, and of independent samples), Holm's correction, area under the curve
claims/       the paper's conclusions, tested on the data (one pooled verdict each): cells.py (a
              cell's test, the pooled test), returns.py (claims 1-6), diagnostics.py (claims
              7-10), verdicts.py (each claim's verdict, the tables)
figures.py    matplotlib figures, each a function of DataFrames
timetable.py  the computation-time table (measured, and beside the paper's A100 figures)
markdown.py   DataFrames as Markdown tables
write.py      the one place that writes files: PNGs, CSV / Markdown tables, the HTML page
"""
