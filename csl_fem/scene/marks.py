"""Where a scene's fixtures and lattice zone lie on the plane of a figure (the automatic zone's ``auto_zone.png``
and a run's ``crack_map.png``). Units: mm.
"""
from __future__ import annotations

import numpy as np

from .csg import Box, Union, axis_index

__all__ = ["fixture_marks", "zone_outlines", "body_section"]


def fixture_marks(scene, a, b):
    """Where the fixtures act, drawn in the plane of axes (a, b) [mm]: a list of (name, kind, (p, q)) with p, q the
    ends of the contact segment in that plane — a line's or pad's contact width (a point for a knife edge: p = q),
    each pad of a lever, a platen's face (or its ``within`` box) — on the trace of the fixture's face. Fixtures on a
    face parallel to the plane (its normal neither a nor b) have no trace and are left out; a segment is cut to
    where the face's trace lies on the body (at the middle of the third axis)."""
    from .fe_part import face_plane
    lo, hi = (np.asarray(v, float) for v in scene.body.bounds())
    out = []
    for fx in scene.fixtures:
        for face in (fx.face,) + tuple(fx.also or ()):
            try:
                axis, c = face_plane(face, scene.body, scene.faces)
            except ValueError:
                continue
            if axis not in (a, b):
                continue
            o = b if axis == a else a                      # the in-plane axis along the face's trace
            if fx.kind in ("line", "pad", "lever") and fx.along is not None:
                along = axis_index(fx.along)
                if 3 - axis - along != o:                  # the line runs along o: its trace is the whole face
                    spans = [(lo[o], hi[o])]
                else:
                    w = 0.0 if fx.kind == "line" else 0.5 * (fx.width or 0.0)
                    spans = [(p - w, p + w) for p in (fx.pads if fx.kind == "lever" else (fx.at,))]
            else:
                wl, wh = (np.asarray(fx.within[0], float), np.asarray(fx.within[1], float)) if fx.within \
                    else (lo, hi)
                spans = [(max(lo[o], wl[o]), min(hi[o], wh[o]))]
            k = 3 - a - b
            for s0, e0 in spans:
                for s, e in _on_body(scene.body, axis, c, o, k, 0.5 * (lo[k] + hi[k]), s0, e0):
                    P, Q = np.zeros(3), np.zeros(3)
                    P[axis] = Q[axis] = c
                    P[o], Q[o] = s, e
                    out.append((fx.name, fx.kind, ((P[a], P[b]), (Q[a], Q[b]))))
    return out


def _on_body(body, axis, c, o, k, zk, s, e, n=400):
    """The parts of the segment s ≤ x_o ≤ e on the plane x_axis = c (at x_k = zk) that lie on the body (a face of
    the bounding box may be the body's face only in part: the L-panel's y = 0): [(s, e), …]."""
    if e - s <= 0.0:
        return [(s, e)]
    t = np.linspace(s, e, n + 1)
    P = np.zeros((len(t), 3))
    P[:, axis], P[:, o], P[:, k] = c, t, zk
    on = np.concatenate([[False], body.contains(P, tol=1e-6 * max(1.0, abs(e - s))), [False]])
    starts = np.flatnonzero(~on[:-1] & on[1:])            # runs of points on the body: [start, stop)
    stops = np.flatnonzero(on[:-1] & ~on[1:])
    return [(float(t[i]), float(t[j - 1])) for i, j in zip(starts, stops) if j - 1 > i]


def zone_outlines(region, body):
    """The lattice zone's boxes [mm] as (lo, hi) pairs clipped to the body's bounding box: every part of a Box or a
    Union of boxes (the automatic zone's islands, a hand zone); for another solid its bounding box (an outline, not
    the exact shape). ``region`` None (the whole body is lattice): no outline."""
    if region is None:
        return []
    lo, hi = (np.asarray(v, float) for v in body.bounds())
    parts = region.parts if isinstance(region, Union) else (region,)
    leaves = list(parts) if all(isinstance(p, Box) for p in parts) else [region]
    out = []
    for p in leaves:
        pl, ph = (np.asarray(v, float) for v in p.bounds())
        pl, ph = np.maximum(pl, lo), np.minimum(ph, hi)
        if np.all(ph > pl):
            out.append((pl, ph))
    return out


def body_section(body, a, b, n=600):
    """The body's section at the middle of its third axis, on a grid over the plane (a, b) [mm] one cell beyond its
    bounding box: (X, Y, inside) with inside a bool grid (``body.contains``) — the crack map's outline (a notch, the
    cut-out corner of an L-panel, a hole: anything the scene's CSG body has). ``n`` cells along the longer side."""
    lo, hi = (np.asarray(v, float) for v in body.bounds())
    k = 3 - a - b
    h = max(hi[a] - lo[a], hi[b] - lo[b]) / n
    xa = np.arange(lo[a] - 0.5 * h, hi[a] + h, h)        # cell centres: a face of the body falls between two
    xb = np.arange(lo[b] - 0.5 * h, hi[b] + h, h)
    X, Y = np.meshgrid(xa, xb)
    P = np.zeros((X.size, 3))
    P[:, a], P[:, b], P[:, k] = X.ravel(), Y.ravel(), 0.5 * (lo[k] + hi[k])
    return X, Y, body.contains(P).reshape(X.shape)
