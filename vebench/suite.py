"""Suites: each study of the paper as data (``suites/<name>.toml``), validated on load and
expanded into seed groups.

A suite file has these keys (all optional except ``scales``):

    description = "..."            one line, shown by `vebench list`
    paper = "..."                  where the study is in the paper
    seeds = 9                      N (seeds 0..N-1) or an explicit list [0, 4, 7]
    [fixed]                        RunSpec fields shared by every run (defaults; see below)
    [grid]                         axes: RunSpec field -> list of values; runs = their product
    [[methods]]                    rows of RunSpec fields, each crossed with the grid
    [scales.smoke] / [scales.cpu] / [scales.paper]
        seeds, description         replace the suite's
        grid.<field> = [...]       replaces that axis (other axes are kept)
        fixed.<field> = value      adds or replaces a fixed field
        methods = [{...}, ...]     replaces the method rows

A run's spec is ``fixed``, then its method row, then its grid point: a method row may override
a fixed field, but a field must not be both a grid axis and set in ``fixed`` or a method row
(that would be ambiguous). Every key must be a `RunSpec` field; every expanded run must resolve
(`RunSpec.resolve`). Any violation raises `SuiteError` naming the file, the key and what is
allowed, when the suite is loaded: a suite with one bad scale runs nothing.

H = 0 runs are shared: `RunSpec.resolve` rewrites a method at H = 0 to the plain agent
(`vebench.spec.plain_at_h0`), and runs that become identical are one run. So the H = 0 point of
every method row of a suite is the same plain SAC (or DDPG) run, and the diminishing-horizon grid
has 5 methods x 6 horizons + 1 plain agent per environment.

Runs that differ only in seed form a `SeedGroup`, trained as one vmapped program.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from vebench.envs import ENV_NAMES
from vebench.spec import AGENTS, DEFAULT_SPEC, EXPANSIONS, MODELS, RunSpec, SpecError, run_id

SCALES = ("smoke", "cpu", "paper")
SUITE_KEYS = ("description", "paper", "seeds", "fixed", "grid", "methods", "scales")
SCALE_KEYS = ("description", "seeds", "fixed", "grid", "methods")
CHOICES = {"env": ENV_NAMES, "agent": AGENTS, "expansion": EXPANSIONS, "model": MODELS}
SHOWN = ("env", "agent", "expansion", "model", "horizon", "particles")  # always in a label


class SuiteError(ValueError):
    """A suite that cannot run; the message names the file, the key and what is allowed."""


def format_seeds(seeds) -> str:
    """'0-9' for a run of three or more consecutive seeds, else '0,4' ('-' for none)."""
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds)) or "-"


@dataclasses.dataclass(frozen=True)
class SeedGroup:
    """One resolved spec and the seeds that share its vmapped program."""

    spec: RunSpec
    seeds: tuple[int, ...]
    label: str

    def run_ids(self) -> list[str]:
        return [run_id(self.spec, s) for s in self.seeds]

    @property
    def updates(self) -> int:
        """Gradient updates of one run (one per real step after the replay prefill)."""
        return max(self.spec.steps - self.spec.min_replay, 0)

    @property
    def cost(self) -> float:
        """Relative cost of one run in sample-steps: updates x batch x (1 + H x P), the
        (sample, step) pairs the updates evaluate: the real step plus H model (or replay) steps
        for each of P particles. It ignores that a simulator step costs more than a network
        pass and that AE also differentiates through the rollout; collection is not counted."""
        s = self.spec
        analysis = (
            s.evals * s.tv_samples * s.tv_particles * (s.tv_mc_steps + sum(s.tv_horizons))
            if s.tv_horizons
            else 0
        )
        return float(self.updates * s.batch_size * (1 + s.horizon * s.particles) + analysis)


@dataclasses.dataclass(frozen=True)
class Scale:
    """A suite at one scale: its seed groups in run order."""

    suite: str
    name: str
    description: str
    groups: tuple[SeedGroup, ...]

    @property
    def runs(self) -> int:
        return sum(len(g.seeds) for g in self.groups)

    @property
    def env_steps(self) -> int:
        return sum(g.spec.steps * len(g.seeds) for g in self.groups)

    @property
    def cost(self) -> float:
        return sum(g.cost * len(g.seeds) for g in self.groups)

    def with_seeds(self, seeds: tuple[int, ...]) -> Scale:
        """The same groups with `seeds` in place of the scale's (every group the same seeds, as a
        study's configurations are compared): to add seeds where a claim needs more, e.g. seeds
        3-9 beside a scale's 0-2. A seed's run id does not depend on the others of its group, so
        seeds already in a store stay done."""
        groups = tuple(dataclasses.replace(g, seeds=tuple(seeds)) for g in self.groups)
        return dataclasses.replace(self, groups=groups)

    def seeds_apart(self) -> Scale:
        """Every group split into one group per seed, in the same order (group 1's seeds, then
        group 2's): each seed then trains as a program of its own, so `--jobs N` spreads one
        group's seeds over N workers. Run ids stay those of the seeds; the numbers are those of
        a one-seed program (`program_seeds`), not of the seeds vmapped together."""
        groups = tuple(
            dataclasses.replace(g, seeds=(seed,)) for g in self.groups for seed in g.seeds
        )
        return dataclasses.replace(self, groups=groups)

    def only(self, filters: dict[str, tuple[str, ...]]) -> Scale:
        """The groups whose spec matches every filter: field -> allowed values, compared as
        text (``{"env": ("hopper",), "horizon": ("0", "5")}``). Raises `SuiteError` for an
        unknown field or a filter that leaves no group."""
        for key in filters:
            if key not in _FIELD_TYPES:
                raise SuiteError(
                    f"--only: unknown field {key!r}; allowed: {', '.join(sorted(_FIELD_TYPES))}"
                )
        kept = tuple(
            g
            for g in self.groups
            if all(_text(getattr(g.spec, k)) in v for k, v in filters.items())
        )
        if not kept:
            shown = " ".join(f"{k}={','.join(v)}" for k, v in filters.items())
            raise SuiteError(
                f"--only {shown}: no seed group of {self.suite}/{self.name} "
                "matches; see `vebench run ... --dry-run` for the groups"
            )
        return dataclasses.replace(self, groups=kept)


def _text(value: Any) -> str:
    """A spec value as a filter compares it: 0.99 -> '0.99', (32, 32) -> '32,32'."""
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return str(value)


def _split_values(text: str) -> list[str]:
    """'0,5' -> ['0', '5']; '[32,32],[64,64]' -> ['32,32', '64,64'] (a list-valued field's
    values in brackets, their commas kept)."""
    values, depth, current = [], 0, ""
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            values.append(current)
            current = ""
            continue
        if depth < 0:
            raise SuiteError(f"--only value {text!r} has an unmatched ']'")
        current += ch if ch not in "[]" else ""
    if depth != 0:
        raise SuiteError(f"--only value {text!r} has an unmatched '['")
    return [v.strip() for v in values + [current]]


def parse_only(items: list[str]) -> dict[str, tuple[str, ...]]:
    """``["env=hopper", "horizon=0,5"]`` -> ``{"env": ("hopper",), "horizon": ("0", "5")}``.
    List-valued fields take bracketed values: ``hidden=[32,32],[64,64]``. A field given twice
    is refused (its filters would contradict or be ambiguous)."""
    filters: dict[str, tuple[str, ...]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise SuiteError(
                f"--only {item!r}; allowed: FIELD=VALUE[,VALUE...], e.g. "
                "env=inverted_pendulum, horizon=0,5 or hidden=[32,32]"
            )
        if key in filters:
            raise SuiteError(
                f"--only {key} given twice; allowed: one --only per field with "
                f"all its values, e.g. {key}=A,B"
            )
        filters[key] = tuple(_split_values(values))
    return filters


@dataclasses.dataclass(frozen=True)
class Suite:
    name: str
    path: Path
    description: str
    paper: str
    scales: dict[str, Scale]

    def scale(self, name: str) -> Scale:
        if name not in self.scales:
            raise SuiteError(
                f"unknown scale {name!r} for suite {self.name!r}; allowed: {', '.join(self.scales)}"
            )
        return self.scales[name]


# ----- locating suites ------------------------------------------------------------------------
def suites_dir() -> Path:
    """``$VEBENCH_SUITES`` or the installed package ``vebench.suites`` (the repository's
    ``suites/`` folder, installed with the code)."""
    env = os.environ.get("VEBENCH_SUITES")
    return Path(env) if env else Path(str(resources.files("vebench.suites")))


def available() -> list[str]:
    """Names of the suites in `suites_dir()`, sorted."""
    return sorted(p.stem for p in suites_dir().glob("*.toml"))


def find(name: str) -> Path:
    """The file of suite `name` (a name in `suites_dir()` or a path to a .toml file)."""
    path = Path(name)
    if name.endswith(".toml") and path.is_file():
        return path
    candidate = suites_dir() / f"{name}.toml"
    if candidate.is_file():
        return candidate
    raise SuiteError(
        f"unknown suite {name!r}; allowed: {', '.join(available()) or '(none)'} "
        "or a path to a .toml file"
    )


def recorded_source(name: str, sources) -> str | None:
    """The suite file behind the runs recorded as suite `name` with suite sources `sources`
    (names or .toml paths; empty or missing values are passed over): the packaged suite of
    that name, else a recorded path that still exists, else None. The packaged one comes first
    so that a store reads the same on every checkout (a path recorded by another checkout, or a
    removed worktree, is not needed)."""
    if name in available():
        return name
    for source in sorted({str(s) for s in sources if s}):
        if source.endswith(".toml") and Path(source).is_file():
            return source
    return None


def load(name: str) -> Suite:
    """Load, validate and expand the suite `name` at every scale; raises `SuiteError`."""
    path = find(name)
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SuiteError(f"{_shown(path)}: not valid TOML: {exc}") from None
    return _build(path, data)


def load_all() -> list[Suite]:
    return [load(name) for name in available()]


# ----- validation -----------------------------------------------------------------------------
def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


_FIELD_TYPES = {f.name: f.type.replace(" | None", "") for f in dataclasses.fields(RunSpec)}
_TYPE_WORDS = {
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "bool": "true or false",
    "tuple[int, ...]": "a list of integers",
}


class _Checker:
    """Validation of one file's tables, with error messages that name the file and the key."""

    def __init__(self, path: Path):
        self.file = _shown(path)

    def error(self, where: str, message: str) -> SuiteError:
        return SuiteError(f"{self.file}: {where}: {message}")

    def keys(self, table: Any, allowed: tuple[str, ...], where: str) -> dict:
        if not isinstance(table, dict):
            raise self.error(where, f"expected a table, got {table!r}")
        for key in table:
            if key not in allowed:
                raise self.error(
                    f"{where}.{key}" if where else key,
                    f"unknown key; allowed: {', '.join(allowed)}",
                )
        return table

    def value(self, key: str, value: Any, where: str) -> Any:
        """A spec field's value, type-checked (and converted: lists to tuples, ints to floats)."""
        if key not in _FIELD_TYPES:
            raise self.error(
                where, f"unknown spec key {key!r}; allowed: {', '.join(sorted(_FIELD_TYPES))}"
            )
        kind = _FIELD_TYPES[key]
        ok = {
            "int": isinstance(value, int) and not isinstance(value, bool),
            "float": isinstance(value, (int, float)) and not isinstance(value, bool),
            "str": isinstance(value, str),
            "bool": isinstance(value, bool),
            "tuple[int, ...]": isinstance(value, list)
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value),
        }[kind]
        if not ok:
            raise self.error(where, f"{value!r} is not {_TYPE_WORDS[kind]}")
        if key in CHOICES and value not in CHOICES[key]:
            raise self.error(where, f"unknown {key} {value!r}; allowed: {', '.join(CHOICES[key])}")
        return (
            tuple(value) if kind.startswith("tuple") else float(value) if kind == "float" else value
        )

    def fields(self, table: Any, where: str) -> dict:
        if not isinstance(table, dict):
            raise self.error(where, f"expected a table of spec fields, got {table!r}")
        return {k: self.value(k, v, f"{where}.{k}") for k, v in table.items()}

    def grid(self, table: Any, where: str) -> dict[str, list]:
        if not isinstance(table, dict):
            raise self.error(where, f"expected a table of axes, got {table!r}")
        axes = {}
        for key, values in table.items():
            if not isinstance(values, list) or not values:
                raise self.error(f"{where}.{key}", "an axis is a non-empty list of values")
            axes[key] = [self.value(key, v, f"{where}.{key}") for v in values]
            if len(set(axes[key])) != len(axes[key]):
                raise self.error(f"{where}.{key}", f"duplicate value in {values!r}")
        return axes

    def methods(self, rows: Any, where: str) -> list[dict]:
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise self.error(where, "expected a non-empty list of tables of spec fields")
        return [self.fields(r, f"{where}[{i}]") for i, r in enumerate(rows)]

    def seeds(self, value: Any, where: str) -> tuple[int, ...]:
        if isinstance(value, int) and not isinstance(value, bool) and value > 0:
            return tuple(range(value))
        if (
            isinstance(value, list)
            and value
            and len(set(value)) == len(value)
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
        ):
            return tuple(value)
        raise self.error(
            where,
            f"{value!r}; allowed: a positive integer N (seeds 0..N-1) or a "
            "list of distinct non-negative integers",
        )


