"""The layers of the package, lowest first: a module may import its own layer and the ones below, never above.

A room is ``g2g.<room>`` (a sub-package or a top-level module). ``tests/test_layers.py`` walks every
``import``/``from`` statement (module level and inside functions) and every module named by a string, and
fails on an arrow that runs up, unless it is one of the known ones in :data:`KNOWN_UPWARD`, each with the
reason it is still there. Remove an entry by moving the code it needs down; never add one.

Imports sit at module level. One stays inside a function only for a reason written beside it:
``# lazy CLI`` (g2g.cli imports a command's module when it runs), ``# heavy: X`` (X is an optional package, or
torch/trimesh in a module that loads without them: the physics workers, sweep files, g2g view),
``# light: ...`` (g2g --help, g2g bench's listing or the config tree import the module), ``# late: tests patch X``
(the call looks X up when it runs), ``# guarded: ...`` (an ``except ImportError`` is its fallback),
``# cycle: ...`` (none today), or the PEP 562 ``__getattr__`` of a package.
"""

from __future__ import annotations

LAYERS: tuple[tuple[str, ...], ...] = (
    # ground: no g2g room below; everything may use these
    ("__init__", "atomic", "outputs", "registry", "config", "relevance", "layers", "frames", "geometry", "runtime",
     "translator"),
    ("hands", "objects"),
    ("grasp", "physics"),
    ("costs", "ot"),  # costs build on grasp only; the data loader caches their descriptors
    ("data",),
    ("models",),
    ("bridge",),
    ("train",),
    ("eval",),  # the metrics; method/ scores with them (refine, stages), so they sit below it
    ("viz",),  # reads eval's translation files
    ("experiment", "stage_keys"),  # the config tree of every room's Config; what of it determines each stage
    ("baselines", "method"),
    ("experiments",),  # sweeps of stages: the method's, data's, eval's
    ("bench",),
    ("cli", "__main__", "serve"),  # serve runs the command line in a warm process
)

#: Arrows that run up today: (importing module, imported module) -> why it is still there.
KNOWN_UPWARD: dict[tuple[str, str], str] = {}

#: Modules named by a string in another room (imported by name, so a reader cannot follow the arrow). The
#: registry's table of built-ins is the sanctioned place (NAMES_MODULES); these are the rest -> why they are still there.
KNOWN_HIDDEN: dict[tuple[str, str], str] = {}

#: Modules whose strings name other modules by design (the registry's discovery table, this file's lists):
#: their strings are not imports.
NAMES_MODULES: tuple[str, ...] = ("g2g.registry", "g2g.layers")


def rank(room: str) -> int:
    """The layer index of ``room`` (0 = ground); a room missing from :data:`LAYERS` raises KeyError."""
    for i, layer in enumerate(LAYERS):
        if room in layer:
            return i
    raise KeyError(f"room {room!r} is in no layer of g2g/layers.py LAYERS")


def room_of(module: str) -> str:
    """``g2g.data.synth`` -> ``data``; ``g2g`` -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"
