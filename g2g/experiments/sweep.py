"""Sweep files (``sweeps/*.toml``): a base config, rows, optional columns, a grid syntax, a smoke variant.

One sweep file is one paper table. Each *run* is one (row, column) cell; its config is the base preset,
then the base overrides, then the column's, then the row's (then, for ``--smoke``, the smoke overrides)::

    title = "Table 2: effect of the diffusion rate sigma (H->A)"
    paper = "table2"                       # key of the published numbers (g2g/experiments/paper_numbers.toml)
    metrics = ["success_rate", "diversity", "gwh_iou_6d"]   # the table's metric blocks, in order
    target = "eval"                        # the stage each run ends with (default "eval")
    mean_column = false                    # add a "Mean" column per metric block (default: when >1 column)

    [base]
    preset = "conf/default.toml"           # relative to the sweep file's folder's parent, or absolute
    set = { bridge.cost.name = "contact" } # overrides: a (nested) table or a list of "KEY=VALUE" strings

    [columns.HA]                           # optional; every row runs once per column
    label = "H→A"
    set = { source_hand.name = "human", target_hand.name = "allegro" }

    [[rows]]
    name = "sigma"                         # folder-safe: letters, digits, '_', '-', '.'
    label = "σ = {bridge.sigma}"           # {dotted.key} is replaced by the grid value
    grid = { "bridge.sigma" = [0.01, 0.1, 1.0] }   # expands to rows sigma-0.01, sigma-0.1, sigma-1.0

    refined = { steps = 30 }               # optional: each row again as "<row>-refined", "<label> + refinement",
                                           # with refine.steps = 30 (rows = [...] picks a subset; beyond the paper)
    guided = { steps = 20, rows = ["ours"] }   # optional: those bridge rows again as "<row>-guided",
                                           # "<label> + guidance", with guidance.steps = 20 (beyond the paper)

    [smoke]                                # the CI variant (g2g sweep FILE --smoke)
    rows = ["sigma-0.01"]                  # subset of the (expanded) row names; default all
    columns = ["HA"]                       # subset of the columns; default all
    preset = "conf/smoke.toml"             # replaces the base preset (optional): the shared smoke sizes
    set = ["eval.source_grasps=2"]         # applied last: only what the base, a column or a row sets again

A grid with several keys expands to their Cartesian product (names joined by '-'). Every error names
the file, the entry (row/column/section) and the key.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from g2g.config import ConfigError, _merge, _toml_scalar, apply_overrides, from_dict, read_preset, read_toml, to_dict

__all__ = ["SweepError", "Run", "Sweep", "parse_sweep", "validate_sweep", "resolve_run", "flatten"]

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")
_TOP_KEYS = {"title", "paper", "metrics", "target", "mean_column", "base", "columns", "rows", "smoke", "out",
             "refined", "guided"}


class SweepError(ConfigError):
    """A sweep file that cannot be used: one line naming the file, the entry and the key."""


@dataclass
class Run:
    """One cell of the table: a (row, column) pair and the overrides that make its config."""

    name: str
    """Run folder name: ``row`` or ``row.column``."""
    row: str
    """Expanded row name."""
    row_label: str
    """Row label for the report."""
    column: str
    """Column name ('' when the file has no columns)."""
    column_label: str
    """Column label for the report."""
    overrides: list[str]
    """KEY=VALUE strings after the preset, in order: base, column, row, smoke."""
    preset: Path | None
    """Preset TOML file (None: ExperimentConfig defaults)."""


@dataclass
class Sweep:
    """A parsed sweep file."""

    path: Path
    title: str
    paper: str
    metrics: list[str]
    target: str
    mean_column: bool
    out: str
    runs: list[Run] = field(default_factory=list)
    rows: list[tuple[str, str]] = field(default_factory=list)
    """(name, label) of every row, in order."""
    columns: list[tuple[str, str]] = field(default_factory=list)
    """(name, label) of every column, in order."""
    smoke: bool = False
    base_overrides: list[str] = field(default_factory=list)
    """The base (and smoke) overrides alone: the reference the --dry-run differences are taken from."""
    preset: Path | None = None
    """The preset every run starts from."""

    def base_run(self) -> Run:
        """A run with only the base overrides (the reference config)."""
        return Run("base", "base", "base", "", "", list(self.base_overrides), self.preset)

    def only(self, names: list[str]) -> list[Run]:
        """Runs whose name, row or column is in ``names`` (all when empty); unknown names are an error."""
        if not names:
            return list(self.runs)
        known = {r.name for r in self.runs} | {r.row for r in self.runs} | {r.column for r in self.runs if r.column}
        for n in names:
            if n not in known:
                raise SweepError(f"{self.path}: --only {n!r} matches no run, row or column; runs: "
                                 + ", ".join(r.name for r in self.runs))
        return [r for r in self.runs if r.name in names or r.row in names or r.column in names]


# ----------------------------------------------------------------------------- overrides


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dict -> {dotted key: leaf value}; lists and scalars are leaves."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict) and value:
            out.update(flatten(value, full))
        else:
            out[full] = value
    return out


def _override_strings(value: Any, where: str) -> list[str]:
    """A ``set`` value (table or list of KEY=VALUE strings) -> KEY=VALUE strings, component names first."""
    if value is None:
        return []
    if isinstance(value, list):
        for i, item in enumerate(value):
            if not isinstance(item, str) or "=" not in item:
                raise SweepError(f"{where}: set[{i}] = {item!r}: expected a 'KEY=VALUE' string")
        return list(value)
    if not isinstance(value, dict):
        raise SweepError(f"{where}: 'set' must be a table or a list of 'KEY=VALUE' strings, got {value!r}")
    flat = flatten(value)
    # a component switch (x.name=...) clears x's options, so names go first
    order = sorted(flat, key=lambda k: (not (k == "name" or k.endswith(".name")), k.count(".")))
    out = []
    for key in order:
        try:
            out.append(f"{key}={_toml_scalar(flat[key])}")
        except TypeError:
            raise SweepError(f"{where}: key {key!r}: cannot use value {flat[key]!r}") from None
    return out


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise SweepError(f"{where}: unknown key {key!r}; allowed: {', '.join(sorted(allowed))}")


def _check_name(name: Any, where: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise SweepError(f"{where}: key 'name' = {name!r}: expected letters, digits, '_', '-' or '.'")
    return name


def _format_value(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def _expand_row(row: Any, where: str) -> list[tuple[str, str, list[str]]]:
    """One [[rows]] entry -> [(name, label, overrides)] (several with a grid)."""
    if not isinstance(row, dict):
        raise SweepError(f"{where}: expected a table, got {row!r}")
    name = _check_name(row.get("name"), where)
    where = f"{where} ({name})"
    _check_keys(row, {"name", "label", "set", "grid"}, where)
    label = row.get("label", name)
    if not isinstance(label, str):
        raise SweepError(f"{where}: key 'label' must be a string, got {label!r}")
    base = _override_strings(row.get("set"), where)
    grid = row.get("grid")
    if grid is None:
        return [(name, label, base)]
    if not isinstance(grid, dict) or not grid:
        raise SweepError(f"{where}: key 'grid' must be a table of KEY = [values], got {grid!r}")
    grid = flatten(grid)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: grid key {key!r}: expected a non-empty list of values, got {values!r}")
    out = []
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        sub = "-".join(_format_value(v) for v in combo)
        lab = label
        for k, v in zip(keys, combo):
            lab = lab.replace("{" + k + "}", _format_value(v))
        if lab == label and "{" not in label:
            lab = f"{label} {sub}"
        sets = base + [f"{k}={_toml_scalar(v)}" for k, v in zip(keys, combo)]
        out.append((_check_name(f"{name}-{sub}", where), lab, sets))
    return out


def _preset(value: Any, sweep_path: Path, where: str) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise SweepError(f"{where}: key 'preset' must be a path string, got {value!r}")
    p = Path(value)
    if not p.is_absolute():
        # presets are named relative to the project root: the parent of the sweeps/ folder
        candidates = [sweep_path.parent.parent / p, sweep_path.parent / p, Path.cwd() / p]
        p = next((c for c in candidates if c.exists()), candidates[0])
    if not p.exists():
        raise SweepError(f"{where}: key 'preset': file not found: {value}")
    return p


# ----------------------------------------------------------------------------- parse


def parse_sweep(path: str | Path, smoke: bool = False, base_preset: str | Path | None = None,
                extra: list[str] | tuple[str, ...] = ()) -> Sweep:
    """Read a sweep file into its runs (the smoke variant with ``smoke``); no config validation.

    ``base_preset`` replaces the file's base preset (e.g. a table at CPU scale: ``conf/cpu.toml``) and ``extra``
    KEY=VALUE overrides go after every override of the file (``g2g sweep --preset/--set``)."""
    path = Path(path)
    try:
        data = read_toml(path)
    except ConfigError as err:
        raise SweepError(str(err)) from None
    _check_keys(data, _TOP_KEYS, f"{path}")
    where = str(path)

    def scalar(key: str, tp: type, default: Any) -> Any:
        v = data.get(key, default)
        if not isinstance(v, tp):
            raise SweepError(f"{where}: key {key!r} must be a {tp.__name__}, got {v!r}")
        return v

    title = scalar("title", str, path.stem)
    paper = scalar("paper", str, "")
    target = scalar("target", str, "eval")
    out = scalar("out", str, "")
    metrics = data.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise SweepError(f"{where}: key 'metrics' must be a list of metric names, got {metrics!r}")

    base = data.get("base", {})
    if not isinstance(base, dict):
        raise SweepError(f"{where} [base]: expected a table")
    _check_keys(base, {"preset", "set"}, f"{where} [base]")
    preset = _preset(base.get("preset"), path, f"{where} [base]")
    base_sets = _override_strings(base.get("set"), f"{where} [base]")

    columns_tbl = data.get("columns", {})
    if not isinstance(columns_tbl, dict):
        raise SweepError(f"{where} [columns]: expected a table of column tables")
    columns: list[tuple[str, str, list[str]]] = []
    for cname, col in columns_tbl.items():
        cwhere = f"{where} [columns.{cname}]"
        _check_name(cname, cwhere)
        if not isinstance(col, dict):
            raise SweepError(f"{cwhere}: expected a table with 'label' and 'set'")
        _check_keys(col, {"label", "set"}, cwhere)
        columns.append((cname, str(col.get("label", cname)), _override_strings(col.get("set"), cwhere)))

    rows_list = data.get("rows")
    if not isinstance(rows_list, list) or not rows_list:
        raise SweepError(f"{where}: key 'rows' missing or empty: expected [[rows]] entries with a 'name'")
    rows: list[tuple[str, str, list[str]]] = []
    for i, row in enumerate(rows_list):
        rows.extend(_expand_row(row, f"{where} [[rows]] entry {i}"))
    plain = list(rows)
    rows.extend(_twin_rows(data.get("refined"), plain, f"{where} [refined]", "refined"))
    rows.extend(_twin_rows(data.get("guided"), plain, f"{where} [guided]", "guided"))
    seen: set[str] = set()
    for name, _, _ in rows:
        if name in seen:
            raise SweepError(f"{where}: row name {name!r} used twice")
        seen.add(name)

    mean_default = len(columns) > 1
    mean_column = data.get("mean_column", mean_default)
    if not isinstance(mean_column, bool):
        raise SweepError(f"{where}: key 'mean_column' must be true or false, got {mean_column!r}")

    smoke_sets: list[str] = []
    if smoke:
        sm = data.get("smoke")
        if not isinstance(sm, dict):
            raise SweepError(f"{where}: no [smoke] section (needed for --smoke)")
        swhere = f"{where} [smoke]"
        _check_keys(sm, {"rows", "columns", "set", "preset"}, swhere)
        if "preset" in sm:
            preset = _preset(sm["preset"], path, swhere)
        smoke_sets = _override_strings(sm.get("set"), swhere)
        for key, items in (("rows", rows), ("columns", columns)):
            pick = sm.get(key)
            if pick is None:
                continue
            _check_pick(pick, [n for n, _, _ in items], swhere, key)
            kept = [it for it in items if it[0] in pick]
            items[:] = kept

    if base_preset is not None:
        preset = Path(base_preset)
        if not preset.is_file():
            raise SweepError(f"--preset: file not found: {preset}")
    extra = list(extra)
    for item in extra:
        if "=" not in item:
            raise SweepError(f"--set {item!r}: expected KEY=VALUE")
    smoke_sets = smoke_sets + extra
    sweep = Sweep(path=path, title=title, paper=paper, metrics=list(metrics), target=target,
                  mean_column=mean_column, out=out, smoke=smoke,
                  rows=[(n, lab) for n, lab, _ in rows], columns=[(n, lab) for n, lab, _ in columns],
                  base_overrides=base_sets + smoke_sets, preset=preset)
    for cname, clabel, csets in columns or [("", "", [])]:
        for rname, rlabel, rsets in rows:
            sweep.runs.append(Run(
                name=f"{rname}.{cname}" if cname else rname, row=rname, row_label=rlabel,
                column=cname, column_label=clabel, overrides=base_sets + csets + rsets + smoke_sets, preset=preset,
            ))
    return sweep


def _check_pick(pick: Any, names: list[str], where: str, key: str) -> None:
    """``pick`` must be a list of some of ``names`` (a subset of rows or columns); else one SweepError."""
    if not isinstance(pick, list) or any(p not in names for p in pick):
        bad = pick if not isinstance(pick, list) else [p for p in pick if p not in names]
        raise SweepError(f"{where}: key {key!r}: {bad!r} not among the {key}: {', '.join(names)}")


_TWINS = {  # sweep key -> (row suffix, label suffix, the setting it adds, what steps counts, rows required)
    "refined": ("refined", "refinement", "refine.steps", "refinement steps", False),
    "guided": ("guided", "guidance", "guidance.steps", "guided sampler steps", True),
}


def _twin_rows(spec: Any, rows: list[tuple[str, str, list[str]]], where: str,
               key: str) -> list[tuple[str, str, list[str]]]:
    """The twins of the (expanded) plain rows that one sweep key asks for: same row, then one setting.
    ``refined``: "+ refinement" (``refine.steps``; every method, baselines included, refined alike:
    g2g.method.refine), all rows unless ``rows`` picks some. ``guided``: "+ guidance" (``guidance.steps``, the
    last steps of the bridge's sampler), only the ``rows`` it names, since guidance exists for bridges alone
    (validate_sweep refuses any other method)."""
    if spec is None:
        return []
    suffix, label, setting, what, rows_required = _TWINS[key]
    example = "{ steps = 20, rows = [\"ours\"] }" if rows_required else "{ steps = 30 }"
    if not isinstance(spec, dict):
        raise SweepError(f"{where}: expected a table such as {example}, got {spec!r}")
    _check_keys(spec, {"steps", "rows"}, where)
    steps = spec.get("steps")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise SweepError(f"{where}: key 'steps' must be an integer >= 1 ({what}), got {steps!r}")
    names = [n for n, _, _ in rows]
    if rows_required and "rows" not in spec:
        raise SweepError(f"{where}: key 'rows' missing: name the bridge rows to guide, e.g. {example}")
    pick = spec.get("rows", names)
    _check_pick(pick, names, where, "rows")
    return [(f"{n}-{suffix}", f"{lab} + {label}", [*sets, f"{setting}={steps}"]) for n, lab, sets in rows if n in pick]


# ----------------------------------------------------------------------------- resolve + validate


def resolve_run(run: Run, sweep_path: Path | str = "<sweep>", cls: type | None = None) -> Any:
    """The run's config (``cls``, default ExperimentConfig); a bad key is a SweepError naming file, entry and key."""
    if cls is None:
        from g2g.experiment import ExperimentConfig as cls  # noqa: N813  (heavy: torch; sweep files parse without it)
    try:
        base = to_dict(cls())
        if run.preset is not None:
            file_data = read_preset(run.preset)
            from_dict(cls, file_data, str(run.preset))
            base = _merge(base, file_data)
        cfg = from_dict(cls, apply_overrides(base, run.overrides), f"{sweep_path} run {run.name!r}")
    except SweepError:
        raise
    except ConfigError as err:
        msg = str(err)
        if str(sweep_path) not in msg:
            msg = f"{sweep_path}: run {run.name!r}: {msg}"
        raise SweepError(msg) from None
    guidance = getattr(cfg, "guidance", None)  # before any stage runs, not in the middle of the sweep
    if guidance is not None and guidance.steps > 0 and getattr(cfg, "method", "bridge") != "bridge":
        raise SweepError(f"{sweep_path}: run {run.name!r}: guidance.steps = {guidance.steps} guides the bridge's "
                         f"sampler; method is {cfg.method!r}")
    return cfg


def validate_sweep(path: str | Path, smoke: bool = False, cls: type | None = None) -> list[tuple[Run, Any]]:
    """Parse a sweep file and build every run's config; the first problem raises one SweepError line."""
    sweep = parse_sweep(path, smoke=smoke)
    return [(run, resolve_run(run, sweep.path, cls)) for run in sweep.runs]
