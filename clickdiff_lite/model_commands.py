"""The model subcommands of ``clickdiff-lite``: ``train``, ``sample`` and ``eval`` (registered in :mod:`.cli`).

Each is a thin wrapper over library functions (:func:`clickdiff_lite.pipeline.train_module`,
:meth:`clickdiff_lite.ClickDiff.generate`, :func:`clickdiff_lite.evaluate.evaluate`), so the notebooks and the
command line share one code path::

    clickdiff-lite train --module semantic|contact --preset quick|paper --data synthetic|grab
                         [--condition scm|bm|gm|none] [--steps K] [--out RUN_DIR] [--export FILE.pt]
    clickdiff-lite sample [--checkpoint DIR] (--object NAME --click I:FINGER ... | --clicks FILE [--object NAME]
                           | --data synthetic --index I) [--n 8] [--steps K] [--out DIR]
    clickdiff-lite eval --data synthetic|grab --split test [--json FILE]
    clickdiff-lite train|eval --data synthetic-bimanual|arctic ...   the two-handed model (paper Table 2;
                         clickdiff_lite.models.bimanual, clickdiff_lite.evaluate_bimanual)
"""
from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from . import cli_types as T

#: The two-handed ``--data`` sources (paper Sec. 5, Table 2): the bimanual model and its Table 2 evaluation.
BIMANUAL_DATA = ("synthetic-bimanual", "arctic")


def _threads(n) -> None:
    if n:
        import torch

        torch.set_num_threads(int(n))


# ------------------------------------------------------------------------------------------------------ train
def configure_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--module", required=True, choices=["semantic", "contact", "cvae"],
                   help="semantic: SCM -> contact map; contact: contact map -> MANO grasp; cvae: the GrabNet-style "
                        "baseline, object -> MANO grasp (clickdiff_lite.models.cvae; --condition does not apply)")
    p.add_argument("--preset", default=os.environ.get("CLICKDIFF_PRESET", "quick"), choices=["quick", "paper"],
                   help="quick: CPU minutes (N=512, small nets); paper: Adam 1e-5, batch 256, 600k steps, N=2048")
    p.add_argument("--data", default="synthetic", choices=["synthetic", "grab", *BIMANUAL_DATA],
                   help="training data (train split); synthetic-bimanual | arctic train the two-handed model "
                        "(clickdiff_lite.models.bimanual; N = 600 unless --n-points)")
    p.add_argument("--root", default=None, type=T.existing_dir,
                   help="data location (default: data_samples/ or ../shared GRAB subset)")
    p.add_argument("--condition", default="scm", choices=["scm", "bm", "gm", "none"],
                   help="semantic: scm | bm | gm | none; contact: scm (conditioned on the contact map, the dual "
                        "model's) | none (the unconditioned single-stage baseline)")
    p.add_argument("--cond-features", default=None, choices=["raw", "proximity"],
                   help="semantic: what the network reads of the condition: raw (the paper) or proximity (default: "
                        "plus each finger's proximity field, clickdiff_lite.contact.proximity_field)")
    p.add_argument("--lambda-alpha", type=T.loss_weight, default=None, help="weight of L_R (paper 2)")
    p.add_argument("--lambda-beta", type=T.loss_weight, default=None,
                   help="weight of L_C (semantic) / L_V (contact) (paper 0.5; 0 switches it off)")
    p.add_argument("--lambda-theta", type=T.loss_weight, default=None, help="weight of L_TGC (contact; paper 1)")
    p.add_argument("--lc-target", default=None, choices=["union", "gt", "one"],
                   help="semantic: the form of L_C (clickdiff_lite.losses; 'one' is the literal reading)")
    p.add_argument("--prior-map", default=None, choices=["none", "scm"],
                   help="semantic: none (default: the network predicts the map, the paper) | scm (a correction to "
                        "the SCM-derived map; clickdiff_lite.models.semantic_module)")
    p.add_argument("--out", default=None, type=T.out_dir,
                   help="run folder for last.pt / config.json (default runs/<data>_<module>_<condition>)")
    p.add_argument("--export", default=None, type=T.out_file, help="also write the EMA-only inference checkpoint here (.pt)")
    p.add_argument("--steps", type=T.positive_int, default=None, help="training steps (overrides the preset)")
    p.add_argument("--batch-size", type=T.positive_int, default=None)
    p.add_argument("--n-points", type=T.n_points, default=None)
    p.add_argument("--lr", type=T.lr, default=None, help=f"learning rate in (0, {T.MAX_LR:g}]")
    p.add_argument("--warmup-steps", type=T.nonnegative_int, default=None)
    p.add_argument("--ema-decay", type=T.ema_decay, default=None, help="in [0, 1)")
    p.add_argument("--seed", type=T.seed, default=None)
    p.add_argument("--device", default=None, type=T.device, help="auto | cpu | cuda | cuda:1 ...")
    p.add_argument("--precision", default=None, choices=["fp32", "bf16", "fp16"])
    p.add_argument("--width", default=None, choices=["quick", "paper"], help="network size (default: the preset's)")
    p.add_argument("--threads", type=T.threads, default=None, help="torch CPU threads")
    p.add_argument("--fresh", action="store_true", help="start over instead of resuming from <out>/last.pt")
    p.add_argument("--resume-anyway", action="store_true",
                   help="resume <out>/last.pt even when its saved config differs in fields that break an exact "
                        "resume (batch size, lr, seed, ...; see clickdiff_lite.train.RESUME_FREE_FIELDS)")
    p.add_argument("--no-augment", action="store_true", help="no random z-rotation of the training grasps")
    p.add_argument("--contact-pool", default=None, choices=["max", "moments"],
                   help="contact module: how its encoder pools the object and the contact map (max: the paper's "
                        "max-pool; moments: also the contact region's moments, beyond the paper)")
    p.add_argument("--scm-condition", action="store_true",
                   help="contact module: also condition on the SCM beside the contact map (beyond the paper)")


