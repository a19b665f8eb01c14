"""The ``clickdiff-lite`` command line.

Subcommands (each is a thin wrapper over a library function, so notebooks and the CLI share one code path)::

    clickdiff-lite info                      versions, the hand model in use, the data folders found
    clickdiff-lite demo [--out DIR]          the main job: clicks on a built-in object -> grasps (HTML + PNG)
                        [--object my.ply --clicks my_clicks.json]   ... or on your own mesh, your saved clicks
    clickdiff-lite make-data [...]           synthesise the bundled dataset into data_samples/
    clickdiff-lite train --module semantic|contact --preset quick|paper --data synthetic|grab
    clickdiff-lite sample [...]              generate grasps for an object and an SCM
    clickdiff-lite eval --data synthetic|grab --split test [--json FILE]
    clickdiff-lite ablate --table condition|dual|losses|sampling|all [--seeds 2] [--json FILE]
"""
from __future__ import annotations

import argparse
import logging
import sys
from typing import Callable, Sequence

from .errors import ClickDiffError

_COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = {}


def command(name: str, help: str):
    """Register ``fn(args) -> exit code`` as a subcommand; the decorated function's ``configure`` adds its flags."""

    def wrap(fn):
        _COMMANDS[name] = (help, getattr(fn, "configure", lambda p: None), fn)
        return fn

    return wrap


# ----------------------------------------------------------------------------------------------------------- info
def _configure_info(p: argparse.ArgumentParser) -> None:
    pass


def cmd_info(args: argparse.Namespace) -> int:
    """Print versions, the hand model in use (and why), and which data folders were found."""
    import platform
    from importlib import metadata

    import torch

    from . import __version__, paths

    print(f"clickdiff_lite {__version__}  (python {platform.python_version()}, {platform.system()} {platform.machine()})")
    mods = ["numpy", "scipy", "torch", "trimesh", "smplx", "matplotlib", "meshcat", "ipywidgets", "anywidget", "tqdm"]
    for m in mods:
        try:
            print(f"  {m:<11} {metadata.version(m)}")
        except metadata.PackageNotFoundError:
            print(f"  {m:<11} NOT INSTALLED")
    cuda = torch.cuda.is_available()
    print(f"  device      {'cuda: ' + torch.cuda.get_device_name(0) if cuda else 'cpu (no CUDA device)'}")
    try:
        from .hand import load_hand

        hand = load_hand()
        kind = "stand-in hand (NOT MANO: results are not MANO results)" if hand.is_standin else "real MANO"
        why = "" if not hand.is_standin else " - set CLICKDIFF_MANO_DIR to a folder with MANO_RIGHT.pkl/MANO_LEFT.pkl for real MANO"
        print(f"hand model: {kind} from {hand.model_path}{why}")
    except ClickDiffError as e:
        print(f"hand model: ERROR {e}")
    except ImportError as e:  # smplx missing (load_hand imports it): the version list above says NOT INSTALLED
        print(f"hand model: unavailable ({e})")
    print("data folders:")
    rows = [
        ("data_samples (bundled)", paths.data_samples_dir(), "built-in synthetic data and checkpoints"),
        ("CLICKDIFF_MANO_DIR", paths.mano_dir(), "real MANO (licensed, https://mano.is.tue.mpg.de)"),
        ("CLICKDIFF_GRAB_DIR / shared subset", paths.grab_dir(), "GRAB (licensed, https://grab.is.tue.mpg.de)"),
        ("CLICKDIFF_ARCTIC_DIR", paths.arctic_dir(), "ARCTIC (licensed, https://arctic.is.tue.mpg.de)"),
    ]
    for name, p, what in rows:
        state = "not set" if p is None else (f"{p} (found)" if p.exists() else f"{p} (MISSING)")
        print(f"  {name:<36} {state}   [{what}]")
    return 0


cmd_info.configure = _configure_info
command("info", "print versions, the hand model in use and the data folders found")(cmd_info)


