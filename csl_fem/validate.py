"""One validation pass before any computation (issue 13, docs/reliability.md). Units: N, mm, s, tonne.

Shared by the command line (csl_fem.cli), the problem scripts (problems/*.py) and the scene files: every
parameter is checked for type, finiteness and range *before* anything is computed, unknown keys are refused
with the closest valid name, and output files / directories are created and test-written before the run.
Nothing here replaces a bad value by a default: a zero where zero is meaningless is an error.

Every error is an :class:`InputError` (a ``ValueError``) whose message names the parameter, the value given
and what would be valid, e.g. ``--rate = 0 is invalid: it must be > 0 (mm/s)``.

Public API
----------
InputError                       the exception (subclass of ValueError)
check_keys(given, allowed, where)      unknown keys → InputError with a "did you mean" suggestion
number(name, value, lo=, hi=, lo_open=, hi_open=, integer=, unit=)   a checked float / int
positive(name, value, unit=) / non_negative(name, value, unit=)    shorthands of :func:`number`
choice(name, value, choices)           value must be one of ``choices`` (suggestion on a near miss)
not_applicable(name, value, context)   an option given where it has no meaning → InputError
dataclass_kwargs(cls, table, where)    a TOML table / scene block → checked keyword arguments of a dataclass
prepare_output_file(path, name=)       create the parent directory, test-write the file's directory
prepare_output_dir(path, overwrite=, resume=, name=)  create / check an output directory before the run
on_root(fn, ...)                       run an output pre-flight on MPI rank 0, same outcome on every rank
guarded_main(main, argv, prog)         expected failures → one line on stderr and an exit status, no traceback
"""
from __future__ import annotations

import difflib
import math
import numbers
import os
import tempfile
from collections.abc import Iterable, Mapping

__all__ = ["InputError", "check_keys", "number", "positive", "non_negative", "choice", "not_applicable", "dataclass_kwargs",
           "seed", "no_text", "suggest", "prepare_output_file", "prepare_output_dir", "refuse_output_over_input", "on_root", "guarded_main", "MANIFEST_NAME"]

#: name of the run manifest every output directory gets (csl_fem.io.manifest); it does not make a directory
#: "foreign" for :func:`prepare_output_dir` with ``resume=True``.
MANIFEST_NAME = "run.json"


class InputError(ValueError):
    """Bad input (a parameter, a key, an output path), found before any computation. The message names the
    parameter, the value and what would be valid."""


def suggest(word: str, candidates: Iterable[str]) -> str | None:
    """The closest of ``candidates`` to ``word`` (difflib, cutoff 0.6), or None."""
    m = difflib.get_close_matches(str(word), [str(c) for c in candidates], n=1, cutoff=0.6)
    return m[0] if m else None


def _hint(word, candidates) -> str:
    s = suggest(word, candidates)
    return f" (did you mean '{s}'?)" if s else ""


def check_keys(given: Mapping | Iterable[str], allowed: Iterable[str], where: str) -> None:
    """Refuse keys of ``given`` (a mapping or an iterable of names) that are not in ``allowed``.

    ``where`` names the place, e.g. ``"[shape] of my.toml"``. The message lists every unknown key with the closest
    valid name and the valid keys: ``[shape] of my.toml: unknown key 'sise' (did you mean 'size'?); valid keys: …``.
    """
    allowed = list(allowed)
    keys = list(given.keys()) if isinstance(given, Mapping) else list(given)
    bad = [k for k in keys if k not in allowed]
    if bad:
        parts = [f"'{k}'{_hint(k, allowed)}" for k in bad]
        raise InputError(f"{where}: unknown key{'s' if len(bad) > 1 else ''} {', '.join(parts)}; "
                         f"valid keys: {', '.join(sorted(allowed))}")


def _range_text(lo, hi, lo_open, hi_open) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '≥'} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '≤'} {hi:g}"
    return "a finite number"


