"""Boundary conditions of the explicit lattice solver (paper Section 5, eqs. 15–17). Units: N, mm, s, tonne.

* :class:`Fixed` — DOFs held (velocity 0): clamped nodes, or a sliding support (only the normal DOF).
* :class:`Prescribed` — DOFs following a displacement history u(t) (mm).
* :class:`Load` — an external force history F(t) (N) spread over nodes with weights.
* :class:`Platen` — a rigid, massless loading platen glued to a set of nodes, acting along one axis, under
  displacement or load control (switchable during the run), with locked or free rotation about the two
  in-plane axes (eqs. 16–17), and lateral DOFs fixed (glued), free (frictionless) or with Coulomb friction.

DOF numbering per node: 0, 1, 2 = u_x, u_y, u_z; 3, 4, 5 = θ_x, θ_y, θ_z.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .loading import PiecewiseLinear, as_history


def _nodes(nodes, what):
    a = np.unique(np.asarray(nodes, dtype=np.int64).ravel())
    if a.size == 0:
        raise ValueError(f"{what}: the node set is empty (a platen or support on a face with no nodes?)")
    return a


def _dofs(dofs, what):
    d = tuple(int(x) for x in (dofs if np.ndim(dofs) else (dofs,)))
    for x in d:
        if x not in range(6):
            raise ValueError(f"{what}: DOF {x} is invalid: use 0–5 (u_x, u_y, u_z, θ_x, θ_y, θ_z)")
    return d


@dataclass(frozen=True)
class Fixed:
    """Hold ``dofs`` of ``nodes`` (velocity 0). A sliding support is Fixed(nodes, dofs=(normal axis,))."""
    nodes: np.ndarray
    dofs: tuple = (0, 1, 2)
    name: str = "fixed"

    def __post_init__(self):
        object.__setattr__(self, "nodes", _nodes(self.nodes, f"Fixed '{self.name}'"))
        object.__setattr__(self, "dofs", _dofs(self.dofs, f"Fixed '{self.name}'"))


@dataclass(frozen=True)
class Prescribed:
    """``dofs`` of ``nodes`` follow the displacement (or rotation) history u(t) (mm or rad)."""
    nodes: np.ndarray
    dofs: tuple
    history: PiecewiseLinear
    name: str = "prescribed"

    def __post_init__(self):
        object.__setattr__(self, "nodes", _nodes(self.nodes, f"Prescribed '{self.name}'"))
        object.__setattr__(self, "dofs", _dofs(self.dofs, f"Prescribed '{self.name}'"))
        object.__setattr__(self, "history", as_history(self.history))


@dataclass(frozen=True)
class Load:
    """External force history F(t) (N) on ``dof`` of ``nodes``, split by ``weights`` (default equal; sum 1)."""
    nodes: np.ndarray
    dof: int
    history: PiecewiseLinear
    weights: np.ndarray | None = None
    name: str = "load"

    def __post_init__(self):
        object.__setattr__(self, "nodes", _nodes(self.nodes, f"Load '{self.name}'"))
        object.__setattr__(self, "dof", _dofs(self.dof, f"Load '{self.name}'")[0])
        object.__setattr__(self, "history", as_history(self.history))
        w = np.full(len(self.nodes), 1.0 / len(self.nodes)) if self.weights is None else np.asarray(self.weights, float)
        if w.shape != (len(self.nodes),) or abs(w.sum() - 1) > 1e-9:
            raise ValueError(f"Load '{self.name}': weights must have one entry per node and sum to 1")
        object.__setattr__(self, "weights", w)


@dataclass(frozen=True)
class Segment:
    """From time ``start`` (s) on, the platen is under ``mode`` control ("displacement" or "load") with
    ``history``: the platen displacement δ(t) (mm, relative to its position at ``start``) or its force F(t) (N)."""
    start: float
    mode: str
    history: PiecewiseLinear

    def __post_init__(self):
        if self.mode not in ("displacement", "load"):
            raise ValueError(f"platen control mode '{self.mode}' is unknown: use 'displacement' or 'load'")
        object.__setattr__(self, "history", as_history(self.history))


@dataclass(frozen=True)
class Platen:
    """A rigid massless platen glued to ``nodes``, acting along ``axis`` (0, 1, 2).

    schedule : Segments in increasing start time; the first starts at 0. Displacement control imposes δ(t);
        load control imposes the total force F(t) the platen applies to the specimen along +axis.
    rotation : "locked" (all glued nodes move by δ along the axis) or "free" (the platen rotates about the two
        in-plane axes through ``pivot`` so that the reaction moments vanish, eqs. 16–17).
    lateral : "fixed" (glued: in-plane translations held), "free" (frictionless) or "friction" (Coulomb friction
        with coefficient ``mu``, node by node: a node sticks while the in-plane force needed to hold it is at most
        μ times its compressive normal reaction, otherwise it slides under the force μN opposing the motion; no
        lateral force under tension — the specimen may then slide freely).
    pivot : in-plane point the rotation is measured about (default: the mass centroid of the nodes).
    mu : friction coefficient (≥ 0) of ``lateral="friction"``.
    """
    nodes: np.ndarray
    axis: int
    schedule: tuple
    rotation: str = "locked"
    lateral: str = "fixed"
    pivot: tuple | None = None
    name: str = "platen"
    mu: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "nodes", _nodes(self.nodes, f"Platen '{self.name}'"))
        if self.axis not in (0, 1, 2):
            raise ValueError(f"Platen '{self.name}': axis = {self.axis!r} is invalid: use 0, 1 or 2")
        if self.rotation not in ("locked", "free"):
            raise ValueError(f"Platen '{self.name}': rotation = '{self.rotation}' is invalid: use 'locked' or 'free'")
        if self.lateral not in ("fixed", "free", "friction"):
            raise ValueError(f"Platen '{self.name}': lateral = '{self.lateral}' is invalid: use 'fixed', 'free' or "
                             "'friction' (with mu)")
        if self.lateral == "friction":
            if self.mu is None or not (np.isfinite(self.mu) and self.mu >= 0):
                raise ValueError(f"Platen '{self.name}': mu = {self.mu!r} is invalid: lateral='friction' needs a "
                                 "friction coefficient mu ≥ 0")
        elif self.mu is not None:
            raise ValueError(f"Platen '{self.name}': mu = {self.mu!r} is given but lateral = '{self.lateral}': "
                             "use lateral='friction'")
        sch = tuple(self.schedule) if not isinstance(self.schedule, Segment) else (self.schedule,)
        if not sch or sch[0].start != 0.0 or any(b.start <= a.start for a, b in zip(sch, sch[1:])):
            raise ValueError(f"Platen '{self.name}': the schedule must start at t = 0 with increasing start times")
        object.__setattr__(self, "schedule", sch)

    @classmethod
    def displacement(cls, nodes, axis, history, **kw):
        return cls(nodes, axis, (Segment(0.0, "displacement", history),), **kw)

    @classmethod
    def load(cls, nodes, axis, history, **kw):
        return cls(nodes, axis, (Segment(0.0, "load", history),), **kw)

    def segment_at(self, t):
        k = 0
        for i, s in enumerate(self.schedule):
            if t >= s.start - 1e-15:
                k = i
        return k, self.schedule[k]
