"""Result files of a simulation: the history (CSV written line by line + NPZ) and strut fields for ParaView.

Units: N, mm, s, tonne (energies N·mm).

The CSV is appended and flushed at every output step to ``history.partial.csv`` (a visible "incomplete" name) and
renamed to ``history.csv`` when the run ends — normally or by an exception (instability, Ctrl-C, SIGTERM under a
csl_fem.io.manifest.RunManifest) — so a run that stops keeps everything recorded so far, and a ``history.csv`` is
always a finished file. After a SIGKILL only ``history.partial.csv`` (and the checkpoint) remain. The NPZ, the VTU
files and the PVD collection are written atomically (csl_fem.io.atomic). Strut fields go to
``fields/struts_#####.vtu`` with a ``struts.pvd`` collection (time values) that ParaView opens as a time series.
"""
from __future__ import annotations

import csv
import os

import meshio
import numpy as np

from . import atomic


class HistoryWriter:
    """Collects history records (dicts of scalars) in memory and, if ``path`` is given, appends them to a CSV."""

    def __init__(self, path=None):
        self.rows = []
        self.path = path
        self.partial_path = partial_name(path) if path is not None else None
        self._f = None
        self._w = None

    def append(self, row: dict):
        self.rows.append(row)
        if self.path is None:
            return
        if self._f is None:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            self._f = open(self.partial_path, "w", newline="")
            self._w = csv.DictWriter(self._f, fieldnames=list(row.keys()))
            self._w.writeheader()
        self._w.writerow(row)
        self._f.flush()

    def restore(self, rows):
        """Start from the records of a checkpoint: keep them and rewrite the CSV with them."""
        self.rows = []
        if self._f is not None:
            self._f.close()
            self._f = None
        for r in rows:
            self.append(r)

    def arrays(self) -> dict:
        if not self.rows:
            return {}
        return {k: np.array([r[k] for r in self.rows]) for k in self.rows[0]}

    def close(self, npz_path=None):
        """Finish the CSV (fsync, rename ``history.partial.csv`` → ``history.csv``) and write the NPZ atomically."""
        if self._f is not None:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            self._f = None
            os.replace(self.partial_path, self.path)
            atomic.fsync_dir(os.path.dirname(os.path.abspath(self.path)))
        if npz_path is not None and self.rows:
            atomic.savez(npz_path, **self.arrays())


def partial_name(path) -> str:
    """``…/history.csv`` → ``…/history.partial.csv``: the name a CSV has while it is being written."""
    root, ext = os.path.splitext(os.fspath(path))
    return f"{root}.partial{ext}"


def strut_fields(model, S):
    """Per-strut fields from the constitutive state: damage, crack opening (mm), dissipated energy (N·mm)."""
    from ..lattice.constitutive import state_fields
    from ..lattice.material import P_E
    E = model.P[:, P_E]
    f = state_fields(S, model.P, model.g)
    eps = f["eps"]
    with np.errstate(divide="ignore", invalid="ignore"):
        damage = np.where(eps > 0, 1.0 - f["sig"] / (E * eps), 0.0)
    damage = np.clip(damage, 0.0, 1.0)
    opening = model.length * np.maximum(f["eN"] - f["sN"] / E, 0.0)
    vol = model.volume
    return {"damage": damage, "crack_opening": opening, "dissipated": (f["DN"] + f["DT"]) * vol,
            "dissipated_normal": f["DN"] * vol, "dissipated_tangential": f["DT"] * vol}


class FieldWriter:
    """Strut fields as a VTU time series (lines between nodes, displaced coordinates) + a PVD collection."""

    def __init__(self, outdir, model):
        self.dir = os.path.join(outdir, "fields")
        os.makedirs(self.dir, exist_ok=True)
        self.model = model
        self.entries = []
        self.pvd = os.path.join(outdir, "struts.pvd")

    def write(self, t, U, S):
        k = len(self.entries)
        name = f"struts_{k:05d}.vtu"
        f = strut_fields(self.model, S)
        mesh = meshio.Mesh(self.model.x, [("line", self.model.struts)],
                           point_data={"displacement": U[:, :3], "rotation": U[:, 3:]},
                           cell_data={k2: [v] for k2, v in f.items()})
        with atomic.atomic_path(os.path.join(self.dir, name)) as tmp:
            meshio.write(tmp, mesh, file_format="vtu")
        self.entries.append((t, name))
        text = '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
        for tt, nm in self.entries:
            text += f'<DataSet timestep="{tt:.9e}" file="fields/{nm}"/>\n'
        atomic.write_text(self.pvd, text + "</Collection>\n</VTKFile>\n")


#: default drop after the peak that makes a peak "reached": the load must fall below (1 − PEAK_DROP) × peak
PEAK_DROP = 0.10


def peak_status(force, drop: float = PEAK_DROP, sign: float = 1.0, skip_first: bool = True) -> dict:
    """Whether a recorded peak of ``sign``·force is a real peak (issue 13, "no peak without softening").

    The peak is the maximum of sign·F (the first record, t = 0, skipped with ``skip_first``: it holds the start-up
    impulse); it counts as *reached* when, after it, the load has dropped below (1 − ``drop``) × peak. A run that
    stops while the load still rises (or only levels off) reports ``peak_reached: False``: its "peak" is a lower
    bound of the strength, not the strength. Returns ``{"peak", "peak_index", "peak_is_last_point",
    "peak_reached", "drop_fraction", "drop_after_peak", "F_end_over_peak"}`` (forces in the units of ``force``).
    """
    from ..validate import number
    drop = number("drop", drop, lo=0, hi=1, lo_open=True, hi_open=True)
    f = sign * np.asarray(force, float)
    k0 = 1 if (skip_first and len(f) > 1) else 0
    if len(f) <= k0:
        return {"peak": None, "peak_index": None, "peak_is_last_point": True, "peak_reached": False,
                "drop_fraction": drop, "drop_after_peak": 0.0, "F_end_over_peak": None}
    k = k0 + int(np.argmax(f[k0:]))
    fp = float(f[k])
    fmin = float(f[k:].min())
    dropped = (fp - fmin) / fp if fp > 0 else 0.0
    return {"peak": sign * fp, "peak_index": k, "peak_is_last_point": bool(k == len(f) - 1),
            "peak_reached": bool(fp > 0 and dropped >= drop), "drop_fraction": drop,
            "drop_after_peak": float(dropped), "F_end_over_peak": float(f[-1] / fp) if fp != 0 else None}