# ------------------------------------------------------------------------------------------------------ make-data
def _configure_make_data(p: argparse.ArgumentParser) -> None:
    from . import cli_types as T
    from .data.bundle import BundleSpec

    d = BundleSpec()
    p.add_argument("--out", default=None, type=T.out_dir,
                   help=f"output folder (default: ./{DEFAULT_MAKE_DATA_OUT}); the bundled data_samples/synthetic is "
                        "written only with --force")
    p.add_argument("--seed", type=T.seed, default=d.seed, help=f"seed of everything random (default {d.seed})")
    p.add_argument("--per-train-object", type=T.positive_int, default=d.per_train_object,
                   help="grasps per training object")
    p.add_argument("--per-test-object", type=T.positive_int, default=d.per_test_object,
                   help="grasps per unseen test object")
    p.add_argument("--objects-train", nargs="*", default=None, help="training objects (default: the library's)")
    p.add_argument("--objects-test", nargs="*", default=None, help="test objects (default: the library's)")
    p.add_argument("--workers", type=T.int_in(1, 64, "parallel processes"), default=2,
                   help="parallel processes, one object each (default 2)")
    p.add_argument("--power-prob", type=T.float_in(0.0, 1.0, what="a probability"), default=0.0,
                   help="fraction of power grasps (all five fingers and the palm on the object; "
                        "SynthesisConfig.power_prob; default 0, the bundled dataset's fingertip grasps)")
    p.add_argument("--force", action="store_true",
                   help="regenerate the bundled dataset (data_samples/synthetic, the default --out then), or replace "
                        "a grasps.npz of another spec in --out")
    p.add_argument("--datasheet-only", action="store_true",
                   help="only rewrite the datasheet (README.md + gallery) from an existing grasps.npz")
    from .data.synthetic_bimanual import BimanualSpec

    b = BimanualSpec()
    g = p.add_argument_group("two-handed data (--bimanual)")
    g.add_argument("--bimanual", action="store_true",
                   help=f"two-handed grasps on the articulated objects instead (default --out ./{DEFAULT_BIMANUAL_OUT}; "
                        "the bundled data_samples/synthetic_bimanual with --force); --per-*-object and --workers "
                        "do not apply, objects run one after the other")
    g.add_argument("--angles-per-object", type=T.positive_int, default=b.angles_per_object,
                   help=f"articulation angles per object (default {b.angles_per_object})")
    g.add_argument("--pairs-per-angle", type=T.positive_int, default=b.pairs_per_angle,
                   help=f"two-hand pairs per angle (default {b.pairs_per_angle})")
    g.add_argument("--attempts-per-hand", type=T.positive_int, default=b.attempts_per_hand,
                   help=f"single-hand attempts per hand and angle (default {b.attempts_per_hand})")


#: Where ``make-data`` writes without ``--out`` (relative to the working folder; never the bundled data).
DEFAULT_MAKE_DATA_OUT = "runs/synthetic_data"
#: The same for ``make-data --bimanual``.
DEFAULT_BIMANUAL_OUT = "runs/synthetic_bimanual_data"


def _make_data_target(args: argparse.Namespace, spec):
    """The output folder (a ``Path``) of ``make-data``, refusing to replace data that was not asked to be replaced."""
    from pathlib import Path

    from .data.bundle import FILE_NAME, default_dir, read_bundle
    from .errors import InputError

    bundled = default_dir()
    out = Path(args.out) if args.out else (bundled if args.force else Path(DEFAULT_MAKE_DATA_OUT))
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder (grasps.npz and the datasheet are written into it).")
    existing = out / FILE_NAME
    what = (f"the bundled dataset {existing}" if out.resolve() == bundled.resolve() else f"{existing}")
    if out.resolve() == bundled.resolve() and not args.force:
        n = len(read_bundle(existing)["object"]) if existing.is_file() else 0
        raise InputError(f"make-data would write into {what}" + (f" ({n} grasps)" if n else "") + ": pass --force to "
                         f"regenerate the bundle, or --out FOLDER (default ./{DEFAULT_MAKE_DATA_OUT}) for your own.")
    if spec is not None and existing.is_file() and not args.force:
        old = read_bundle(existing)["meta"]
        if old.get("key") != spec.resolved().key():
            raise InputError(f"{what} holds another dataset ({len(read_bundle(existing)['object'])} grasps, spec key "
                             f"{old.get('key')}; this command's is {spec.resolved().key()}): pass --force to replace "
                             "it, or choose another --out.")
    return out


def cmd_make_data(args: argparse.Namespace) -> int:
    """Synthesise a grasp dataset (resumable), then write its datasheet. Writes ``./runs/synthetic_data`` by
    default; the bundled ``data_samples/synthetic`` only with ``--force`` (nothing is replaced silently)."""
    from dataclasses import replace

    from .data.bundle import BUNDLE_SYNTHESIS, FILE_NAME, BundleSpec, make_bundle

    if getattr(args, "bimanual", False):
        return _make_bimanual_data(args)
    spec = None if args.datasheet_only else BundleSpec(
        per_train_object=args.per_train_object, per_test_object=args.per_test_object, seed=args.seed,
        objects_train=tuple(args.objects_train or ()), objects_test=tuple(args.objects_test or ()),
        synthesis=replace(BUNDLE_SYNTHESIS, power_prob=args.power_prob))
    out = _make_data_target(args, spec)
    if not args.datasheet_only:
        path = make_bundle(spec, out, workers=args.workers)
        print(f"wrote {path}")
    from .viz.datasheet import write_datasheet

    sheet = write_datasheet(out / FILE_NAME)
    print(f"wrote {sheet}")
    return 0


