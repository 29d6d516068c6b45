"""The ``g2g`` command line. Thin: parse, build from config, call the module that does the work."""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import g2g
from g2g import registry
from g2g.bench.cli import add_parser as add_bench_parser
from g2g.config import ConfigError, field_docs, load_config, save_config, to_toml
from g2g.outputs import OutputPathError, beside, check_output

EXIT_USAGE = 2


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
    from g2g.experiment import ExperimentConfig  # lazy CLI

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
    # described from the sources: listing imports no component module (see registry.describe)
    rows = {k: [(n, registry.describe(k, n)) for n in registry.names(k)] for k in kinds}
    if args.json:  # every kind, also those with nothing registered yet
        print(json.dumps({k: [{"name": n, "description": d} for n, d in rows[k]] for k in kinds}, indent=2))
        return 0
    for kind in kinds:
        print(f"{kind}:")
        if not rows[kind]:
            print("  (none registered yet)")
        width = max((len(n) for n, _ in rows[kind]), default=0)
        for n, d in rows[kind]:
            print(f"  {n.ljust(width)}  {d}")
    return 0


def cmd_hands_show(args: argparse.Namespace) -> int:
    from g2g.hands import load_hand  # lazy CLI

    registry.get("hand", args.name, where="g2g hands show NAME")
    info = load_hand(args.name).describe()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    for key, value in info.items():
        if key == "mimic_joints":
            if value:
                print(f"mimic_joints ({len(value)}, no DoF of their own):")
                for jn, m in value.items():
                    print(f"  {jn:>12} = {m['multiplier']:g} * {m['parent']} {m['offset']:+g}")
            continue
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
    from g2g.hands.init import format_link_frames, write_draft  # lazy CLI

    from g2g.hands.init import parse_closing, parse_palm_frame

    check_output(args.out, "--out")  # a folder given for the spec file, or one that cannot be written
    draft = write_draft(args.urdf, args.out, name=args.name, force=args.force,
                        closing=parse_closing(args.closing), palm_frame=parse_palm_frame(args.palm_frame))
    print(format_link_frames(draft))
    fingers = ", ".join(f"{f} -> {links[-1]}" for f, links in draft.fingers.items())
    print(f"palm link {draft.palm_link!r}; fingers {fingers}; a {draft.handedness} hand")
    print(f"wrote {args.out} (hand {draft.name!r}): check the guesses, then `g2g hands check {args.out}`")
    return 0


def cmd_hands_check(args: argparse.Namespace) -> int:
    from g2g.hands.check import check_hand, format_results  # lazy CLI

    results = check_hand(args.spec)
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    else:
        print(format_results(results))
        failed = [r.name for r in results if not r.passed]
        print(f"{args.spec}: {'all checks pass' if not failed else 'failed: ' + ', '.join(failed)}")
    return 0 if all(r.passed for r in results) else 1


def cmd_objects_show(args: argparse.Namespace) -> int:
    from g2g.objects import load_object_set  # lazy CLI

    if args.sdf_grid < 0 or args.sdf_grid == 1:
        raise CLIError(f"--sdf-grid must be >= 2 (the lattice's nodes a side), got {args.sdf_grid}")
    cfg = _experiment_config(args, [f"objects.name={args.set_name}"] if args.set_name else [])
    if _maybe_print_config(args, cfg):
        return 0
    objects = load_object_set(cfg.objects)
    if args.decompose:  # each prints its own progress line on first use (CoACD, then cached)
        for obj in objects:
            obj.decomposition()
    if args.sdf_grid:  # the lattices that guidance, selection and the object-aware head read (built once, cached)
        from g2g.objects.sdfgrid import cached_grid_object

        for obj in objects:
            cached_grid_object(obj, args.sdf_grid)
    rows = objects.describe()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in getattr(objects, "report", []):  # per-file report of sets read from files
        if r["status"] != "ok":  # a skip reason names its file already
            detail = r["detail"] if r["detail"].startswith(r["file"]) else f"{r['file']}: {r['detail']}"
            print(f"{r['status']}: {detail}", file=sys.stderr)
    n_train = sum(1 for r in rows if r.get("split") == "train")
    print(f"object set {registry.name_of(cfg.objects, 'object_set')}: {len(rows)} objects ({n_train} train, {len(rows) - n_train} test)")
    for r in rows:
        extent = r.get("extent") or r.get("size")
        ext = "x".join(f"{100 * v:.1f}" for v in extent) + " cm" if isinstance(extent, (list, tuple)) else str(extent)
        parts = "convex parts: not yet" if r.get("convex_parts") is None else \
            f"convex parts: {r['convex_parts']} ({r['decomposition_s']:.1f} s)"
        vol = "" if r.get("volume_change") is None else f"volume {100 * r['volume_change']:+.1f} %"
        print(f"  {r['id']:<24} {str(r.get('shape', '')):<10} {ext:<22} {r.get('split', ''):<6} {vol:<16} {parts}")
    if any(r.get("volume_change") is not None for r in rows):
        print("volume: change of the prepared mesh against its hole-filled original (repair and simplification)")
    missing = sum(1 for r in rows if r.get("convex_parts") is None)
    if missing:
        print(f"{missing} objects have no cached convex decomposition: the first physics test of each runs CoACD "
              "(1-20 s for a non-convex mesh); --decompose does it now")
    return 0