# ----- expansion ------------------------------------------------------------------------------
def _label(spec: RunSpec, varying: set[str]) -> str:
    """'sac-ce-oracle H=5 P=1 on hopper' plus the other fields that vary in the suite, where
    they are not at their default."""
    shown = [
        k
        for k in sorted(varying - set(SHOWN))
        if getattr(DEFAULT_SPEC, k) is None or getattr(spec, k) != getattr(DEFAULT_SPEC, k)
    ]
    extra = "".join(f" {k}={getattr(spec, k)}" for k in shown)
    return f"{spec.method} H={spec.horizon} P={spec.particles} on {spec.env}{extra}"


def expand(
    check: _Checker,
    where: str,
    seeds: tuple[int, ...],
    fixed: dict,
    grid: dict,
    methods: list[dict],
) -> list[SeedGroup]:
    """The seed groups of one scale, in run order (grid points outer, method rows inner)."""
    in_rows = set().union(*methods)
    for key in grid:
        if key in fixed or key in in_rows:
            other = "fixed" if key in fixed else "methods"
            raise check.error(
                f"{where} grid.{key}",
                f"is also set in {other}; a field is either a grid axis or fixed / per method",
            )
    varying = set(grid) | in_rows
    groups: dict[RunSpec, SeedGroup] = {}
    for point in itertools.product(*grid.values()):
        for row in methods:
            fields = {**fixed, **row, **dict(zip(grid, point, strict=True))}
            try:
                spec = RunSpec.from_dict(fields).resolve()
            except SpecError as exc:
                shown = ", ".join(f"{k}={v!r}" for k, v in fields.items() if k in varying)
                raise check.error(f"{where} run {{{shown}}}", str(exc)) from None
            groups.setdefault(spec, SeedGroup(spec, seeds, _label(spec, varying)))
    return list(groups.values())


