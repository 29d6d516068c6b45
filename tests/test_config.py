"""Config tree: TOML round trip, dotted overrides, and the errors for each kind of bad config."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import pytest

from g2g import registry
from g2g.config import (
    ComponentConfig,
    ConfigError,
    component,
    field_docs,
    from_dict,
    load_config,
    read_preset,
    save_config,
    to_toml,
)


@dataclass
class _WidgetConfig(ComponentConfig):
    """Options of the test widget."""

    width: float = 1.0
    """Widget width."""
    mode: Literal["fast", "exact"] = "fast"
    """How the widget works."""


@dataclass
class _GadgetConfig(ComponentConfig):
    teeth: int = 3
    """Number of teeth."""


@registry.register("metric", "test_widget", config=_WidgetConfig)
class _Widget:
    """A widget for config tests."""

    def __init__(self, cfg: _WidgetConfig) -> None:
        self.cfg = cfg


@registry.register("metric", "test_gadget", config=_GadgetConfig)
class _Gadget:
    """A gadget for config tests."""

    def __init__(self, cfg: _GadgetConfig) -> None:
        self.cfg = cfg


@dataclass
class _Inner:
    sigma: float = 0.1
    """Noise scale."""
    steps: int = 200
    """Number of steps."""
    tags: list[str] = field(default_factory=lambda: ["a", "b"])
    """Free-form tags."""
    widget: Any = component("metric", "test_widget")
    """Which widget to use."""


@dataclass
class _Outer:
    seed: int = 0
    """Random seed."""
    out: str = "runs/x"
    """Output folder."""
    ratio: tuple[float, float] = (0.75, 0.25)
    """Split ratio."""
    limit: float | None = None
    """Optional limit."""
    inner: _Inner = field(default_factory=_Inner)
    """Nested section."""


def test_round_trip_defaults(tmp_path: Path) -> None:
    cfg = _Outer()
    path = tmp_path / "config.toml"
    save_config(cfg, path)
    assert load_config(_Outer, path) == cfg
    tomllib.loads(path.read_text())  # valid TOML


def test_round_trip_after_changes(tmp_path: Path) -> None:
    cfg = load_config(
        _Outer,
        None,
        ["seed=7", "inner.sigma=0.01", 'inner.tags=["x"]', "limit=2.5", "inner.widget.name=test_gadget", "inner.widget.teeth=9"],
    )
    assert cfg.seed == 7 and cfg.inner.sigma == 0.01 and cfg.inner.tags == ["x"] and cfg.limit == 2.5
    assert isinstance(cfg.inner.widget, _GadgetConfig) and cfg.inner.widget.teeth == 9
    path = tmp_path / "c.toml"
    save_config(cfg, path)
    again = load_config(_Outer, path)
    assert again == cfg
    assert to_toml(again) == to_toml(cfg)


def test_file_then_overrides(tmp_path: Path) -> None:
    path = tmp_path / "preset.toml"
    path.write_text('seed = 3\n[inner]\nsteps = 10\n[inner.widget]\nname = "test_widget"\nmode = "exact"\n')
    cfg = load_config(_Outer, path, ["inner.steps=20"])
    assert (cfg.seed, cfg.inner.steps, cfg.inner.widget.mode, cfg.inner.sigma) == (3, 20, "exact", 0.1)


def test_int_accepted_for_float_and_shorthand_component() -> None:
    cfg = from_dict(_Outer, {"inner": {"sigma": 1, "widget": "test_gadget"}}, "x.toml")
    assert cfg.inner.sigma == 1.0 and isinstance(cfg.inner.sigma, float)
    assert isinstance(cfg.inner.widget, _GadgetConfig) and cfg.inner.widget.name == "test_gadget"


def test_unknown_key_names_file_section_and_suggests(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[inner]\nsgima = 0.3\n")
    with pytest.raises(ConfigError) as err:
        load_config(_Outer, path)
    msg = str(err.value)
    assert str(path) in msg and "[inner]" in msg and "'sgima'" in msg and "did you mean 'sigma'" in msg
    assert "sigma, steps, tags, widget" in msg


def test_wrong_type_names_key_and_expected(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('seed = "zero"\n')
    with pytest.raises(ConfigError) as err:
        load_config(_Outer, path)
    msg = str(err.value)
    assert str(path) in msg and "'seed'" in msg and "expected int" in msg


def test_bool_is_not_an_int_and_literal_choices() -> None:
    with pytest.raises(ConfigError, match="expected int"):
        from_dict(_Outer, {"seed": True})
    with pytest.raises(ConfigError, match="allowed: 'fast', 'exact'"):
        from_dict(_Outer, {"inner": {"widget": {"name": "test_widget", "mode": "exakt"}}}, "f.toml")


def test_unknown_registry_name_suggests(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text('[inner.widget]\nname = "test_widgte"\n')
    with pytest.raises(ConfigError) as err:
        load_config(_Outer, path)
    msg = str(err.value)
    assert f"unknown metric 'test_widgte' in {path} [inner.widget]" in msg
    assert "did you mean 'test_widget'?" in msg and "known:" in msg and "test_gadget" in msg


def test_component_options_checked_against_the_named_component() -> None:
    with pytest.raises(ConfigError, match="unknown key 'width'.*allowed: name, teeth"):
        from_dict(_Outer, {"inner": {"widget": {"name": "test_gadget", "width": 2.0}}}, "f.toml")


def test_bad_override_syntax_and_key() -> None:
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        load_config(_Outer, None, ["inner.sigma"])
    with pytest.raises(ConfigError, match="did you mean 'sigma'"):
        load_config(_Outer, None, ["inner.sigm=1"])


def test_tuple_length_checked() -> None:
    with pytest.raises(ConfigError, match="expected 2 items"):
        from_dict(_Outer, {"ratio": [1.0]})


def test_syntax_error_and_missing_file_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text("seed = = 3\n")
    with pytest.raises(ConfigError, match="broken.toml"):
        load_config(_Outer, bad)
    with pytest.raises(ConfigError, match="not found"):
        load_config(_Outer, tmp_path / "missing.toml")


def test_extends_merges_parents_in_order_then_the_file(tmp_path: Path) -> None:
    """extends: a path or a list, relative to the file; later entries override earlier, the file's keys last."""
    (tmp_path / "base").mkdir()
    (tmp_path / "base" / "a.toml").write_text('seed = 1\nout = "a"\n[inner]\nsigma = 0.5\nsteps = 7\n')
    (tmp_path / "b.toml").write_text('extends = "base/a.toml"\nout = "b"\n[inner]\nsteps = 8\n')
    (tmp_path / "c.toml").write_text('seed = 3\n[inner.widget]\nname = "test_gadget"\nteeth = 5\n')
    child = tmp_path / "child.toml"
    child.write_text('extends = ["b.toml", "c.toml"]\nlimit = 2.0\n[inner]\nsigma = 0.25\n')
    cfg = load_config(_Outer, child)
    # by hand: a, then b over it, then c, then the child's own keys
    assert (cfg.seed, cfg.out, cfg.limit, cfg.inner.sigma, cfg.inner.steps) == (3, "b", 2.0, 0.25, 8)
    assert isinstance(cfg.inner.widget, _GadgetConfig) and cfg.inner.widget.teeth == 5
    assert read_preset(child) == {"seed": 3, "out": "b", "limit": 2.0,
                                  "inner": {"sigma": 0.25, "steps": 8, "widget": {"name": "test_gadget", "teeth": 5}}}
    # a diamond (two parents sharing one) is no cycle
    (tmp_path / "d.toml").write_text('extends = ["b.toml", "base/a.toml"]\n')
    assert load_config(_Outer, tmp_path / "d.toml").out == "a"


