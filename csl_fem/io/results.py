"""Result files of a simulation: the history (CSV written line by line + NPZ) and strut fields for ParaView.

Units: N, mm, s, tonne (energies N·mm).

The CSV is appended and flushed at every output step, so a run that stops (instability, Ctrl-C, a crash)
keeps everything recorded so far. Strut fields go to ``fields/struts_#####.vtu`` with a ``struts.pvd``
collection (time values) that ParaView opens as a time series.
"""
from __future__ import annotations

import csv
import os

import meshio
import numpy as np


class HistoryWriter:
    """Collects history records (dicts of scalars) in memory and, if ``path`` is given, appends them to a CSV."""

    def __init__(self, path=None):
        self.rows = []
        self.path = path
        self._f = None
        self._w = None

    def append(self, row: dict):
        self.rows.append(row)
        if self.path is None:
            return
        if self._f is None:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            self._f = open(self.path, "w", newline="")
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
        if self._f is not None:
            self._f.close()
            self._f = None
        if npz_path is not None and self.rows:
            np.savez(npz_path, **self.arrays())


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
        meshio.write(os.path.join(self.dir, name), mesh)
        self.entries.append((t, name))
        with open(self.pvd, "w") as fh:
            fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n')
            for tt, nm in self.entries:
                fh.write(f'<DataSet timestep="{tt:.9e}" file="fields/{nm}"/>\n')
            fh.write("</Collection>\n</VTKFile>\n")
