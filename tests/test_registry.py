"""Registry: registration, lookup errors with suggestions, listing."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from g2g import registry
from g2g.registry import RegistryError


def test_unknown_kind_is_an_error() -> None:
    with pytest.raises(RegistryError, match="unknown registry kind 'costs'; did you mean 'cost'"):
        registry.names("costs")


def test_register_get_and_list() -> None:
    @registry.register("baseline", "test_registry_dummy")
    class Dummy:
        """Dummy baseline used by the registry test."""

    entry = registry.get("baseline", "test_registry_dummy")
    assert entry.cls is Dummy and entry.description == "Dummy baseline used by the registry test."
    assert "test_registry_dummy" in registry.names("baseline")
    assert any(e.name == "test_registry_dummy" for e in registry.entries())


def test_unknown_name_suggests_closest() -> None:
    @registry.register("sampler", "test_euler_maruyama")
    class Sampler:
        """x"""

    with pytest.raises(RegistryError) as err:
        registry.get("sampler", "test_euler_maruyma", where="conf/x.toml [bridge.sampler]")
    msg = str(err.value)
    assert msg.startswith("unknown sampler 'test_euler_maruyma' in conf/x.toml [bridge.sampler]; did you mean 'test_euler_maruyama'?")
    assert "known:" in msg


def test_conflicting_registration_rejected() -> None:
    @registry.register("cost", "test_conflict")
    class A:
        """a"""

    try:
        with pytest.raises(RegistryError, match="already registered"):

            @registry.register("cost", "test_conflict")
            class B:
                """b"""
    finally:  # tests that build every cost must not meet this one
        registry._entries["cost"].pop("test_conflict", None)


def test_builtin_kinds_discoverable() -> None:
    registry.discover()  # imports every built-in module without error
    for kind in registry.KINDS:
        assert isinstance(registry.names(kind), list)


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_builtins_table_matches_the_decorators() -> None:
    """Importing every module of the built-in packages registers exactly the names of registry.BUILTINS."""
    code = (
        "import importlib, json, pkgutil\n"
        "from g2g import registry\n"
        "for pkg in ('g2g.hands', 'g2g.objects', 'g2g.costs', 'g2g.models', 'g2g.bridge', 'g2g.baselines',\n"
        "            'g2g.eval', 'g2g.physics.engines'):\n"
        "    mod = importlib.import_module(pkg)\n"
        "    for info in pkgutil.walk_packages(mod.__path__, prefix=pkg + '.'):\n"
        "        importlib.import_module(info.name)\n"
        "print(json.dumps({k: sorted(v) for k, v in registry._entries.items()}))\n"
    )
    found = json.loads(_run(code))
    assert found == {k: sorted(registry.BUILTINS[k]) for k in registry.KINDS}


def test_lookup_imports_only_the_module_it_needs() -> None:
    code = (
        "import sys\n"
        "from g2g import registry\n"
        "before = set(sys.modules)\n"
        "names = registry.names('bridge_net')\n"
        "listed = sorted(m for m in set(sys.modules) - before if m.startswith('g2g.'))\n"
        "registry.get('cost', 'pose')\n"
        "got = sorted(m for m in set(sys.modules) - before if m.startswith('g2g.costs.'))\n"
        "print(','.join(names), ' '.join(listed) or '-', ' '.join(got))\n"
    )
    names, listed, got = _run(code).split(" ", 2)
    assert names == "mlp,uvit,uvit_cached,uvit_shared" and listed == "-"
    assert "g2g.costs.pose" in got.split() and "g2g.costs.gwh" not in got.split(), got


def test_describe_reads_the_sources_without_importing() -> None:
    """`g2g list` descriptions come from the decorated classes' sources; the same as the imported entries'."""
    code = (
        "import json, sys\n"
        "from g2g import registry\n"
        "kinds = [k for k in registry.KINDS if k != 'hand']  # hands register from their spec files at import\n"
        "before = set(sys.modules)\n"
        "read = {k: {n: registry.describe(k, n) for n in registry.names(k)} for k in kinds}\n"
        "imported = sorted(m for m in set(sys.modules) - before if m.startswith('g2g.'))\n"
        "registry.discover()\n"
        "real = {k: {n: registry.get(k, n).description for n in registry.names(k)} for k in kinds}\n"
        "print(json.dumps([read, real, imported]))\n"
    )
    read, real, imported = json.loads(_run(code))
    assert imported == [] and read == real and all(read.values())