def number(name: str, value, *, lo=None, hi=None, lo_open=False, hi_open=False, integer=False, unit: str = ""):
    """``value`` as a float (or an int with ``integer=True``) after checking type, finiteness and range.

    ``lo``/``hi``: bounds (None: unbounded); ``lo_open``/``hi_open``: exclude the bound itself (``lo=0,
    lo_open=True`` is "> 0"). ``unit`` is only printed. Booleans, strings, None, NaN and ±inf are refused; with
    ``integer=True`` a float with a fractional part is refused. Raises :class:`InputError` naming the parameter,
    the value and the valid range, e.g. ``--rate = 0 is invalid: it must be > 0 mm/s``.
    """
    rng = _range_text(lo, hi, lo_open, hi_open)
    u = f" {unit}" if unit else ""
    what = "an integer" if integer else "a finite number"
    if rng == "a finite number":
        rng = ""
    if isinstance(value, bool) or value is None:
        raise InputError(f"{name} = {value!r} is invalid: it must be {what} {rng}{u}".rstrip())
    if isinstance(value, str):
        try:
            value = int(value) if integer else float(value)
        except ValueError:
            raise InputError(f"{name} = {value!r} is invalid: it must be {what} {rng}{u}".rstrip()) from None
    if not isinstance(value, numbers.Real):
        raise InputError(f"{name} = {value!r} is invalid: it must be {what} {rng}{u}".rstrip())
    if integer and isinstance(value, numbers.Integral):     # exact: no detour through float (seeds above 2⁵³)
        v = int(value)
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and (v >= hi if hi_open else v > hi)):
            raise InputError(f"{name} = {value!r} is invalid: it must be {rng}{u}")
        return v
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name} = {value!r} is invalid: it must be {what} {rng}{u}".rstrip())
    if integer:
        if v != int(v):
            raise InputError(f"{name} = {value!r} is invalid: it must be an integer {rng}{u}".rstrip())
        v = int(v)
    bad = ((lo is not None and (v <= lo if lo_open else v < lo))
           or (hi is not None and (v >= hi if hi_open else v > hi)))
    if bad:
        raise InputError(f"{name} = {value!r} is invalid: it must be {rng}{u}")
    return v


def no_text(fn):
    """``fn`` (:func:`number`, :func:`positive`, …) for values read from a file: a string is refused even where it
    spells a number (``records = "4000"`` in TOML is text, a typo for ``records = 4000``)."""
    def checked(name, value, *args, **kw):
        if isinstance(value, str):
            raise InputError(f"{name} = {value!r} is invalid: it is text; write the number without quotes")
        return fn(name, value, *args, **kw)
    checked.__name__, checked.__doc__ = fn.__name__, fn.__doc__
    return checked


SEED_LIMIT = 2 ** 63


def seed(name: str, value) -> int:
    """A meso-structure seed: an integer in [0, 2⁶³), kept exact (never through float)."""
    if isinstance(value, float) and value >= 2 ** 53:
        raise InputError(f"{name} = {value!r} is invalid: a seed must be given as an integer (a float above 2⁵³ "
                         "has lost its last digits)")
    if isinstance(value, int) and not isinstance(value, bool) and not 0 <= value < SEED_LIMIT:
        raise InputError(f"{name} = {value!r} is invalid: a seed must be an integer in [0, 2⁶³) "
                         f"= [0, {SEED_LIMIT - 1}]")
    return number(name, value, lo=0, integer=True)


def positive(name: str, value, unit: str = "", integer: bool = False):
    """:func:`number` with ``> 0``."""
    return number(name, value, lo=0, lo_open=True, unit=unit, integer=integer)


def non_negative(name: str, value, unit: str = "", integer: bool = False):
    """:func:`number` with ``≥ 0``."""
    return number(name, value, lo=0, unit=unit, integer=integer)


def choice(name: str, value, choices: Iterable):
    """``value`` if it is one of ``choices``, else :class:`InputError` with the valid ones and a suggestion."""
    choices = list(choices)
    if value not in choices:
        raise InputError(f"{name} = {value!r} is invalid{_hint(value, [str(c) for c in choices])}: valid values "
                         f"are {', '.join(repr(c) for c in choices)}")
    return value


