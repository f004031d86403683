"""The committed report (reports/cpu/) is what `vebench report` makes from the committed results
(results/cpu/): the same tables, the same figures, the same claims. Regenerate it with
`vebench report results/cpu --out reports/cpu` whenever results are added."""

import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
STORE, REPORT = Path("results") / "cpu", Path("reports") / "cpu"
TABLES = (
    "claims.csv",
    "claims_cells.csv",
    "summary.csv",
    "time_table.csv",
    "provenance.csv",
    "coverage.csv",
)
VEBENCH = Path(sys.executable).parent / "vebench"


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    done = subprocess.run(
        [str(VEBENCH), "report", str(STORE), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_the_committed_store_passes_its_own_check():
    done = subprocess.run(
        [str(VEBENCH), "verify", str(STORE)], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.parametrize("table", TABLES)
def test_committed_tables_equal_the_regenerated_ones(regenerated, table):
    committed = pd.read_csv(ROOT / REPORT / table, dtype=str, keep_default_na=False)
    fresh = pd.read_csv(regenerated / table, dtype=str, keep_default_na=False)
    assert len(committed) > 0
    assert_same_table(committed, fresh)


def assert_same_table(committed: pd.DataFrame, fresh: pd.DataFrame) -> None:
    """Cell for cell the same text, except numbers that differ by the rounding of their last
    digit (another CPU's vector kernels: `vebench.report.write.TABLE_DIGITS`)."""
    assert list(committed.columns) == list(fresh.columns)
    assert committed.shape == fresh.shape, (committed.shape, fresh.shape)
    differ = []
    for column in committed.columns:
        for row, (a, b) in enumerate(zip(committed[column], fresh[column], strict=True)):
            if a != b and not _same_number(a, b):
                differ.append(f"row {row} {column}: committed {a!r}, regenerated {b!r}")
    assert not differ, "\n".join(differ[:20])


def _same_number(a: str, b: str) -> bool:
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return math.isclose(x, y, rel_tol=1e-8, abs_tol=1e-12)


def test_table_comparison_allows_last_digit_rounding_and_nothing_else():
    base = pd.DataFrame({"estimate": ["-33.45947917", "0.5"], "verdict": ["supported", "x"]})
    rounded = base.assign(estimate=["-33.45947916", "0.5"])
    assert_same_table(base, rounded)
    for changed in (
        base.assign(estimate=["-33.4594", "0.5"]),
        base.assign(verdict=["inconclusive", "x"]),
        base.iloc[:1],
    ):
        with pytest.raises(AssertionError):
            assert_same_table(base, changed)


def test_committed_figures_and_markdown_are_the_regenerated_ones(regenerated):
    committed = sorted(p.name for p in (ROOT / REPORT).glob("*.png"))
    assert committed and committed == sorted(p.name for p in regenerated.glob("*.png"))
    assert (ROOT / REPORT / "report.md").read_text() == (regenerated / "report.md").read_text()


def test_the_readme_opens_with_the_committed_reports_block(monkeypatch):
    from vebench.report import readme

    monkeypatch.chdir(ROOT)  # the block's links are relative to the README's folder
    text = Path("README.md").read_text()
    assert readme.current_block(text) == readme.block(REPORT)
    assert text.index(readme.BEGIN) < text.index("## Set-up")


def test_a_readme_without_the_block_is_refused_before_anything_is_written(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# a project\n")
    done = subprocess.run(
        [str(VEBENCH), "report", str(STORE), "--out", str(tmp_path / "r"), "--readme", str(readme)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "has no results block" in done.stderr, done.stderr
    assert not (tmp_path / "r").exists() and readme.read_text() == "# a project\n"
