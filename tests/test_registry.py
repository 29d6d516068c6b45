"""Registry: registration, lookup errors with suggestions, listing."""

from __future__ import annotations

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
