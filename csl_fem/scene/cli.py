"""``csl-fem run SCENE.toml [--seed N | --seeds N …] [--smoke] --out DIR --json FILE [--checkpoint-every N
[--resume]]`` (docs/scenes.md).

Units: N, mm, s. Everything is checked before any computation: the scene file (every key), the seeds, the output
directory (created, test-written; a non-empty one is refused unless ``--overwrite``) and the JSON path. One seed
writes its files to DIR; several seeds to DIR/seed<N>/. The JSON holds the run summary (one seed) or
``{"scene", "seeds", "runs": [...], "stats": {channel: {"mean", "sd", "unit"}}}``. Exit status 0; 2 bad input;
4 when the interface guard stopped a run (``guard = "stop"``, or ``"grow"`` after ``max_grow`` enlargements): its
files are written, ``run.json`` has ``stopped_by``, and stderr says why.
"""
from __future__ import annotations

import os

import numpy as np

__all__ = ["add_run_parser", "cmd_run"]


def cmd_run(a):
    from .. import parallel
    from ..io.lock import OutputLock
    from ..validate import InputError, number, on_root, refuse_output_over_input
    from ..validate import seed as seed_value
    from .spec import load_scene
    scene = load_scene(a.scene)
    if a.max_steps is not None:
        from dataclasses import replace
        scene = replace(scene, control=replace(scene.control,
                                               max_steps=number("--max-steps", a.max_steps, lo=1, integer=True)))
    if a.seed is not None and a.seeds:
        raise InputError("give --seed N or --seeds N …, not both")
    seeds = [seed_value("--seeds", s) for s in a.seeds] if a.seeds else \
        [seed_value("--seed", a.seed if a.seed is not None else scene.seed)]
    if len(set(seeds)) != len(seeds):
        raise InputError(f"--seeds {seeds}: a seed is repeated")
    lm = None
    if a.lattice_mpi is not None:
        from .spec import LATTICE_MPI
        from ..validate import choice
        lm = choice("--lattice-mpi", a.lattice_mpi, LATTICE_MPI)
    fe = None
    if a.field_every is not None:
        fe = number("--field-every", a.field_every, lo=1, integer=True)
    ce = None
    if a.checkpoint_every is not None:
        ce = number("--checkpoint-every", a.checkpoint_every, lo=1, integer=True)
    if a.resume:
        if ce is None:
            raise InputError("--resume needs --checkpoint-every N (the checkpoint interval of the run it continues)")
        if a.overwrite:
            raise InputError("--resume and --overwrite exclude each other: --overwrite would empty the directory "
                             "that holds the checkpoints")
        if not os.path.isdir(a.out):
            raise InputError(f"--out {a.out!r} does not exist: --resume continues the run written there")
    inputs = scene_inputs(scene)
    refuse_output_over_input("--json", a.json, inputs,
                             writes=[os.path.join(a.out, f) for f in ("run.json", "summary.json", "history.csv",
                                                                      "curves.csv", "history.npz")])
    # the directory's lock first: no other run, resume or --overwrite may touch it while this one lives
    lock = OutputLock(a.out if parallel.is_root() else None)
    on_root(lambda: lock.acquire() and None)
    try:
        return _run_locked(a, scene, seeds, lm, fe, ce, inputs)
    finally:
        lock.release()


def scene_inputs(scene) -> list:
    """The files a scene run reads: the scene file and its material file (absolute paths)."""
    from .build import material_file_path
    src = scene.source
    mat = material_file_path(dict(scene.material), os.path.dirname(os.path.abspath(src)) if src else None)
    return [os.path.abspath(p) for p in (src, mat) if p is not None]


