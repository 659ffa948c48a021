"""Plots users look at: load–displacement curves, energy evolution, crack paths. Units: N, mm, s, tonne.

All functions write a PNG with matplotlib's Agg backend and return its path.
"""
from __future__ import annotations

import os

import numpy as np


def _savefig(fig, path, dpi=120):
    """``fig.savefig`` through a temporary name (csl_fem.io.atomic): a PNG is complete or absent."""
    from .atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=os.path.splitext(str(path))[1].lstrip(".") or "png")


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (for figures the helpers here do not draw)."""
    return _plt()


def savefig(fig, path, dpi=120):
    """``fig.savefig(path)`` atomically (a PNG is complete or absent); returns ``path``."""
    _savefig(fig, path, dpi)
    return path


def curves(path, series, xlabel, ylabel, title="", hlines=(), figsize=(6, 4.2), legend_size=8, points=(), note=None):
    """series: list of (x, y, label); hlines: (y, linestyle, label) reference lines (e.g. a paper's peak load);
    points: (x, y, label) marked points (e.g. the peak); note: a line of text under the axes (e.g. why the run
    stopped). One axes, one PNG."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=figsize)
    for x, y, lab in series:
        ax.plot(x, y, label=lab)
    for y, ls, lab in hlines:
        ax.axhline(y, color="k", ls=ls, lw=0.8, label=lab)
    for x, y, lab in points:
        ax.plot([x], [y], "o", color="tab:red", ms=5, label=lab, zorder=5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if note:
        import textwrap
        ax.text(0.0, -0.2, textwrap.fill(note, 95), transform=ax.transAxes, ha="left", va="top", fontsize=7)
    ax.grid(alpha=0.3)
    if any(lab for _, _, lab in series) or hlines or points:
        ax.legend(fontsize=legend_size)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


def energies(path, history, x, xlabel, title=""):
    """External work, elastic, dissipated (normal / tangential) and kinetic energy against x (cf. paper Fig. 9c, 11)."""
    h = history
    el = h["W_int"] - h["W_diss_N"] - h["W_diss_T"]
    return curves(path, [(x, h["W_ext"], "external work"), (x, el, "elastic (internal − dissipated)"),
                         (x, h["W_diss_N"], "dissipated, normal W_d,N"), (x, h["W_diss_T"], "dissipated, tangential W_d,T"),
                         (x, h["E_kin"], "kinetic")], xlabel, "energy [N·mm]", title)


def draw_fixture_marks(ax, marks):
    """Draw fixture contact segments [mm] (csl_fem.scene.marks.fixture_marks: (name, kind, ((p0, p1), (q0, q1))))
    as thick green lines with a marker (triangle: a line, pad or lever; square: a platen), each name once."""
    seen = set()
    for name, kind, ((p0, p1), (q0, q1)) in marks:
        ax.plot([p0, q0], [p1, q1], "-", color="tab:green", lw=4, solid_capstyle="butt", zorder=5)
        m = (0.5 * (p0 + q0), 0.5 * (p1 + q1))
        ax.plot([m[0]], [m[1]], "^" if kind in ("line", "pad", "lever") else "s", color="tab:green", ms=5, zorder=6)
        if name not in seen:
            seen.add(name)
            ax.annotate(name, m, xytext=(3, 3), textcoords="offset points", fontsize=7, color="darkgreen", zorder=7)


def crack_map(path, meso, dissipated, plane=(0, 1), title="", threshold=0.02, ax=None, notch_boxes=(), bounds=None,
              zone_boxes=(), marks=(), section=None):
    """Crack path as the contact points of the struts that dissipated energy, projected on a coordinate plane
    (paper Fig. 14b: "zones in which energy is dissipated"), shaded by dissipated energy per unit contact area.
    ``bounds`` = (lo, hi) [mm]: the outline drawn (default: the lattice's bounding box); the figure takes its
    aspect ratio. ``zone_boxes``: (lo, hi) boxes of the lattice zone, drawn dashed blue (their sides inside the
    body are the lattice–FE interfaces); ``marks``: fixture segments (:func:`draw_fixture_marks`); ``section`` =
    (X, Y, inside) grids (csl_fem.scene.marks.body_section): the body's outline drawn from it, the part of the
    bounding box outside the body (notches, cut-outs) grey, instead of the bounding box."""
    plt = _plt()
    own = ax is None
    a, b = plane
    lo, hi = (np.asarray(v, float) for v in bounds) if bounds is not None else (meso.x.min(axis=0),
                                                                                 meso.x.max(axis=0))
    if own:
        r = (hi[b] - lo[b]) / max(hi[a] - lo[a], 1e-12)
        fig, ax = plt.subplots(figsize=(7.0, min(7.0, max(2.2, 6.0 * r + 1.2))))
    d = np.asarray(dissipated) / np.maximum(meso.area, 1e-12)  # N/mm
    ref = d.max() if d.size and d.max() > 0 else 1.0
    sel = d > threshold * ref
    P = meso.contact_point
    if section is None:
        ax.plot([lo[a], hi[a], hi[a], lo[a], lo[a]], [lo[b], lo[b], hi[b], hi[b], lo[b]], "k-", lw=0.8)
    else:
        X, Y, inside = section
        box = (X >= lo[a]) & (X <= hi[a]) & (Y >= lo[b]) & (Y <= hi[b])
        ax.contourf(X, Y, (box & ~inside).astype(float), levels=[0.5, 1.5], colors=["0.85"])
        ax.contour(X, Y, inside.astype(float), levels=[0.5], colors="k", linewidths=0.8)
        m = 0.04 * max(hi[a] - lo[a], hi[b] - lo[b])
        ax.set_xlim(lo[a] - m, hi[a] + m)
        ax.set_ylim(lo[b] - m, hi[b] + m)
    for blo, bhi in notch_boxes:
        ax.fill([blo[a], bhi[a], bhi[a], blo[a]], [blo[b], blo[b], bhi[b], bhi[b]], color="0.85")
    for zlo, zhi in zone_boxes:
        ax.plot([zlo[a], zhi[a], zhi[a], zlo[a], zlo[a]], [zlo[b], zlo[b], zhi[b], zhi[b], zlo[b]], "--",
                color="tab:blue", lw=1.0)
    order = np.argsort(d[sel])
    sc = ax.scatter(P[sel, a][order], P[sel, b][order], c=d[sel][order], s=6, cmap="Greys", vmin=0, vmax=ref)
    if own:
        ax.figure.colorbar(sc, ax=ax, label="dissipated energy / facet area [N/mm]", shrink=0.8, pad=0.02)
    draw_fixture_marks(ax, marks)
    ax.set_aspect("equal")
    ax.set_xlabel("xyz"[a] + " [mm]")
    ax.set_ylabel("xyz"[b] + " [mm]")
    ax.set_title(title, fontsize=9)
    if own:
        fig.tight_layout()
        _savefig(fig, path)
        plt.close(fig)
    return path
