"""The ``g2g`` command line. Thin: parse, build from config, call the module that does the work."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import g2g
from g2g import registry
from g2g.config import ConfigError, field_docs, load_config, save_config, to_toml

# Subcommands that later pieces of the roadmap fill in. Each says so and exits non-zero until then.
_NOT_YET: dict[str, str] = {
    "train": "VAE and bridge training",
    "translate": "grasp translation with a trained model",
    "eval": "evaluation runs over a test split",
    "sweep": "ablation sweeps from sweeps/*.toml",
    "report": "paper tables from finished runs",
    "view": "Rerun viewer logging of bridge trajectories",
    "bench": "the benchmark suite (run the scripts in bench/ meanwhile)",
}

EXIT_USAGE = 2
EXIT_NOT_IMPLEMENTED = 3


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


# ----------------------------------------------------------------------------- config plumbing


def _add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", "-c", type=Path, default=None, help="TOML preset (e.g. conf/tiny.toml)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="dotted override, repeatable: --set bridge.sigma=0.01",
    )
    parser.add_argument("--print-config", action="store_true", help="print the fully resolved config as TOML and exit")


def _experiment_config(args: argparse.Namespace, extra: Sequence[str] = ()) -> Any:
    from g2g.experiment import ExperimentConfig

    return load_config(ExperimentConfig, args.config, list(extra) + list(args.overrides))


def _maybe_print_config(args: argparse.Namespace, cfg: Any) -> bool:
    if getattr(args, "print_config", False):
        sys.stdout.write(to_toml(cfg))
        return True
    return False


def config_help(cls: type, prefix: str = "", instance: Any = None) -> list[str]:
    """'key: doc' lines for every field of a config tree (field docstrings become help)."""
    lines: list[str] = []
    docs = field_docs(cls)
    instance = instance if instance is not None else cls()
    for fld in dataclasses.fields(cls):
        key = f"{prefix}{fld.name}"
        value = getattr(instance, fld.name)
        if dataclasses.is_dataclass(value):
            lines.append(f"  [{key}] {docs.get(fld.name, '')}")
            lines.extend(config_help(type(value), key + ".", value))
        else:
            lines.append(f"  {key} = {value!r}: {docs.get(fld.name, '')}")
    return lines


# ----------------------------------------------------------------------------- commands


def cmd_list(args: argparse.Namespace) -> int:
    kinds = [args.kind] if args.kind else list(registry.KINDS)
    rows = [e for k in kinds for e in registry.entries(k)]
    if args.json:
        print(json.dumps([{"kind": e.kind, "name": e.name, "description": e.description} for e in rows], indent=2))
        return 0
    for kind in kinds:
        group = [e for e in rows if e.kind == kind]
        print(f"{kind}:")
        if not group:
            print("  (none registered yet)")
        width = max((len(e.name) for e in group), default=0)
        for e in group:
            print(f"  {e.name.ljust(width)}  {e.description}")
    return 0


def cmd_hands_show(args: argparse.Namespace) -> int:
    from g2g.hands import load_hand

    registry.get("hand", args.name, where="g2g hands show NAME")
    info = load_hand(args.name).describe()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    for key, value in info.items():
        if isinstance(value, list) and value and isinstance(value[0], (list, tuple)) and key == "joint_limits":
            print(f"{key}:")
            for jn, lim in zip(info.get("joint_names", []), value):
                print(f"  {jn:>12}  [{lim[0]:+.3f}, {lim[1]:+.3f}]")
        elif isinstance(value, list):
            print(f"{key} ({len(value)}): {', '.join(map(str, value))}")
        else:
            print(f"{key}: {value}")
    return 0


def cmd_hands_init(args: argparse.Namespace) -> int:
    from g2g.hands.init import format_link_frames, write_draft

    draft = write_draft(args.urdf, args.out, name=args.name, force=args.force)
    print(format_link_frames(draft))
    fingers = ", ".join(f"{f} -> {links[-1]}" for f, links in draft.fingers.items())
    print(f"palm link {draft.palm_link!r}; fingers {fingers}; a {draft.handedness} hand")
    print(f"wrote {args.out} (hand {draft.name!r}): check the guesses, then `g2g hands check {args.out}`")
    return 0


def cmd_hands_check(args: argparse.Namespace) -> int:
    from g2g.hands.check import check_hand, format_results

    results = check_hand(args.spec)
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    else:
        print(format_results(results))
        failed = [r.name for r in results if not r.passed]
        print(f"{args.spec}: {'all checks pass' if not failed else 'failed: ' + ', '.join(failed)}")
    return 0 if all(r.passed for r in results) else 1


def cmd_objects_show(args: argparse.Namespace) -> int:
    from g2g.objects import load_object_set

    cfg = _experiment_config(args, [f"objects.name={args.set_name}"] if args.set_name else [])
    if _maybe_print_config(args, cfg):
        return 0
    objects = load_object_set(cfg.objects)
    rows = objects.describe()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in getattr(objects, "report", []):  # per-file report of sets read from files
        if r["status"] != "ok":
            print(f"{r['status']}: {r['file']}: {r['detail']}", file=sys.stderr)
    n_train = sum(1 for r in rows if r.get("split") == "train")
    print(f"object set {registry.name_of(cfg.objects, 'object_set')}: {len(rows)} objects ({n_train} train, {len(rows) - n_train} test)")
    for r in rows:
        extent = r.get("extent") or r.get("size")
        ext = "x".join(f"{100 * v:.1f}" for v in extent) + " cm" if isinstance(extent, (list, tuple)) else str(extent)
        print(f"  {r['id']:<24} {str(r.get('shape', '')):<10} {ext:<22} {r.get('split', '')}")
    return 0


def cmd_physics_test(args: argparse.Namespace) -> int:
    from g2g.physics.cli import physics_test_command

    cfg = _experiment_config(args, [f"objects.name={args.objects}"] if args.objects else [])
    if _maybe_print_config(args, cfg):
        return 0
    out = args.out or args.grasps.with_name(args.grasps.stem + ".physics.jsonl")
    code = physics_test_command(args.hand, cfg.objects, args.grasps, cfg.physics, args.json, out)
    if out.exists():
        save_config(cfg, out.with_name(out.name.removesuffix(".jsonl") + ".config.toml"))
    return code


def cmd_data_synth(args: argparse.Namespace) -> int:
    from g2g.data.cli import synth_command

    cfg = _experiment_config(args)
    if _maybe_print_config(args, cfg):
        return 0
    if args.out is not None:
        cfg.data.root = str(args.out)
    if args.hands is not None:
        cfg.data.hands = list(args.hands)
    code = synth_command(cfg.data, resume=not args.no_resume, objects=cfg.objects, physics_config=cfg.physics)
    if code in (0, 1):  # the data root now holds what this config made
        save_config(cfg, Path(cfg.data.root) / "config.toml")
    return code


def cmd_data_show(args: argparse.Namespace) -> int:
    from g2g.data.cli import data_show_command

    return data_show_command(args.path, hand=args.hand)


def cmd_config(args: argparse.Namespace) -> int:
    from g2g.experiment import ExperimentConfig

    cfg = _experiment_config(args)
    if args.explain:  # documents the config as loaded (--config/--set pick the components)
        print("\n".join(config_help(ExperimentConfig, instance=cfg)))
        return 0
    sys.stdout.write(to_toml(cfg))
    return 0


def _not_yet(name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        print(f"g2g {name}: not implemented yet ({_NOT_YET[name]} lands in a later milestone)", file=sys.stderr)
        return EXIT_NOT_IMPLEMENTED

    return run


# ----------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="g2g", description="Dexterous grasp translation between hands (Grasp2Grasp).")
    parser.add_argument("--version", action="version", version=f"g2g {g2g.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("list", help="list registered components")
    p.add_argument("kind", nargs="?", choices=registry.KINDS, help="only this kind")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("config", help="print the resolved experiment config (or --explain its fields)")
    _add_config_args(p)
    p.add_argument("--explain", action="store_true", help="list every key with its documentation")
    p.set_defaults(func=cmd_config)

    hands = sub.add_parser("hands", help="hand models").add_subparsers(dest="hands_command", metavar="ACTION", required=True)
    p = hands.add_parser("show", help="print a hand's kinematic summary")
    p.add_argument("name", help="registered hand name (g2g list hand) or a hand spec .toml path")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=cmd_hands_show)
    p = hands.add_parser("init", help="draft a hand spec from a URDF (guesses written as comments)")
    p.add_argument("urdf", type=Path, help="the hand's URDF")
    p.add_argument("--out", type=Path, required=True, help="spec file to write, e.g. my_hand.toml")
    p.add_argument("--name", default=None, help="hand name (default: the URDF's robot name)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.set_defaults(func=cmd_hands_init)
    p = hands.add_parser("check", help="run every check of a hand spec (FK, palm frame, collisions, contacts, limits)")
    p.add_argument("spec", help="hand spec .toml path or registered hand name")
    p.add_argument("--json", action="store_true", help="results as JSON")
    p.set_defaults(func=cmd_hands_check)

    objects = sub.add_parser("objects", help="object sets").add_subparsers(dest="objects_command", metavar="ACTION", required=True)
    p = objects.add_parser("show", help="list a set's objects with sizes and split")
    p.add_argument("set_name", metavar="SET", nargs="?", help="registered object set (default: the config's)")
    p.add_argument("--json", action="store_true", help="JSON list")
    _add_config_args(p)
    p.set_defaults(func=cmd_objects_show)

    physics = sub.add_parser("physics", help="physics success test").add_subparsers(dest="physics_command", metavar="ACTION", required=True)
    p = physics.add_parser("test", help="run the six-push test on a grasps file")
    p.add_argument("--hand", required=True, help="registered hand name")
    p.add_argument("--objects", default=None, help="object set name (default: the config's)")
    p.add_argument("--grasps", type=Path, required=True, help="grasps file (npz, see docs)")
    p.add_argument("--out", type=Path, default=None, help="records file to write (JSON lines)")
    p.add_argument("--json", action="store_true", help="print records as JSON")
    _add_config_args(p)
    p.set_defaults(func=cmd_physics_test)

    data = sub.add_parser("data", help="grasp datasets").add_subparsers(dest="data_command", metavar="ACTION", required=True)
    p = data.add_parser("synth", help="synthesise a physics-checked grasp dataset")
    p.add_argument("--out", type=Path, default=None, help="dataset folder (overrides data.root, default data/g2g-default)")
    p.add_argument("--hands", nargs="+", default=None,
                   help="hand names or spec paths (overrides data.hands, default: human allegro shadow)")
    p.add_argument("--no-resume", action="store_true", help="redo (hand, object) pairs that are already done")
    _add_config_args(p)
    p.set_defaults(func=cmd_data_synth)
    p = data.add_parser("show", help="summarise a data root, a grasp .npz or a MultiGripperGrasp .json")
    p.add_argument("path", type=Path, help="data root, grasp file, or MultiGripperGrasp JSON")
    p.add_argument("--hand", default=None, help="hand of a MultiGripperGrasp file (default: from its name)")
    p.set_defaults(func=cmd_data_show)

    for name, what in _NOT_YET.items():
        p = sub.add_parser(name, help=f"{what} (not implemented yet)")
        p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        p.set_defaults(func=_not_yet(name))
    return parser


EXIT_INTERRUPTED = 130


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors that mean bad input (a file, key or argument): one line, exit 2."""
    from g2g.data.storage import DatasetError
    from g2g.hands.spec import HandSpecError
    from g2g.objects.base import ObjectSetError

    return (ConfigError, registry.RegistryError, CLIError, FileNotFoundError, DatasetError, ObjectSetError, HandSpecError)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command not in _NOT_YET:  # placeholders accept any arguments until they land
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"g2g {args.command}: interrupted; every finished file was kept (re-run the same command to resume)",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except _user_errors() as err:
        print(f"g2g: error: {err}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