def _make_bimanual_data(args: argparse.Namespace) -> int:
    """``make-data --bimanual``: the two-handed dataset (:mod:`.data.synthetic_bimanual`) and its datasheet, with the
    same rules as the one-hand data (the bundled folder only with --force, another spec's file only with --force)."""
    from pathlib import Path

    from .data.synthetic_bimanual import (FILE_NAME, BimanualSpec, default_dir, make_bimanual_bundle,
                                          read_bimanual_bundle, write_bimanual_datasheet)
    from .errors import InputError

    bundled = default_dir()
    out = Path(args.out) if args.out else (bundled if args.force else Path(DEFAULT_BIMANUAL_OUT))
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder (grasps.npz and its README.md are written into it).")
    existing = out / FILE_NAME
    if out.resolve() == bundled.resolve() and not args.force:
        raise InputError(f"make-data --bimanual would write into the bundled dataset {existing}: pass --force to "
                         f"regenerate it, or --out FOLDER (default ./{DEFAULT_BIMANUAL_OUT}) for your own.")
    spec = BimanualSpec(angles_per_object=args.angles_per_object, pairs_per_angle=args.pairs_per_angle,
                        attempts_per_hand=args.attempts_per_hand, seed=args.seed,
                        objects_train=tuple(args.objects_train or ()), objects_test=tuple(args.objects_test or ()))
    if args.datasheet_only:
        if not existing.is_file():
            raise InputError(f"--datasheet-only needs an existing {existing}; run without it to make the data.")
    else:
        if existing.is_file() and not args.force:
            old = read_bimanual_bundle(existing)["meta"]
            if old.get("key") != spec.resolved().key():
                raise InputError(f"{existing} holds another two-handed dataset (spec key {old.get('key')}; this "
                                 f"command's is {spec.resolved().key()}): pass --force to replace it, or choose "
                                 "another --out.")
        print(f"wrote {make_bimanual_bundle(spec, out)}")
    print(f"wrote {write_bimanual_datasheet(existing)}")
    return 0


cmd_make_data.configure = _configure_make_data
command("make-data", "synthesise a grasp dataset and its datasheet (./runs/synthetic_data; the bundled "
                     "data_samples/synthetic with --force)")(cmd_make_data)


# ------------------------------------------------------------------------------------------ train / sample / eval
def _model_command(name: str):
    """The model subcommands live in :mod:`.model_commands` (imported on use, so ``info`` stays fast)."""

    def run(args: argparse.Namespace) -> int:
        from . import model_commands

        return getattr(model_commands, f"cmd_{name}")(args)

    def configure(p: argparse.ArgumentParser) -> None:
        from . import model_commands

        getattr(model_commands, f"configure_{name}")(p)

    run.configure = configure
    return run


command("train", "train the Semantic or Contact Conditional Module (quick | paper preset)")(_model_command("train"))
command("sample", "generate grasps from clicks on an object or a test grasp's SCM")(_model_command("sample"))
command("eval", "evaluate ClickDiff (SCM) against the unconditioned model on a test split: one table")(
    _model_command("eval"))


# ------------------------------------------------------------------------------------------------- demo / ablate
def _module_main(module: str):
    """A subcommand whose ``main(args)`` and ``configure_parser(p)`` live in ``clickdiff_lite.<module>`` (imported on
    use): :mod:`.demo` (clicks on a built-in object or a mesh file -> grasps, HTML + PNG + grasp and click files +
    metrics) and :mod:`.ablate` (the paper's Tables 3-5 and the tables beyond them)."""
    import importlib

    def run(args: argparse.Namespace) -> int:
        return importlib.import_module(f".{module}", __package__).main(args)

    def configure(p: argparse.ArgumentParser) -> None:
        importlib.import_module(f".{module}", __package__).configure_parser(p)

    run.configure = configure
    return run


command("demo", "the main job: clicks on a built-in object or your mesh -> ClickDiff grasps (HTML view, PNG, "
                "grasp files, metrics)")(_module_main("demo"))
command("ablate", "rerun the paper's ablations (Tables 3-5) and a sampling table: train, score, print with the "
                  "seed spread")(_module_main("ablate"))


# ----------------------------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="clickdiff-lite", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help, configure, _) in _COMMANDS.items():
        configure(sub.add_parser(name, help=help, description=help))
    return parser


def _check_cache_env() -> None:
    """Before any command runs: ``CLICKDIFF_CACHE_DIR`` naming a file is an error naming the variable and the fix
    (:func:`clickdiff_lite._io.cache_dir` raises it), not a traceback from whichever cache is written first."""
    import os
    from pathlib import Path

    env = os.environ.get("CLICKDIFF_CACHE_DIR")
    if env and Path(env).expanduser().exists() and not Path(env).expanduser().is_dir():
        from ._io import cache_dir

        cache_dir()  # raises CacheError: "CLICKDIFF_CACHE_DIR=... is a file, not a folder: set ... to a folder"
        from .errors import InputError  # pragma: no cover - cache_dir() always refuses a file

        raise InputError(f"CLICKDIFF_CACHE_DIR={env} is a file, not a folder: set CLICKDIFF_CACHE_DIR to a "
                         "writable folder (e.g. export CLICKDIFF_CACHE_DIR=/tmp/clickdiff_cache).")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not args.command:
        parser.print_help()
        return 2
    _, _, fn = _COMMANDS[args.command]
    try:
        _check_cache_env()
        return fn(args)
    except ClickDiffError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