def cmd_physics_test(args: argparse.Namespace) -> int:
    from g2g.physics.cli import physics_test_command  # lazy CLI

    cfg = _experiment_config(args, [f"objects.name={args.objects}"] if args.objects else [])
    if _maybe_print_config(args, cfg):
        return 0
    out = args.out or beside(args.grasps, args.grasps.stem + ".physics.jsonl")
    check_output(out, "--out")
    code = physics_test_command(args.hand, cfg.objects, args.grasps, cfg.physics, args.json, out)
    if out.exists():
        save_config(cfg, out.with_name(out.name.removesuffix(".jsonl") + ".config.toml"))
    return code


def cmd_physics_rejudge(args: argparse.Namespace) -> int:
    from g2g.data.rejudge import rejudge_command  # lazy CLI

    cfg = _experiment_config(args)
    if _maybe_print_config(args, cfg):
        return 0
    if args.out is not None:
        check_output(args.out, "--out", folder=True)
    return rejudge_command(args.root, args.out, cfg.physics, args.hands, args.require_strict, args.require_unanimous)


def cmd_data_synth(args: argparse.Namespace) -> int:
    from g2g.data.cli import synth_command  # lazy CLI

    from g2g.data.lock import parse_shard

    try:
        shard = parse_shard(args.shard) if args.shard is not None else None
    except ValueError as err:
        raise CLIError(str(err)) from None
    cfg = _experiment_config(args)
    if args.out is not None:  # before --print-config: it prints what would run
        cfg.data.root = str(args.out)
    if args.hands is not None:
        cfg.data.hands = list(args.hands)
    if _maybe_print_config(args, cfg):
        return 0
    check_output(cfg.data.root, "--out" if args.out is not None else "data.root", folder=True)  # before any pair
    code = synth_command(cfg.data, resume=not args.no_resume, objects=cfg.objects, physics_config=cfg.physics,
                         shard=shard)
    if code in (0, 1):  # the data root now holds what this config made
        save_config(cfg, Path(cfg.data.root) / "config.toml")
    return code


def cmd_data_show(args: argparse.Namespace) -> int:
    from g2g.data.cli import data_show_command  # lazy CLI

    return data_show_command(args.path, hand=args.hand)


def cmd_config(args: argparse.Namespace) -> int:
    from g2g.experiment import ExperimentConfig  # lazy CLI

    cfg = _experiment_config(args)
    if args.explain:  # documents the config as loaded (--config/--set pick the components)
        print("\n".join(config_help(ExperimentConfig, instance=cfg)))
        return 0
    sys.stdout.write(to_toml(cfg))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from g2g.method.cli import train_command  # lazy CLI
    from g2g.train.trainer import TrainingInterrupted

    cfg = _experiment_config(args)
    if _maybe_print_config(args, cfg):
        return 0
    check_output(cfg.output_dir, "output_dir", folder=True)
    try:
        return train_command(cfg, args.stage, role=args.hand)
    except TrainingInterrupted as stop:
        print(f"g2g train {args.stage}: stopped at step {stop.step}; checkpoint kept at {stop.checkpoint}; "
              "run the same command again to resume", file=sys.stderr)
        return 130


def cmd_translate(args: argparse.Namespace) -> int:
    from g2g.method.cli import TranslateError, translate_command  # lazy CLI
    from g2g.method.pretrained import PretrainedError
    from g2g.method.runs import RunError

    if args.pretrained and args.run is not None:
        raise CLIError("g2g translate: give --run RUN or --pretrained, not both")
    if not args.pretrained and args.run is None:
        raise CLIError("g2g translate: give --run RUN (a trained run) or --pretrained --source S --target T")
    if args.pretrained and not args.target:
        raise CLIError("g2g translate --pretrained: --target HAND is required (g2g pretrained list shows the pairs)")
    if not args.pretrained and (args.source or args.target or args.pretrained_dir):
        raise CLIError("g2g translate: --source, --target and --pretrained-dir go with --pretrained")
    check_output(args.out, "--out")
    if args.rerun:
        check_output(args.rerun, "--rerun")
    if args.physics:
        check_output(Path(args.out).with_suffix(".physics.jsonl"), "--out (its .physics.jsonl)")
    try:
        return translate_command(args.run, args.obs, args.out, samples=args.samples, steps=args.steps,
                                 physics=args.physics, device=args.device, seed=args.seed, rerun=args.rerun,
                                 pretrained=(args.source, args.target) if args.pretrained else None,
                                 pretrained_dir=args.pretrained_dir, refine_steps=args.refine_steps,
                                 guidance_steps=args.guidance_steps, candidates=args.candidates,
                                 select_contacts=args.select_contacts, sdf_grid=args.sdf_grid)
    except (TranslateError, RunError, PretrainedError) as err:
        raise CLIError(str(err)) from None