def cmd_train(args: argparse.Namespace) -> int:
    """Train one module; resumes from ``<out>/last.pt``; optionally exports the EMA weights. ``--condition`` is the
    semantic module's condition; for the contact module "scm" means ``use_contact_map=True`` (the dual model's
    second stage) and "none" ``use_contact_map=False`` (the unconditioned baseline)."""
    from .pipeline import export_checkpoint, load_training_samples, train_module
    from .train import TrainConfig

    _threads(args.threads)
    over = {k: v for k, v in dict(steps=args.steps, batch_size=args.batch_size, n_points=args.n_points, lr=args.lr,
                                  warmup_steps=args.warmup_steps, ema_decay=args.ema_decay, seed=args.seed,
                                  device=args.device, precision=args.precision, width=args.width,
                                  cond_features=args.cond_features, lambda_alpha=args.lambda_alpha,
                                  lambda_beta=args.lambda_beta, lambda_theta=args.lambda_theta,
                                  lc_target=args.lc_target, prior_map=args.prior_map).items()
            if v is not None}
    cond = args.condition
    if args.module == "contact":
        if cond not in ("scm", "none"):
            from .errors import InputError

            raise InputError(f"--condition {cond} is a semantic module's condition; for --module contact give "
                             "--condition scm (conditioned on the contact map: the dual model's second stage) or "
                             "none (the unconditioned single-stage baseline).")
        over.update(use_contact_map=cond == "scm")
        if args.contact_pool is not None:
            over["net"] = {"contact_pool": args.contact_pool}
        if args.scm_condition:
            over["scm_condition"] = True
    else:
        over.update(condition=cond)
    bimanual = args.data in BIMANUAL_DATA
    if bimanual and args.n_points is None:
        over["n_points"] = 600  # the paper's ARCTIC N
    out = args.out or str(Path("runs") / f"{args.data}_{args.module}_{cond}")
    cfg = TrainConfig.preset(args.preset, module=args.module, data=args.data, out_dir=out,
                             augment=not args.no_augment, **over)
    samples = load_training_samples(cfg.data, "train", cfg.n_points, args.root)
    print(f"train {cfg.module} (condition {cond}) on {cfg.data} train: {len(samples)} grasps, N={cfg.n_points}, "
          f"{cfg.steps} steps of batch {cfg.batch_size}, preset {cfg.preset}, out {out}")
    if bimanual:  # the two-handed modules (clickdiff_lite.models.bimanual)
        from .pipeline_bimanual import train_bimanual_module
    res = (train_bimanual_module if bimanual else train_module)(cfg, samples, resume=not args.fresh,
                                                                 resume_anyway=args.resume_anyway)
    if res.start_step >= cfg.steps:
        print(f"nothing to train: {res.checkpoint} is already at step {res.start_step} >= --steps {cfg.steps} "
              f"(pass a larger --steps to continue it, or --fresh to start over)")
    else:
        last = res.history[-1] if res.history else {}
        print(f"done in {res.seconds:.0f} s: steps {res.start_step} -> {res.end_step}; last logged loss "
              f"{last.get('loss', float('nan')):.4f} at step {last.get('step', 0)}; checkpoint {res.checkpoint}")
    if args.export and res.checkpoint is None and int(os.environ.get("RANK", "0")) > 0:
        return 0  # torchrun: rank 0 writes the checkpoint and exports it
    if args.export:
        command = "clickdiff-lite " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv else ""
        path = export_checkpoint(res.checkpoint, args.export,
                                 extra_meta={"command": command, "seconds": res.seconds, "n_train": len(samples)})
        print(f"exported EMA weights to {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


cmd_train.configure = configure_train


# ------------------------------------------------------------------------------------------------------ sample
def configure_sample(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", default=None, type=T.checkpoint,
                   help="checkpoint folder (default: the bundled synthetic one)")
    p.add_argument("--baseline", action="store_true", help="use the unconditioned baseline (contact_none.pt)")
    p.add_argument("--any-size", action="store_true",
                   help="accept an object whose size is implausible in metres (default: refuse, e.g. a mesh in mm)")
    p.add_argument("--object", default=None, type=T.object_arg,
                   help="a library object name or a mesh file (with --click or --clicks; default: the --clicks file's)")
    p.add_argument("--clicks", default=None, metavar="FILE",
                   help="a clicks file (JSON: the click widget's Save, clickdiff_lite.io.save_clicks, a demo's "
                        "clicks.json); --click adds more")
    p.add_argument("--click", action="append", default=[], type=T.click,
                   help="INDEX:FINGER[:RADIUS] or X,Y,Z:FINGER[:RADIUS] (metres; finger 0-4 or thumb..pinky); repeat")
    p.add_argument("--data", default=None, choices=["synthetic", "grab"], help="or: take a test grasp's SCM")
    p.add_argument("--index", type=T.nonnegative_int, default=0, help="which test grasp (with --data)")
    p.add_argument("--n", type=T.n_samples, default=8, help=f"grasps to generate (1..{T.MAX_SAMPLES})")
    p.add_argument("--n-points", type=T.n_points, default=2048, help="object points sampled from --object")
    p.add_argument("--sampler", default="ddim", choices=["ddim", "ddpm"])
    p.add_argument("--steps", type=T.positive_int, default=None)
    p.add_argument("--seed", type=T.seed, default=0)
    p.add_argument("--out", default=None, type=T.out_dir, help="folder for grasps.npz and grasps.png")
    p.add_argument("--threads", type=T.threads, default=None)


def _parse_click(text):
    """A ``--click`` value (already parsed by :func:`cli_types.click` at parse time, or a string) -> the click tuple;
    a bad string is an :class:`~clickdiff_lite.errors.InputError` naming the bad part."""
    if isinstance(text, tuple):
        return text
    try:
        return T.click(text)
    except argparse.ArgumentTypeError as e:
        from .errors import InputError

        raise InputError(f"--click {e}") from None


def cmd_sample(args: argparse.Namespace) -> int:
    """Generate grasps for clicks on a library object, or for a test grasp's SCM; print time and contact facts."""
    import numpy as np
    import torch

    from .errors import InputError
    from .models.dual import ClickDiff

    _threads(args.threads)
    kw = dict(condition="none", contact_file="contact_none.pt") if args.baseline else {}
    model = ClickDiff.from_pretrained(args.checkpoint, **kw)
    mesh = None
    if args.data is not None:
        from .data import load_samples

        s = load_samples(args.data, "test", model.n_points)
        if not 0 <= args.index < len(s):
            raise InputError(f"--index must be in [0, {len(s)}), got {args.index}.")
        name = s.object_names[args.index]
        t0 = time.perf_counter()
        g = model.generate(s.obj_points[args.index], s.scm[args.index], args.n, sampler=args.sampler,
                           steps=args.steps, seed=args.seed)
        if args.data == "synthetic":
            from .objects import load_object

            mesh = load_object(name)
    elif args.object is not None or getattr(args, "clicks", None):
        from .objects import load_object

        clicks = [_parse_click(c) for c in args.click]
        name = args.object
        if getattr(args, "clicks", None):
            from .io import load_clicks

            cf = load_clicks(args.clicks)
            clicks = cf.clicks + clicks
            name = cf.object if name is None else name
        # clicks files hold points in the centred object's frame (load_object(center=True), as the demo and widget)
        mesh = load_object(name, check_size=not args.any_size, center=bool(getattr(args, "clicks", None)))
        if not clicks and not args.baseline:
            raise InputError("--object needs at least one --click INDEX:FINGER or a --clicks FILE (or use --data "
                             "synthetic --index I).")
        t0 = time.perf_counter()
        if clicks:
            g = model.generate_from_clicks(mesh, clicks, args.n,
                                           n_points=args.n_points, sampler=args.sampler, steps=args.steps,
                                           seed=args.seed, check_size=not args.any_size)
        else:
            from .objects import sample_points

            pts, _ = sample_points(mesh, args.n_points, seed=0)
            g = model.generate(torch.as_tensor(pts), None, args.n, sampler=args.sampler, steps=args.steps,
                               seed=args.seed, check_size=not args.any_size)
    else:
        raise InputError("give --object NAME with --click ..., or --data synthetic|grab --index I.")
    seconds = time.perf_counter() - t0
    print(f"{len(g)} grasps of {name} in {seconds:.2f} s ({g.info['sampler']}, {g.info['steps']} steps, "
          f"model N={g.info['n_points_model']}, hand: {g.info['hand']})")
    numbers = {"seconds": round(seconds, 3)}
    if mesh is not None:
        from .metrics import contact_ratio, penetration_depth
        from .objects import sdf_grid

        sdf = sdf_grid(mesh)
        numbers.update(contact_ratio_pct=contact_ratio(g.vertices, sdf),
                       penetration_depth_mm=float(penetration_depth(g.vertices, sdf)))
        print(f"contact ratio {numbers['contact_ratio_pct']:.0f} %, mean max penetration "
              f"{numbers['penetration_depth_mm']:.1f} mm")
    if args.out:
        from .viz.figures import grasp_figure, save_png

        out = Path(args.out)
        g.save(out, mesh=mesh, metrics=numbers, clicks=g.info.get("clicks"))  # + hand_<k>.obj/.ply, object, json
        hand = model.hand()
        fig = grasp_figure(mesh if mesh is not None else g.obj_points.numpy(), g.vertices[0].numpy(), hand.faces,
                           obj_points=g.obj_points.numpy(), scm=None if g.scm is None else g.scm.numpy(),
                           finger_labels=np.asarray(hand.finger_labels),
                           title=f"ClickDiff grasp of {name} ({g.info['hand']})")
        save_png(fig, out / "grasps.png")
        print(f"wrote {out / 'grasps.npz'} (with hand_<k>.obj / .ply, grasps.json) and {out / 'grasps.png'}")
    return 0


cmd_sample.configure = configure_sample


# ------------------------------------------------------------------------------------------------------ eval
def configure_eval(p: argparse.ArgumentParser) -> None:
    from .evaluate import EvalConfig

    d = EvalConfig()
    p.add_argument("--data", default="synthetic", choices=["synthetic", "grab", *BIMANUAL_DATA],
                   help="synthetic-bimanual | arctic (CLICKDIFF_ARCTIC_DIR): the two-handed model in the paper's "
                        "Table 2 layout beside the independent-hands baseline (clickdiff_lite.evaluate_bimanual)")
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--checkpoint", default=None, type=T.checkpoint,
                   help="checkpoint folder (default data_samples/checkpoints/<data>)")
    p.add_argument("--root", default=None, type=T.existing_dir, help="data location")
    p.add_argument("--json", default=None, help="write every method's metrics to this JSON file")
    p.add_argument("--n-per-condition", type=T.n_samples, default=d.n_per_condition,
                   help="grasps per test grasp's SCM")
    p.add_argument("--max-per-object", type=T.nonnegative_int, default=d.max_per_object,
                   help="test grasps per object (0 = all)")
    p.add_argument("--sampler", default=d.sampler, choices=["ddim", "ddpm"])
    p.add_argument("--steps", type=T.positive_int, default=None)
    p.add_argument("--batch", type=T.n_samples, default=d.batch, help="rows per sampling call")
    p.add_argument("--seed", type=T.seed, default=d.seed)
    p.add_argument("--threads", type=T.threads, default=None)
    p.add_argument("--no-refine", action="store_true",
                   help="leave out the refined rows (beyond the paper); the raw samples are always scored")
    p.add_argument("--no-diagnostics", action="store_true",
                   help="leave out the contact module on the GT / SCM-derived map and the contact-map table")
    p.add_argument("--no-calibration", action="store_true",
                   help="leave out the calibration rows (GT moved 2 / 5 / 10 mm; another real grasp)")
    p.add_argument("--no-volume", action="store_true", help="leave out the intersection volume (~40 ms a grasp)")
    p.add_argument("--simulate", action="store_true",
                   help="also the simulation displacement (GraspTTA's protocol in MuJoCo; seconds a grasp)")
    p.add_argument("--full", action="store_true",
                   help="the whole test split (every grasp of every object) with the simulation displacement")