def dataclass_kwargs(cls, table: Mapping, where: str, prefix: str = "") -> dict:
    """Keyword arguments for the (frozen) dataclass ``cls`` from a mapping (a TOML table, a scene block), checked:
    unknown keys refused with the closest field name (:func:`check_keys`); each value checked against the field's
    default — an int default takes an integer, a float (or None) default a finite number, a bool default a bool, a
    str default a str, a tuple/list default a list of finite numbers — with messages naming ``prefix + key``. Ranges
    and consistency are then the dataclass's own ``__post_init__``. Returns a new dict."""
    import dataclasses
    flds = {f.name: f for f in dataclasses.fields(cls) if not f.name.startswith("_")}
    check_keys(table, flds, where)
    out = {}
    for k, v in table.items():
        f = flds[k]
        d = f.default if f.default is not dataclasses.MISSING else None
        nm = f"{where} {prefix}{k}"
        if v is None:                                  # "not given" where the field allows it (the class decides)
            out[k] = None
        elif isinstance(d, bool):
            if not isinstance(v, bool):
                raise InputError(f"{nm} = {v!r} is invalid: it must be true or false")
            out[k] = v
        elif isinstance(d, str) or (d is None and isinstance(v, str) and not _numeric(v)):
            if not isinstance(v, str):
                raise InputError(f"{nm} = {v!r} is invalid: it must be a string")
            out[k] = v
        elif isinstance(d, int):
            out[k] = number(nm, v, integer=True)
        elif isinstance(d, (tuple, list)) or isinstance(v, (tuple, list)):
            vals = v if isinstance(v, (tuple, list)) else [v]
            out[k] = tuple(number(f"{nm}[{i}]", x) for i, x in enumerate(vals))
        else:
            out[k] = number(nm, v)
    return out


def _numeric(v) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True


def not_applicable(name: str, value, context: str) -> None:
    """An option given where it has no meaning (e.g. ``--diameter`` for a box): refuse it instead of ignoring it."""
    raise InputError(f"{name} = {value!r} does not apply to {context}: remove it")


# ------------------------------------------------------------------------------------------------
# output paths, checked before the run
# ------------------------------------------------------------------------------------------------
def _test_write(directory: str, what: str) -> None:
    try:
        fd, tmp = tempfile.mkstemp(prefix=".csl-write-test-", dir=directory)
        os.close(fd)
        os.remove(tmp)
    except OSError as e:
        raise InputError(f"{what}: cannot write into {directory!r} ({e.strerror or e})") from None


def prepare_output_file(path, name: str = "output file") -> str:
    """Create the parent directory of ``path`` and test-write it, before any computation; return the absolute
    path. Refuses a path that is a directory and a parent that is a file or unwritable (``name``, e.g.
    ``"--json"``, is put in the message)."""
    if path is None or str(path) == "":
        raise InputError(f"{name} = {path!r} is invalid: give a file path")
    p = os.path.abspath(os.fspath(path))
    if os.path.isdir(p):
        raise InputError(f"{name} = {path!r} is a directory: give a file path")
    parent = os.path.dirname(p)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as e:
        raise InputError(f"{name} = {path!r}: cannot create its directory {parent!r} ({e.strerror or e})") from None
    if os.path.exists(p) and not os.access(p, os.W_OK):
        raise InputError(f"{name} = {path!r} exists and is not writable")
    _test_write(parent, f"{name} = {path!r}")
    return p


LOCK_NAME = ".csl-fem.lock"     # csl_fem.io.lock: not an output, ignored by the "not empty" checks
#: what a run writes besides the files its manifest lists at the end (a killed run leaves them unlisted)
_SCRATCH = ("history.partial.csv",)


def _entries(p):
    return [e for e in os.listdir(p) if e != LOCK_NAME]