def _build(path: Path, data: dict) -> Suite:
    check = _Checker(path)
    check.keys(data, SUITE_KEYS, "")
    for key in ("description", "paper"):
        if not isinstance(data.get(key, ""), str):
            raise check.error(key, f"{data[key]!r} is not a string")
    if "scales" not in data or not data["scales"]:
        raise check.error(
            "scales", f"a suite needs at least one scale; allowed: {', '.join(SCALES)}"
        )
    base_fixed = check.fields(data.get("fixed", {}), "fixed")
    base_grid = check.grid(data.get("grid", {}), "grid")
    base_methods = check.methods(data["methods"], "methods") if "methods" in data else [{}]
    base_seeds = check.seeds(data["seeds"], "seeds") if "seeds" in data else None
    scales = {}
    for name, table in check.keys(data["scales"], SCALES, "scales").items():
        where = f"scales.{name}"
        table = check.keys(table, SCALE_KEYS, where)
        if not isinstance(table.get("description", ""), str):
            raise check.error(f"{where}.description", "is not a string")
        if "seeds" in table:
            seeds = check.seeds(table["seeds"], f"{where}.seeds")
        elif base_seeds is not None:
            seeds = base_seeds
        else:
            raise check.error(f"{where}.seeds", "missing; set seeds for the suite or the scale")
        fixed = {**base_fixed, **check.fields(table.get("fixed", {}), f"{where}.fixed")}
        grid = {**base_grid, **check.grid(table.get("grid", {}), f"{where}.grid")}
        methods = (
            check.methods(table["methods"], f"{where}.methods")
            if "methods" in table
            else base_methods
        )
        groups = expand(check, where, seeds, fixed, grid, methods)
        scales[name] = Scale(path.stem, name, str(table.get("description", "")), tuple(groups))
    return Suite(
        path.stem,
        path,
        str(data.get("description", "")),
        str(data.get("paper", "")),
        {s: scales[s] for s in SCALES if s in scales},
    )