def cmd_serve(args: argparse.Namespace) -> int:
    from g2g import serve  # lazy CLI

    if args.stop:
        return serve.stop()
    if not args.idle_timeout > 0 or args.idle_timeout == float("inf"):
        raise CLIError(f"g2g serve: --idle-timeout must be a positive number of seconds, got {args.idle_timeout}")
    return serve.serve(main, idle_timeout=args.idle_timeout)


def cmd_pretrained_list(args: argparse.Namespace) -> int:
    from g2g.method.pretrained import PretrainedError, list_command  # lazy CLI

    try:
        return list_command(args.dir, json_out=args.json)
    except PretrainedError as err:
        raise CLIError(str(err)) from None


def cmd_pretrained_export(args: argparse.Namespace) -> int:
    from g2g.method.pretrained import PretrainedError, export_run  # lazy CLI
    from g2g.method.runs import RunError

    if args.dir is not None:
        check_output(args.dir, "--dir", folder=True)
    try:
        export_run(args.run, args.dir, note=args.note, fp32=args.fp32, data_root=args.data,
                   probe_objects=args.probe_objects, probe_grasps=args.probe_grasps)
    except (PretrainedError, RunError) as err:
        raise CLIError(str(err)) from None
    return 0


def cmd_pretrained_build(args: argparse.Namespace) -> int:
    from g2g.experiments.pretrained import build_command  # lazy CLI
    from g2g.method.pretrained import PretrainedError
    from g2g.method.runs import RunError

    try:
        return build_command(args.file, args.dir, smoke=args.smoke, root=args.out, workers=args.workers)
    except (PretrainedError, RunError) as err:
        raise CLIError(str(err)) from None


def cmd_pretrained_check(args: argparse.Namespace) -> int:
    from g2g.method.pretrained import PretrainedError, check_command  # lazy CLI

    if args.physics_workers is not None and args.physics_workers < 1:
        raise CLIError(f"g2g pretrained check: --physics-workers must be >= 1, got {args.physics_workers}")
    try:
        return check_command(args.source, args.target, args.dir, json_out=args.json, workers=args.physics_workers,
                             guidance_steps=args.guidance_steps, guidance_scale=args.guidance_scale,
                             candidates=args.candidates, sdf_grid=args.sdf_grid)
    except PretrainedError as err:
        raise CLIError(str(err)) from None


def cmd_data_observe(args: argparse.Namespace) -> int:
    from g2g.method.cli import TranslateError, observe_command  # lazy CLI

    cfg = _experiment_config(args)
    if _maybe_print_config(args, cfg):
        return 0
    from g2g.method.pretrained import PretrainedError

    if args.pretrained and not args.target:
        raise CLIError("g2g data observe --pretrained: --target HAND is required (the pair is --hand -> --target)")
    check_output(args.out, "--out")
    try:
        return observe_command(args.hand, args.grasps, args.out, args.rows, cfg,
                               pretrained_target=args.target if args.pretrained else None,
                               pretrained_dir=args.pretrained_dir)
    except (TranslateError, PretrainedError) as err:
        raise CLIError(str(err)) from None
def cmd_sweep(args: argparse.Namespace) -> int:
    from g2g.experiments.runner import default_root, format_plan, plan_sweep, run_sweep  # lazy CLI
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(args.file, smoke=args.smoke, base_preset=args.preset, extra=args.set)
    runs = sweep.only(args.only)
    root = args.out or default_root()
    if not args.dry_run:
        check_output(root, "--out", folder=True)
    if args.dry_run:
        print(format_plan(sweep, plan_sweep(sweep, runs, root), root))
        return 0
    outcome = run_sweep(sweep, runs, root, workers=args.workers)
    print(f"{len(outcome.runs_done)}/{len(runs)} runs finished ({len(outcome.ran)} stages run, "
          f"{len(outcome.reused)} reused) -> {root}")
    for sid, err in outcome.failed.items():
        print(f"failed: {sid}: {err}", file=sys.stderr)
    return 0 if outcome.ok else 1


def cmd_run(args: argparse.Namespace) -> int:
    """The whole pipeline of a sweep-format file (conf/quickstart.toml): run it, print its table, write an .rrd."""
    from g2g.experiments.report import report_command  # lazy CLI
    from g2g.experiments.runner import default_root, run_sweep
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(args.file, smoke=args.smoke)
    runs = sweep.only([])
    root = args.out or default_root()
    check_output(root, "--out", folder=True)
    outcome = run_sweep(sweep, runs, root, workers=1, data_base=args.out)  # --out X: the dataset too goes in X
    for sid, err in outcome.failed.items():
        print(f"failed: {sid}: {err}", file=sys.stderr)
    if not outcome.runs_done:
        return 1
    report_command(args.file, smoke=args.smoke, root=root)
    for name in outcome.runs_done:  # the first run (g2g's own, in the quickstart) goes into the viewer
        translations = _translations_of(root, sweep, name)
        if translations is not None:
            from g2g.viz.rerun_log import log_translations

            from g2g.experiments.runner import sweep_dir

            rrd = sweep_dir(sweep, Path(root)) / name / "translations.rrd"
            log_translations(translations, rrd)
            print(f"rerun recording of {name} -> {rrd} (open it: g2g view {rrd.parent})")
            break
    return 0 if outcome.ok else 1


