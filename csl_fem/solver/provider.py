"""The force-provider protocol of the explicit loop (paper Section 5, eqs. (14)–(20)).

Units: N, mm, s, tonne (energies N·mm, velocities mm/s).

A *provider* adds internal forces on lattice DOFs every step of :class:`csl_fem.solver.explicit.ExplicitSolver`
(e.g. a statically condensed elastic FE region, eqs. (18)–(27), :mod:`csl_fem.fe.providers`).  The solver calls,
every step n (time t_n):

1. ``forces(U, t)`` → the (n_nodes, 6) internal-force contribution at U^n (added to the lattice's F, so the
   equation of motion is M Q̈ = F_ext − F_lattice − F_provider);
2. after the free update of eq. (14), for providers that own DOFs (:meth:`ForceProvider.controlled_dofs` not None):
   ``constrain_velocities(step, t, dt, damping, V, Vn, F, Fext, a, b)`` — the same values as one typed, frozen
   :class:`StepContext` (:meth:`ForceProvider.constrain` receives it; the positional form stays the solver's
   call, so existing providers keep working);
3. ``energy()`` (elastic energy stored in the provider at U^n, plus the kinetic energy of its own DOFs as far as
   the solver does not count it) and ``external_work()`` (cumulative work of its own kinematic boundary
   conditions up to t_n).

Once, before the run: ``attach(model)`` then ``stiffness_rows()`` ((n_nodes, 6) row sums of |K| on lattice DOFs,
added to the lattice's Gershgorin rows for the critical step).  At output steps: ``record()`` (dict of scalars for
the history).  Checkpoints: ``get_state()`` / ``set_state()``.

Providers that own DOFs expose them: :meth:`ForceProvider.dof_mass` (the lumped mass of each of its nodes, tonne)
and :meth:`ForceProvider.dof_velocities` (their half-step velocities V^{n+1/2} after the last step, mm/s), so that a
solver or a post-processor can book their kinetic energy ½ Σ M_I V_I·V_I itself.  Plain providers return None.
"""
from __future__ import annotations

import typing
from dataclasses import dataclass

import numpy as np

__all__ = ["ForceProvider", "StepContext"]


@dataclass(frozen=True)
class StepContext:
    """What the solver knows right after the free update of step n (eq. (14)), for :meth:`ForceProvider.constrain`.

    Attributes:
        step: the step index n (0 for the first step, whose update is V^{1/2} = V^0 + (Δt/2) M⁻¹ f).
        t: t_n [s].
        dt: Δt [s].
        damping: the mass-proportional damping coefficient C [1/s].
        a, b: the coefficients of eq. (14), V^{n+1/2} = a V^{n−1/2} + b M⁻¹ (F_ext − F): a = (1 − ν)/(1 + ν),
            b = Δt/(1 + ν), ν = CΔt/2 (step 0: a = 1, b = Δt/2).
        V: V^{n−1/2} (n_nodes, 6) [mm/s, rad/s] (read only).
        Vn: V^{n+1/2} (n_nodes, 6) after the free update; the provider may overwrite its ``controlled_dofs``.
        F: the internal forces at U^n, lattice + all providers (n_nodes, 6) [N, N·mm] (read only).
        Fext: the external forces at t_n (n_nodes, 6) [N, N·mm] (read only).

    The arrays are the solver's own buffers (no copy): the context is frozen (its fields cannot be rebound), the
    arrays are not.
    """

    step: int
    t: float
    dt: float
    damping: float
    a: float
    b: float
    V: np.ndarray
    Vn: np.ndarray
    F: np.ndarray
    Fext: np.ndarray


class ForceProvider:
    """Interface of an object that adds internal forces on lattice DOFs in the explicit loop (N, mm).

    The solver calls, every step n: ``forces(U, t)`` → (n_nodes, 6) internal-force contribution at U^n
    (added to the lattice's F, so the equation of motion is M Q̈ = F_ext − F_lattice − F_provider);
    ``energy()`` → elastic energy stored in the provider at U^n (N·mm); ``external_work()`` → cumulative
    work done on the provider by its own kinematic boundary conditions up to t_n (N·mm).
    Once: ``stiffness_rows()`` → (n_nodes, 6) row sums of |K| the provider attaches to lattice DOFs (for
    the critical time step). At output steps: ``record()`` → dict of scalars for the history.
    See the module docstring for the optional hooks of providers with DOFs of their own.
    """

    def forces(self, U, t):
        raise NotImplementedError

    def energy(self) -> float:
        return 0.0

    def external_work(self) -> float:
        return 0.0

    def stiffness_rows(self):
        raise NotImplementedError

    def record(self) -> dict:
        return {}

    def get_state(self) -> dict:
        """History the provider carries between steps (scalars, arrays or None), for checkpoints."""
        return {}

    def set_state(self, state: dict) -> None:
        """Restore what :meth:`get_state` returned."""

    # Optional: providers that own DOFs of their own (e.g. an FE region whose interface DOFs carry lattice slave
    # nodes, csl_fem.fe.providers.LatticeSlaveFERegion).  The defaults do nothing, so plain providers are unaffected.
    def attach(self, model) -> None:
        """Called once by the solver, before :meth:`stiffness_rows`, with the lattice model."""

    def controlled_dofs(self):
        """Flat lattice DOF indices (6 i + d) whose velocities :meth:`constrain_velocities` sets, or None."""
        return None

    def constrain_velocities(self, step, t, dt, damping, V, Vn, F, Fext, a, b) -> None:
        """Called every step right after the free update V^{n+1/2} = a V^{n-1/2} + b M⁻¹(F_ext − F) (eq. (14)) with
        V = V^{n-1/2}, Vn = V^{n+1/2}, F (lattice + all providers) and F_ext at t_n: may overwrite Vn on
        :meth:`controlled_dofs` (which carry no boundary condition).  ``energy()`` and ``external_work()`` are
        read after this call.

        The default packs the arguments into a :class:`StepContext` and calls :meth:`constrain`, so a new provider
        only implements ``constrain(ctx)``; a provider may instead override this positional form (no object per
        step)."""
        self.constrain(StepContext(step=int(step), t=float(t), dt=float(dt), damping=float(damping), a=float(a),
                                   b=float(b), V=V, Vn=Vn, F=F, Fext=Fext))

    def constrain(self, ctx: StepContext) -> None:
        """The typed form of :meth:`constrain_velocities` (default: nothing)."""

    def dof_mass(self) -> typing.Optional[np.ndarray]:
        """(k,) lumped mass [tonne] of each node of the provider's own DOFs (3 translations each), or None."""
        return None

    def dof_velocities(self) -> typing.Optional[np.ndarray]:
        """(k, 3) velocities V^{n+1/2} [mm/s] of the provider's own DOFs after the last step, or None."""
        return None