@pytest.mark.parametrize("files, match", [
    ({"x.toml": 'extends = "missing.toml"\n'}, r"x\.toml: extends 'missing\.toml': file not found"),
    ({"x.toml": 'extends = "y.toml"\n', "y.toml": 'extends = ["x.toml"]\n'}, r"y\.toml: extends 'x\.toml': a cycle"),
    ({"x.toml": 'extends = "x.toml"\n'}, r"x\.toml: extends 'x\.toml': a cycle"),
    ({"x.toml": "extends = 3\n"}, r"x\.toml: key 'extends' must be a path or a list of paths"),
])
def test_extends_errors_are_one_line_naming_the_file(tmp_path: Path, files: dict[str, str], match: str) -> None:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_config(_Outer, tmp_path / "x.toml")
    assert len(str(err.value).splitlines()) == 1


def test_extends_through_the_cli_prints_the_resolved_config(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from g2g.cli import main
    from g2g.experiment import ExperimentConfig

    (tmp_path / "base.toml").write_text('seed = 5\n[bridge]\nsigma = 0.3\n')
    (tmp_path / "child.toml").write_text('extends = "base.toml"\n[bridge]\nsigma = 0.2\n')
    assert main(["config", "--config", str(tmp_path / "child.toml"), "--print-config"]) == 0
    printed = capsys.readouterr().out
    assert "extends" not in printed
    cfg = from_dict(ExperimentConfig, tomllib.loads(printed), "printed")
    assert cfg == load_config(ExperimentConfig, None, ["seed=5", "bridge.sigma=0.2"])
    (tmp_path / "loop.toml").write_text('extends = "loop.toml"\n')
    assert main(["config", "--config", str(tmp_path / "loop.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "loop.toml: extends 'loop.toml': a cycle" in err


def test_field_docs_are_read_from_source() -> None:
    docs = field_docs(_Inner)
    assert docs == {"sigma": "Noise scale.", "steps": "Number of steps.", "tags": "Free-form tags.", "widget": "Which widget to use."}
    assert field_docs(_WidgetConfig)["name"].startswith("Registered name")


def test_registry_build_uses_config_name() -> None:
    cfg = load_config(_Outer, None, ["inner.widget.name=test_gadget"])
    obj = registry.build("metric", cfg.inner.widget)
    assert isinstance(obj, _Gadget) and obj.cfg.teeth == 3
    assert registry.name_of(_WidgetConfig(), "metric") == "test_widget"  # unique class -> name


def test_every_config_field_has_a_docstring() -> None:
    """All registered Config dataclasses document every field (they become CLI help)."""
    registry.discover()
    missing = []
    for entry in registry.entries():
        cls = entry.config_cls
        if cls is None or not dataclasses.is_dataclass(cls) or cls.__module__ == __name__:
            continue
        docs = field_docs(cls)
        missing += [f"{cls.__module__}.{cls.__name__}.{f.name}" for f in dataclasses.fields(cls) if not docs.get(f.name)]
    assert not missing, f"fields without docstrings: {missing}"