def _translations_of(root: Path, sweep: Any, run_name: str) -> Path | None:
    """The translations folder of a finished run (its translate stage's, from stages.json), or None."""
    from g2g.experiments.runner import sweep_dir  # lazy CLI

    stages = sweep_dir(sweep, Path(root)) / run_name / "stages.json"
    if not stages.exists():
        return None
    entry = json.loads(stages.read_text()).get("translate")
    folder = Path(entry["dir"]) / "translations" if entry else None
    return folder if folder is not None and folder.is_dir() else None


def cmd_eval(args: argparse.Namespace) -> int:
    from g2g.eval.cli import eval_command  # lazy CLI

    extra = []
    if args.run and args.config is None and (Path(args.run) / "config.toml").exists():
        args.config = Path(args.run) / "config.toml"
    cfg = _experiment_config(args, extra)
    if _maybe_print_config(args, cfg):
        return 0
    return eval_command(cfg, run=args.run, grasps=args.grasps, source_grasps=args.source_grasps,
                        source_hand=args.source_hand, target_hand=args.target_hand, out=args.out,
                        oracle=args.oracle, json_out=args.json, rerun=_rerun_logger() if args.rerun else None)


def _rerun_logger() -> Any:
    from g2g.viz.rerun_log import log_translations  # lazy CLI

    return log_translations


def cmd_refine(args: argparse.Namespace) -> int:
    from g2g.method.refine import RefineError, refine_command  # lazy CLI

    if args.config is None and (Path(args.source) / "config.toml").exists():
        args.config = Path(args.source) / "config.toml"
    cfg = _experiment_config(args)
    if _maybe_print_config(args, cfg):
        return 0
    check_output(args.out, "--out", folder=True)
    try:
        return refine_command(cfg, args.source, args.out, steps=args.steps, device=args.device)
    except RefineError as err:
        raise CLIError(str(err)) from None


def cmd_report(args: argparse.Namespace) -> int:
    from g2g.experiments.report import report_command  # lazy CLI

    if args.out is not None:
        check_output(args.out, "--out", folder=True)
    return report_command(args.source, out=args.out, smoke=args.smoke, root=args.root)


def cmd_judges(args: argparse.Namespace) -> int:
    from g2g.experiments.judges import JudgeError, judges_command  # lazy CLI
    from g2g.experiments.runner import default_root

    try:
        return judges_command(args.file, args.engine, args.out or default_root(), engine_sets=args.engine_set,
                              smoke=args.smoke, only=args.only, preset=args.preset, sets=args.set,
                              workers=args.workers)
    except JudgeError as err:
        raise CLIError(str(err)) from None


def cmd_view(args: argparse.Namespace) -> int:
    from g2g.viz.rerun_log import view_command  # lazy CLI

    if args.out is not None:
        check_output(args.out, "--out")

    return view_command(args.target, out=args.out, serve=args.serve, spawn=args.spawn, port=args.port,
                        log_only=args.log_only)


# ----------------------------------------------------------------------------- parser


def _add_hands_commands(sub: Any) -> None:
    """g2g's hand models: show, init (draft a spec from a URDF), check."""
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
    p.add_argument("--closing", action="append", metavar="JOINT=+|-", default=None,
                   help="the side JOINT closes the hand to, overriding the inference (repeatable; JOINT=0: no part)")
    p.add_argument("--palm-frame", default=None, metavar="'z=X,Y,Z [y=X,Y,Z] [origin=X,Y,Z]'",
                   help="palm frame axes / origin in palm_link coordinates, overriding the inference")
    p.set_defaults(func=cmd_hands_init)
    p = hands.add_parser("check", help="run every check of a hand spec (FK, palm frame, collisions, contacts, limits)")
    p.add_argument("spec", help="hand spec .toml path or registered hand name")
    p.add_argument("--json", action="store_true", help="results as JSON")
    p.set_defaults(func=cmd_hands_check)