def _inside(path, directory) -> bool:
    path, directory = os.path.realpath(path), os.path.realpath(directory)
    return path == directory or path.startswith(directory.rstrip(os.sep) + os.sep)


def _is_scratch(rel: str) -> bool:
    base = os.path.basename(rel)
    return (base in _SCRATCH or (base.startswith("checkpoint") and base.endswith(".h5"))
            or (base.startswith(".") and ".tmp" in base) or base.startswith(".csl-write-test-"))


def _listed_outputs(p, name, path):
    """The files of ``p`` that its previous run wrote: those its run.json lists, run.json itself and the run's
    scratch files; anything else present makes ``--overwrite`` refuse (the user removes it by hand)."""
    import json
    man = os.path.join(p, MANIFEST_NAME)
    if not os.path.isfile(man):
        raise InputError(f"{name} = {path!r}: --overwrite removes only what an earlier csl-fem run wrote, and this "
                         f"directory has no {MANIFEST_NAME} saying what that is ({len(_entries(p))} entries, e.g. "
                         f"{sorted(_entries(p))[0]!r}): remove its contents by hand, or choose another directory")
    try:
        with open(man, encoding="utf-8") as f:
            listed = set(json.load(f).get("files") or {})
    except (OSError, ValueError, AttributeError) as e:
        raise InputError(f"{name} = {path!r}: --overwrite cannot read {MANIFEST_NAME} ({e}): remove the directory's "
                         "contents by hand, or choose another directory") from None
    found = []
    for root, dirs, names in os.walk(p):
        for nm in names:
            rel = os.path.relpath(os.path.join(root, nm), p)
            if rel not in (MANIFEST_NAME, LOCK_NAME):
                found.append(rel)
    foreign = sorted(r for r in found if r not in listed and not _is_scratch(r))
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise InputError(f"{name} = {path!r}: --overwrite refused: the directory holds files its earlier run did not "
                         f"write (not in its {MANIFEST_NAME}): {', '.join(repr(f) for f in foreign[:3])}{more}; "
                         "move or remove them by hand, or choose another directory")
    return found


def prepare_output_dir(path, overwrite: bool = False, resume: bool = False, name: str = "--out",
                       resumable: bool = False, inputs=()) -> str:
    """Create the output directory ``path`` (and its parents) and test-write it, before any computation.

    A directory that exists and is not empty is refused unless ``overwrite`` or ``resume`` (kept as it is: a run
    continues from its checkpoint). ``overwrite`` removes only what the previous run wrote — the files its
    ``run.json`` lists, ``run.json`` and the run's scratch files (partial history, checkpoints, temporaries) — and
    refuses a directory holding anything else (the user's notes, a killed run's unlisted files) or any of
    ``inputs`` (the run's own input files: scene, material file, mesh). A path that is a file, or a directory that
    cannot be created or written, is refused. ``resumable``: the command has a ``--resume`` (named in the
    message). The caller holds the directory's lock (csl_fem.io.lock) first. Returns the absolute path.
    """
    if path is None or str(path) == "":
        raise InputError(f"{name} = {path!r} is invalid: give a directory path")
    if overwrite and resume:
        raise InputError(f"{name}: --overwrite and --resume exclude each other (overwrite empties the directory, "
                         "resume continues from what is in it)")
    p = os.path.abspath(os.fspath(path))
    if os.path.exists(p) and not os.path.isdir(p):
        raise InputError(f"{name} = {path!r} is a file, not a directory")
    try:
        os.makedirs(p, exist_ok=True)
    except OSError as e:
        raise InputError(f"{name} = {path!r}: cannot create the directory ({e.strerror or e})") from None
    ents = _entries(p)
    if ents and not resume:
        if not overwrite:
            raise InputError(f"{name} = {path!r} is not empty ({len(ents)} entries, e.g. {sorted(ents)[0]!r}): "
                             "results of two runs would mix; use --overwrite to remove an earlier run's files first"
                             + (", --resume to continue a checkpointed run" if resumable else "")
                             + ", or another directory")
        cwd = os.path.abspath(os.getcwd())
        if p in (os.path.abspath(os.sep), os.path.abspath(os.path.expanduser("~"))) \
                or cwd == p or cwd.startswith(p.rstrip(os.sep) + os.sep):
            raise InputError(f"{name} = {path!r}: --overwrite would empty the file-system root, the home directory "
                             "or the working directory (or one above it): give a dedicated output directory")
        held = [q for q in inputs if q is not None and _inside(q, p)]
        if held:
            raise InputError(f"{name} = {path!r}: --overwrite refused: the directory holds an input of this run "
                             f"({os.path.relpath(os.path.realpath(held[0]), os.path.realpath(p))!r}); write the "
                             "results to another directory")
        for rel in _listed_outputs(p, name, path) + [MANIFEST_NAME]:
            q = os.path.join(p, rel)
            try:
                if os.path.lexists(q):
                    os.remove(q)
            except OSError as err:
                raise InputError(f"{name} = {path!r}: --overwrite cannot remove {rel!r} ({err.strerror or err})") \
                    from None
        for root, dirs, _ in os.walk(p, topdown=False):      # the now empty sub-directories of the old run
            for d in dirs:
                try:
                    os.rmdir(os.path.join(root, d))
                except OSError:
                    pass
    _test_write(p, f"{name} = {path!r}")
    return p