def _check_output_file(path: str, option: str) -> Path:
    """Before a long run: ``path`` must not be a folder and the nearest existing folder above it must be writable
    (a real probe write: permission bits say nothing for root or a read-only file system). Raises
    :class:`~clickdiff_lite.errors.InputError` naming the option and the path."""
    import tempfile

    from .errors import InputError

    p = Path(path).expanduser()
    if p.is_dir():
        raise InputError(f"{option} {path}: is a folder; give a file path such as {p / 'eval.json'}.")
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise InputError(f"{option} {path}: {folder} is a file, not a folder; choose a path in a folder.")
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(f"{option} {path}: the folder {folder} is not writable ({e.strerror}); choose a path in a "
                         f"writable folder.") from e
    return p


def cmd_eval(args: argparse.Namespace) -> int:
    """Print the evaluation table (and write the JSON)."""
    from .evaluate import EvalConfig, evaluate, format_table

    _threads(args.threads)
    cfg = EvalConfig(n_per_condition=args.n_per_condition,
                     max_per_object=None if args.full else (args.max_per_object or None),
                     sampler=args.sampler, steps=args.steps, batch=args.batch, seed=args.seed,
                     refine=not args.no_refine, diagnostics=not args.no_diagnostics,
                     calibration=not args.no_calibration, volume=not args.no_volume,
                     simulate=args.simulate or args.full)
    if args.json:
        _check_output_file(args.json, "--json")
    if args.data in BIMANUAL_DATA:
        from .evaluate_bimanual import main as table2

        print(table2(args.data, args.split, cfg, folder=args.checkpoint, root=args.root, json_path=args.json))
        return 0
    report = evaluate(args.data, args.split, folder=args.checkpoint, cfg=cfg, root=args.root)
    print(format_table(report))
    if args.json:
        print(f"wrote {report.write_json(args.json)}")
    return 0


cmd_eval.configure = configure_eval