def _add_objects_commands(sub: Any) -> None:
    """g2g's object sets: show (and prepare ahead)."""
    objects = sub.add_parser("objects", help="object sets").add_subparsers(dest="objects_command", metavar="ACTION", required=True)
    p = objects.add_parser("show", help="list a set's objects with sizes, split and convex decomposition")
    p.add_argument("set_name", metavar="SET", nargs="?", help="registered object set (default: the config's)")
    p.add_argument("--json", action="store_true", help="JSON list")
    p.add_argument("--decompose", action="store_true", help="compute missing convex decompositions now (cached)")
    p.add_argument("--sdf-grid", type=int, default=0, metavar="N",
                   help="build missing N^3 SDF lattices of the mesh objects now (cached; guidance.sdf_grid reads them)")
    _add_config_args(p)
    p.set_defaults(func=cmd_objects_show)


def _add_physics_commands(sub: Any) -> None:
    """g2g's the physics test: test a grasps file, rejudge a data root."""
    physics = sub.add_parser("physics", help="physics success test").add_subparsers(dest="physics_command", metavar="ACTION", required=True)
    p = physics.add_parser("test", help="run the six-push test on a grasps file")
    p.add_argument("--hand", required=True, help="registered hand name")
    p.add_argument("--objects", default=None, help="object set name (default: the config's)")
    p.add_argument("--grasps", type=Path, required=True, help="grasps file (npz, see docs)")
    p.add_argument("--out", type=Path, default=None, help="records file to write (JSON lines)")
    p.add_argument("--json", action="store_true", help="print records as JSON")
    _add_config_args(p)
    p.set_defaults(func=cmd_physics_test)

    p = physics.add_parser("rejudge", help="re-judge a data root's stored grasps with the current physics test")
    p.add_argument("root", type=Path, help="data root (manifest.json + grasps/)")
    p.add_argument("--out", type=Path, default=None, help="data root to write (default: rewrite ROOT in place)")
    p.add_argument("--hands", nargs="+", default=None, help="only these hands")
    p.add_argument("--require-strict", action="store_true", help="mark only strictly successful grasps valid")
    p.add_argument("--require-unanimous", action="store_true",
                   help="mark valid only grasps whose every ensemble run passed (needs --set physics.ensemble=5 or another odd k >= 3)")
    _add_config_args(p)
    p.set_defaults(func=cmd_physics_rejudge)