def _run_locked(a, scene, seeds, lm, fe, ce, inputs):
    from .. import parallel
    from ..io import atomic
    from ..io.manifest import RunManifest
    from ..validate import InputError, prepare_output_dir, prepare_output_file
    from .run import run
    if a.resume:
        import glob
        if not glob.glob(os.path.join(glob.escape(a.out), "**", "checkpoint*.h5"), recursive=True):
            raise InputError(f"--resume: {a.out!r} holds no checkpoint (checkpoint.h5, or checkpoint.rank<r>of<P>.h5 "
                             "under mpirun) to continue from: give the --out of the interrupted run, or run without "
                             "--resume to start afresh")
        out = a.out
    else:
        out = prepare_output_dir(a.out, overwrite=a.overwrite, name="--out", inputs=inputs) \
            if parallel.is_root() else a.out
    js = prepare_output_file(a.json, "--json") if (a.json and parallel.is_root()) else None
    params = {"scene": os.path.abspath(a.scene), "seeds": seeds, "smoke": bool(a.smoke), "field_every": fe,
              "checkpoint_every": ce, "resume": bool(a.resume)}
    runs = []
    from ..io.checkpoint import CheckpointMismatch
    with RunManifest(parallel.root_only(out), params, kind="scene",
                     restore_on=(CheckpointMismatch,) if a.resume else ()) as man:
        for s in seeds:
            d = out if len(seeds) == 1 else os.path.join(out, f"seed{s}")
            res = run(scene, seed=s, out=d, smoke=a.smoke, progress=a.progress, field_every=fe, lattice_mpi=lm,
                      checkpoint_every=ce, resume=bool(a.resume))
            sm = res.summary()
            runs.append(sm)
            drv = f"{scene.driver.name}.F"
            p = sm["peaks"].get(drv, {})
            if parallel.is_root():
                print(f"[csl-fem] {scene.name} seed {s}: {sm['n_struts']} struts, {sm['n_fe_nodes']} FE nodes, "
                      f"peak {drv} = {p.get('value', float('nan')):.4g} N (reached: {p.get('peak_reached')}), "
                      f"{sm['n_steps']} steps, stopped by {sm['stopped_by']}, energy balance error "
                      f"{sm['energy_balance_error']:.2e}, {sm['wall_s']:.1f} s")
        if len(seeds) == 1:
            doc = runs[0]
        else:
            stats = {}
            for ch in runs[0]["peaks"]:
                v = np.array([r["peaks"][ch]["value"] for r in runs], float)
                stats[ch] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)), "unit": "N"}
            doc = {"scene": scene.name, "seeds": seeds, "runs": runs, "stats": stats}
        if js:
            atomic.write_json(js, doc)
        guarded = [(s, r["stopped_by"]) for s, r in zip(seeds, runs) if r["stopped_by"].startswith("guard")]
        man.update(peaks={k: v["value"] for k, v in runs[0]["peaks"].items()},
                   stopped_by={str(s): r["stopped_by"] for s, r in zip(seeds, runs)})
    if guarded:
        # the run ended as asked, but its result is not the full-lattice one: say so, and exit 4 (scripts can tell)
        if parallel.is_root():
            import sys
            for s, why in guarded:
                print(f"csl-fem: seed {s} stopped by the interface guard, the result is not valid: {why}",
                      file=sys.stderr)
        return 4
    return 0


def add_run_parser(sub):
    r = sub.add_parser("run", help="run an experiment described by a scene file (docs/scenes.md)")
    r.add_argument("scene", help="scene TOML file")
    r.add_argument("--seed", type=int, help="meso-structure seed (default: the scene's)")
    r.add_argument("--seeds", type=int, nargs="+", help="several seeds: DIR/seed<N>/ each, statistics in the JSON")
    r.add_argument("--smoke", action="store_true", help="the scene's [smoke] variant (coarse mix, fast loading: about 10 s to 2 min on one core)")
    r.add_argument("--out", required=True, help="output directory (new or empty; see --overwrite)")
    r.add_argument("--overwrite", action="store_true", help="empty a non-empty --out first")
    r.add_argument("--json", help="write the summary JSON here")
    r.add_argument("--field-every", dest="field_every", type=int, help="steps between strut-field VTU files")
    r.add_argument("--progress", action="store_true", help="progress bar")
    r.add_argument("--lattice-mpi", dest="lattice_mpi", help="under mpirun: 'distributed' (each rank owns a part of "
                   "the lattice) or 'replicated' (every rank holds it all); default: the scene's [control] "
                   "lattice_mpi ('distributed')")
    r.add_argument("--checkpoint-every", dest="checkpoint_every", type=int,
                   help="steps between checkpoints in --out (the last two are kept; under mpirun one file per rank)")
    r.add_argument("--max-steps", dest="max_steps", type=int, help="the largest plan accepted (default: 10⁸ steps "
                   "and an estimated 24 h; a larger plan is refused before computing)")
    r.add_argument("--resume", action="store_true", help="continue the run in --out from its last complete "
                   "checkpoint (same scene, options and number of ranks), bit for bit")
    r.set_defaults(func=cmd_run)
    return r