def refuse_output_over_input(name: str, path, inputs, writes=()) -> None:
    """An output file (``--json``, ``--out`` of a file) may not be one of the run's ``inputs`` nor one of the
    files the run writes itself (``writes``): refuse it before computing, naming both."""
    if path is None:
        return
    p = os.path.realpath(os.fspath(path))
    for q in inputs:
        if q is not None and os.path.realpath(os.fspath(q)) == p:
            raise InputError(f"{name} = {os.fspath(path)!r} is an input of this run: writing it would destroy it; "
                             "give another file")
    for q in writes:
        if q is not None and os.path.realpath(os.fspath(q)) == p:
            raise InputError(f"{name} = {os.fspath(path)!r} is a file the run writes itself "
                             f"({os.path.basename(p)}): give another file")


# ------------------------------------------------------------------------------------------------
# command-line glue shared by csl-fem and the problem scripts
# ------------------------------------------------------------------------------------------------
def on_root(fn, *args, **kw):
    """Run ``fn`` (an output pre-flight: it creates / empties directories) on MPI rank 0 only and give every rank
    the same outcome: its return value, or an :class:`InputError` with rank 0's message (no rank is left waiting
    in a collective while the others stop). Serial runs (one rank) just call ``fn``."""
    try:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
    except ImportError:  # pragma: no cover - mpi4py is a declared dependency
        comm = None
    if comm is None or comm.size == 1:
        return fn(*args, **kw)
    res = err = None
    if comm.rank == 0:
        try:
            res = fn(*args, **kw)
        except InputError as e:
            err = str(e)
    res, err = comm.bcast((res, err), root=0)
    if err is not None:
        raise InputError(err)
    return res


def guarded_main(main, argv=None, prog: str = "csl-fem") -> int:
    """Call ``main(argv)`` and turn the expected failures into one line on stderr and an exit status, instead of a
    traceback: bad input (ValueError, InputError, a refused checkpoint) → 2, a runtime failure (InstabilityError,
    an unusable checkpoint) → 3, Ctrl-C / SIGTERM → 130. ``CSL_FEM_TRACEBACK=1`` re-raises (for debugging)."""
    import sys
    try:
        return main(argv)
    except (ValueError, RuntimeError, OSError) as e:
        if os.environ.get("CSL_FEM_TRACEBACK"):
            raise
        code = 2 if isinstance(e, ValueError) else 3
        print(f"{prog}: error: {e}", file=sys.stderr, flush=True)
        return code
    except KeyboardInterrupt as e:
        print(f"{prog}: interrupted ({e or 'Ctrl-C'})", file=sys.stderr, flush=True)
        return 130