def _add_data_commands(sub: Any) -> None:
    """g2g's grasp datasets: synth, show, observe."""
    data = sub.add_parser("data", help="grasp datasets").add_subparsers(dest="data_command", metavar="ACTION", required=True)
    p = data.add_parser("synth", help="synthesise a physics-checked grasp dataset")
    p.add_argument("--out", type=Path, default=None, help="dataset folder (overrides data.root, default data/g2g-default)")
    p.add_argument("--hands", nargs="+", default=None,
                   help="hand names or spec paths (overrides data.hands, default: human allegro shadow)")
    p.add_argument("--no-resume", action="store_true", help="redo (hand, object) pairs that are already done")
    p.add_argument("--shard", default=None, metavar="I/N",
                   help="only the I-th of N shares of the (hand, object) pairs, 0 <= I < N (shards on many machines "
                        "fill one shared --out; docs/DATASET.md)")
    _add_config_args(p)
    p.set_defaults(func=cmd_data_synth)
    p = data.add_parser("show", help="summarise a data root, a grasp .npz (a dataset pair, translate's output, an "
                                        "observation) or a MultiGripperGrasp .json")
    p.add_argument("path", type=Path, help="data root, grasp file, or MultiGripperGrasp JSON")
    p.add_argument("--hand", default=None, help="hand of a MultiGripperGrasp file (default: from its name)")
    p.set_defaults(func=cmd_data_show)

    p = data.add_parser("observe", help="write an observation file (g2g translate --obs) from stored grasps")
    p.add_argument("--hand", required=True, help="hand of the grasps file")
    p.add_argument("--grasps", type=Path, required=True, help="a dataset grasps .npz (data/ROOT/grasps/HAND/OBJECT.npz)")
    p.add_argument("--rows", default=None, help="rows to observe: START:END or a comma list (default: the first 8)")
    p.add_argument("--out", type=Path, required=True, help="observation .npz to write")
    p.add_argument("--pretrained", action="store_true",
                   help="observe with the settings of the pretrained --hand -> --target pair (for translate --pretrained)")
    p.add_argument("--target", default=None, help="with --pretrained: the pair's target hand")
    p.add_argument("--pretrained-dir", type=Path, default=None,
                   help="pretrained package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    _add_config_args(p)
    p.set_defaults(func=cmd_data_observe)


def _add_training_commands(sub: Any) -> None:
    """g2g's training and serving: train a stage, keep a warm g2g serve."""
    p = sub.add_parser("train", help="train a stage: vae (both hands), objects, bridge, diffusion (resumable)")
    p.add_argument("stage", choices=["vae", "objects", "bridge", "diffusion"], help="which stage to train")
    p.add_argument("--hand", choices=["both", "source", "target"], default="both", help="vae: which hand(s)")
    _add_config_args(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("serve", help="keep a warm process that runs g2g translate calls (a call after the first "
                       "skips start-up)")
    p.add_argument("--idle-timeout", type=float, default=900.0, metavar="S",
                   help="exit after S seconds without a call (default 900)")
    p.add_argument("--stop", action="store_true", help="ask the running g2g serve to exit")
    p.set_defaults(func=cmd_serve)


def _add_translate_commands(sub: Any) -> None:
    """g2g's translate observed grasps with a run or a pretrained pair."""
    p = sub.add_parser("translate", help="translate observed source grasps with a trained run or a pretrained bridge")
    p.add_argument("--run", type=Path, default=None, help="run folder (output_dir holding bridge/, or the stage folder)")
    p.add_argument("--pretrained", action="store_true", help="use the pretrained --source -> --target bridge instead of --run")
    p.add_argument("--source", default=None, help="with --pretrained: source hand (default: the observation's)")
    p.add_argument("--target", default=None, help="with --pretrained: target hand")
    p.add_argument("--pretrained-dir", type=Path, default=None,
                   help="pretrained package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    p.add_argument("--obs", type=Path, required=True, help="observation .npz (see `g2g data observe`)")
    p.add_argument("--out", type=Path, required=True, help="translated grasps .npz to write")
    p.add_argument("--samples", type=int, default=1, help="target grasps per source grasp (default 1)")
    p.add_argument("--steps", type=int, default=None, help="integration steps (default: the run's sampler)")
    p.add_argument("--physics", action="store_true", help="also run the six-push test (needs object_id in the file)")
    p.add_argument("--guidance-steps", type=int, default=None, metavar="K",
                   help="physics-guided sampling (beyond the paper): the last K sampler steps follow the penetration "
                        "and contact-distance energy through the decoder (needs the object; default: a pretrained "
                        "pair's own [guidance] steps, 0 = off for a run)")
    p.add_argument("--candidates", type=int, default=None, metavar="K",
                   help="best of K (beyond the paper): draw K candidates per sample and keep the one of lowest "
                        "contact energy (needs the object; default: a pretrained pair's own [guidance] candidates, "
                        "1 = off for a run)")
    p.add_argument("--select-contacts", type=int, default=None, metavar="N",
                   help="with --candidates: score the contact distance over the N contacts nearest the surface "
                        "(default: [guidance] select_contacts, else num_contacts; the pairs use 8)")
    p.add_argument("--sdf-grid", type=int, default=None, metavar="N",
                   help="guided steps, best of K and refinement ask an N^3 lattice of the object's SDF, cached under "
                        "G2G_CACHE, instead of the exact mesh SDF (default: [guidance] / [refine] sdf_grid; 0 = exact; "
                        "the pairs' guidance uses 64)")
    p.add_argument("--refine-steps", type=int, default=0, metavar="N",
                   help="tighten each translated grasp on the object with N gradient steps (beyond the paper; "
                        "needs object_id in the file; default 0: off)")
    p.add_argument("--device", default="auto", help="torch device (default auto)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="also write a Rerun recording: object, source hand, each sample's bridge trajectory")
    p.set_defaults(func=cmd_translate)


def _add_pretrained_commands(sub: Any) -> None:
    """g2g's the pretrained package: list, export, build, check."""
    pretrained = sub.add_parser("pretrained", help="pretrained checkpoints: list, export a run, build all").add_subparsers(
        dest="pretrained_command", metavar="ACTION", required=True)
    p = pretrained.add_parser("list", help="the pretrained (source, target) pairs, their files and sizes")
    p.add_argument("--dir", type=Path, default=None, help="package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    p.add_argument("--json", action="store_true", help="print index.json")
    p.set_defaults(func=cmd_pretrained_list)
    p = pretrained.add_parser("export", help="write a trained bridge run's inference weights into the package")
    p.add_argument("--run", type=Path, required=True, help="bridge stage folder, output_dir holding bridge/, or a sweep run folder")
    p.add_argument("--dir", type=Path, default=None, help="package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    p.add_argument("--note", default="", help="free text stored with the pair (e.g. the cost and the training)")
    p.add_argument("--fp32", action="store_true", help="store float32 (default: float16 matrices, checked against the run)")
    p.add_argument("--data", type=Path, default=None, help="data root for the held-out probe grasps (default: the run's)")
    p.add_argument("--probe-objects", type=int, default=8, help="test objects in the probe (default 8)")
    p.add_argument("--probe-grasps", type=int, default=8, help="source grasps per probe object (default 8)")
    p.set_defaults(func=cmd_pretrained_export)
    p = pretrained.add_parser("build", help="train (a sweep file, resumable) and export every run: the one regeneration command")
    p.add_argument("file", type=Path, help="sweep file (sweeps/pretrained.toml)")
    p.add_argument("--dir", type=Path, default=None, help="package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    p.add_argument("--smoke", action="store_true", help="the sweep's tiny [smoke] variant")
    p.add_argument("--out", type=Path, default=None, help="runs root (default $G2G_RUNS or ./runs)")
    p.add_argument("--workers", type=int, default=1, help="stages run in parallel worker processes (default 1)")
    p.set_defaults(func=cmd_pretrained_build)
    p = pretrained.add_parser("check", help="translate each pair's held-out probe (unrefined, seed 0) and judge it")
    p.add_argument("--source", default=None, help="only the pairs from this hand")
    p.add_argument("--target", default=None, help="only the pairs to this hand")
    p.add_argument("--dir", type=Path, default=None, help="package folder (default $G2G_PRETRAINED or g2g/pretrained/)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object per pair: source, target, grasps, success, strict_success (counts)")
    p.add_argument("--physics-workers", type=int, default=None, help="physics test processes (default: physics.workers)")
    p.add_argument("--guidance-steps", type=int, default=None, metavar="K",
                   help="physics-guided sampling (beyond the paper): guide the last K sampler steps (default: the "
                        "pair's own [guidance] steps; 0 = off, the paper's sampler)")
    p.add_argument("--guidance-scale", type=float, default=None, metavar="S",
                   help="guided step length per unit time (default: the pair's guidance.scale)")
    p.add_argument("--candidates", type=int, default=None, metavar="K",
                   help="best of K (beyond the paper): K draws per probe grasp, the lowest contact energy judged "
                        "(default: the pair's own [guidance] candidates; 1 = off)")
    p.add_argument("--sdf-grid", type=int, default=None, metavar="N",
                   help="guided steps and best of K ask an N^3 lattice of the object's SDF (default: the pair's own "
                        "[guidance] sdf_grid; 0 = the exact SDF)")
    p.set_defaults(func=cmd_pretrained_check)


def _add_experiments_commands(sub: Any) -> None:
    """g2g's experiments: sweep, run, eval, refine, report, judges."""
    p = sub.add_parser("sweep", help="run a sweep file (sweeps/*.toml): shared stages once, resumable")
    p.add_argument("file", type=Path, help="sweep file, e.g. sweeps/table2.toml")
    p.add_argument("--dry-run", action="store_true", help="print each run's differences and shared stages; run nothing")
    p.add_argument("--only", nargs="+", default=[], metavar="NAME", help="only these runs, rows or columns")
    p.add_argument("--workers", type=int, default=1, help="stages run in parallel worker processes (default 1)")
    p.add_argument("--smoke", action="store_true", help="the file's small [smoke] variant (what CI runs)")
    p.add_argument("--out", type=Path, default=None, help="output root (default $G2G_RUNS or ./runs)")
    p.add_argument("--preset", type=Path, default=None,
                   help="replace the file's base preset (e.g. conf/cpu.toml: the table at CPU scale; use another --out)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override after the file's own, repeatable")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("run", help="the whole pipeline of a sweep-format file, e.g. conf/quickstart.toml")
    p.add_argument("file", type=Path, help="sweep-format file (conf/quickstart.toml)")
    p.add_argument("--smoke", action="store_true", help="the file's small [smoke] variant")
    p.add_argument("--out", type=Path, default=None, help="output root (default $G2G_RUNS or ./runs)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("eval", help="score translated grasps with every metric (and the oracle)")
    p.add_argument("--run", type=Path, default=None, help="run folder: reads RUN/translations/*.npz")
    p.add_argument("--grasps", type=Path, default=None, help="translated grasps (physics-test npz layout)")
    p.add_argument("--source-grasps", type=Path, default=None, help="their source grasps (same layout; K = rows ratio)")
    p.add_argument("--source-hand", default=None, help="source hand (default: the config's)")
    p.add_argument("--target-hand", default=None, help="target hand (default: the config's)")
    p.add_argument("--out", type=Path, default=None, help="folder for metrics.json and records.jsonl")
    p.add_argument("--oracle", action=argparse.BooleanOptionalAction, default=None,
                   help="also score the oracle (default: eval.oracle; needs the data root)")
    p.add_argument("--json", action="store_true", help="print the metrics JSON")
    p.add_argument("--rerun", action="store_true", help="also write OUT/translations.rrd with each grasp's verdict")
    _add_config_args(p)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("refine", help="refine stored translations on their objects (test-time refinement), for g2g eval")
    p.add_argument("source", type=Path, help="run folder (reads SOURCE/translations/*.npz) or a translations folder")
    p.add_argument("--out", type=Path, required=True, help="folder for OUT/translations/*.npz and OUT/config.toml")
    p.add_argument("--steps", type=int, default=None, help="refinement steps (default: refine.steps of the config)")
    p.add_argument("--device", default="cpu", help="torch device of the refinement (default cpu)")
    _add_config_args(p)
    p.set_defaults(func=cmd_refine)

    p = sub.add_parser("report", help="paper tables (markdown, CSV, PNG) from a sweep file or a folder of metrics JSON")
    p.add_argument("source", type=Path, help="sweep file or folder of metrics JSON")
    p.add_argument("--out", type=Path, default=None, help="report folder (default: beside the runs)")
    p.add_argument("--smoke", action="store_true", help="the sweep's smoke variant")
    p.add_argument("--root", type=Path, default=None, help="runs root of the sweep (default $G2G_RUNS or ./runs)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("judges", help="judge a sweep's evaluated translations again with another physics engine; "
                                      "each run's verdict agreement")
    p.add_argument("file", type=Path, help="sweep file whose runs were evaluated (g2g sweep FILE)")
    p.add_argument("--engine", required=True, help="the second judge: a physics_engine (sapien, mujoco, mujoco_warp)")
    p.add_argument("--engine-set", action="append", default=[], metavar="KEY=VALUE",
                   help="the second judge's [physics] override, repeatable: --engine-set mujoco.impratio=30")
    p.add_argument("--only", nargs="+", default=[], metavar="NAME", help="only these runs, rows or columns")
    p.add_argument("--out", type=Path, default=None, help="runs root of the sweep (default $G2G_RUNS or ./runs)")
    p.add_argument("--preset", type=Path, default=None, help="the sweep's --preset, if it ran with one")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="the sweep's --set, if it ran with any")
    p.add_argument("--smoke", action="store_true", help="the file's [smoke] variant")
    p.add_argument("--workers", type=int, default=None, help="physics processes (default: physics.workers)")
    p.set_defaults(func=cmd_judges)


def _add_view_commands(sub: Any) -> None:
    """g2g's the Rerun viewer."""
    p = sub.add_parser("view", help="open a run's Rerun recording (.rrd), or log a translations file into one")
    p.add_argument("target", type=Path, help="run folder, .rrd file, or translations .npz / folder")
    p.add_argument("--out", type=Path, default=None, help=".rrd to write when logging (default RUN/translations.rrd)")
    p.add_argument("--serve", action="store_true", help="serve the web viewer on loopback instead of spawning")
    p.add_argument("--spawn", action="store_true", help="spawn the native viewer")
    p.add_argument("--port", type=int, default=9090, help="web viewer port with --serve")
    p.add_argument("--log-only", action="store_true", help="write the .rrd and exit without opening a viewer")
    p.set_defaults(func=cmd_view)


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: each group of subcommands is added by its own function above."""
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

    _add_hands_commands(sub)
    _add_objects_commands(sub)
    _add_physics_commands(sub)
    _add_data_commands(sub)
    _add_training_commands(sub)
    _add_translate_commands(sub)
    _add_pretrained_commands(sub)
    _add_experiments_commands(sub)
    _add_view_commands(sub)
    add_bench_parser(sub)
    return parser


EXIT_INTERRUPTED = 130


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors that mean bad input (a file, key or argument): one line, exit 2."""
    from g2g.data.storage import DatasetError  # lazy CLI
    from g2g.eval.evaluate import EvalError
    from g2g.hands.spec import HandSpecError
    from g2g.method.cli import TranslateError
    from g2g.method.pretrained import PretrainedError
    from g2g.method.runs import RunError
    from g2g.objects.base import ObjectSetError
    from g2g.physics.cli import GraspFileError
    from g2g.runtime import DeviceError
    from g2g.train.trainer import CheckpointError

    return (ConfigError, registry.RegistryError, CLIError, FileNotFoundError, DatasetError, ObjectSetError, HandSpecError,
            OutputPathError, RunError, TranslateError, PretrainedError, EvalError, GraspFileError, DeviceError,
            CheckpointError, IsADirectoryError, NotADirectoryError, PermissionError, UnicodeDecodeError)


def _relax_required(parser: argparse.ArgumentParser) -> None:
    """--print-config needs none of a subcommand's other arguments: make them all optional."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _relax_required(sub)
        elif action.required or (not action.option_strings and action.nargs is None):
            action.required = False
            if not action.option_strings:
                action.nargs = "?"


def main(argv: Sequence[str] | None = None) -> int:
    if argv is None:  # the command line (not a call from Python, nor the server's own): a running g2g serve takes it
        from g2g.serve import forward  # light: stdlib only, before any command's imports

        code = forward(sys.argv[1:])
        if code is not None:
            return code
    try:
        code = _main(argv)
        sys.stdout.flush()  # a full disk or a closed pipe shows here, not in an interpreter-exit traceback
        return code
    except BrokenPipeError:  # output piped into `head`: end quietly
        _silence_stdout()
        return 0
    except OSError as err:
        if not _is_stdout_error(err):
            raise
        _silence_stdout()
        print(f"g2g: error: cannot write the output: {err.strerror or err}", file=sys.stderr)
        return EXIT_USAGE


def _is_stdout_error(err: OSError) -> bool:
    """An error writing to stdout (no file name: a file the command writes would be named)."""
    return err.filename is None and err.errno in (errno.ENOSPC, errno.EIO, errno.EBADF, errno.EDQUOT)


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the flush at interpreter exit cannot fail again."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # stdout replaced by an object without a file descriptor (tests)
        pass


def _main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--print-config" in argv:
        _relax_required(parser)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head` and closed: not an error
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
