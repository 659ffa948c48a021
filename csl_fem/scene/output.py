"""Files of a scene run (rank 0 only; every file written atomically). Units: N, mm, s.

``curves.csv`` (time and every channel, with a units row), ``summary.json`` (SceneResult.summary()),
``load_displacement.png`` (the driver's force against its displacement, and against each gauge),
``energies.png``, ``crack_map.png`` (contact points of the struts that dissipated energy, in the plane of the
two largest extents of the body, with the lattice zone's boxes dashed and the fixtures in green),
``mesostructure/`` (ParaView: particles, facets, struts with damage, crack opening and dissipated energy at the end
of the run), beside the solver's ``history.csv``/``history.npz``.
"""
from __future__ import annotations

import os

import numpy as np

from ..io import atomic, plots
from ..io.paraview import write_mesostructure
from ..io.results import strut_fields
from .marks import body_section, fixture_marks, zone_outlines

__all__ = ["write_outputs", "write_curves", "crack_map_png", "crack_plane"]


def write_curves(sr, path):
    names = list(sr.values)
    lines = [",".join(["time"] + names), ",".join(["s"] + [sr.channels[n].unit for n in names])]
    t = sr.history["time"]
    for i in range(len(t)):
        lines.append(",".join([f"{t[i]:.10g}"] + [f"{sr.values[n][i]:.10g}" for n in names]))
    atomic.write_text(path, "\n".join(lines) + "\n")
    return path


def crack_plane(scene):
    """The plane of the crack map: across the lines of the line/pad/lever fixtures (a beam's thickness axis) if
    there are any, else the body's two largest extents."""
    from .csg import axis_index
    along = [axis_index(fx.along) for fx in scene.fixtures if fx.along is not None]
    if along:
        k = max(set(along), key=along.count)
        return tuple(i for i in range(3) if i != k)
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    return tuple(sorted(np.argsort(hi - lo, kind="stable")[::-1][:2]))


def crack_map_png(path, scene, built, dissipated, title):
    """The crack map of a run (csl_fem.io.plots.crack_map) in the plane of :func:`crack_plane`: the struts'
    dissipated energy ``dissipated`` [N·mm] at their contact points, the body's section (notches and cut-outs grey),
    the lattice zone that was run (``built.scene``: after a guard's growth) dashed, the fixtures in green."""
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    plane = crack_plane(scene)
    zb = zone_outlines(built.scene.zone.region, built.scene.body)
    return plots.crack_map(path, built.meso, dissipated, plane=plane, bounds=(lo, hi), zone_boxes=zb,
                           section=body_section(scene.body, *plane), marks=fixture_marks(scene, *plane),
                           title=title + ("; dashed: lattice zone" if zb else "; lattice: the whole body"))


def write_outputs(sr, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    files = {}
    files["curves"] = write_curves(sr, os.path.join(out_dir, "curves.csv"))
    drv = sr.scene.driver.name
    F, u = sr.values[f"{drv}.F"], sr.values[f"{drv}.u"]
    series = [(u[1:], F[1:], f"{drv}: F against its displacement")]
    k = sr.peak(f"{drv}.F")["index"]               # the summary's peak (the t = 0 record skipped)
    pts = [(u[k], F[k], f"peak {F[k]:.4g} N at u = {u[k]:.4g} mm")] if k is not None else []
    files["load_displacement"] = plots.curves(os.path.join(out_dir, "load_displacement.png"), series,
                                              f"{drv}.u [mm]", f"{drv}.F [N]", f"{sr.scene.name} (seed {sr.seed})",
                                              points=pts, note=f"stopped by: {sr.stopped_by}")
    for g in sr.scene.gauges:
        files[f"load_{g.name}"] = plots.curves(os.path.join(out_dir, f"load_{g.name}.png"),
                                               [(sr.values[g.name][1:], F[1:], "")], f"{g.name} [mm]", f"{drv}.F [N]",
                                               f"{sr.scene.name}: load against {g.name}")
    files["energies"] = plots.energies(os.path.join(out_dir, "energies.png"), sr.history, u, f"{drv}.u [mm]",
                                       sr.scene.name)
    built = sr.built
    if built is not None and sr.S is not None:
        sf = strut_fields(built.model, sr.S)
        files["crack_map"] = crack_map_png(os.path.join(out_dir, "crack_map.png"), sr.scene, built, sf["dissipated"],
                                           f"{sr.scene.name}: dissipated energy (end of run)")
        files.update({f"vtu_{k}": v for k, v in write_mesostructure(built.meso, os.path.join(out_dir, "mesostructure"),
                                                                     strut_fields=sf).items()})
    files["summary"] = atomic.write_json(os.path.join(out_dir, "summary.json"), sr.summary())
    return files
