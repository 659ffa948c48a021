"""CSL meso-scale material parameters and per-strut constants (Cusatis, Bažant & Cedolin 2005, §4 and §6).

Units everywhere: N, mm, s, tonne.  Stresses and moduli in MPa (N/mm²), fracture energies in N/mm,
lengths in mm, densities in tonne/mm³, strains dimensionless, angles in rad.

Contents
--------
``CSLMaterial``
    Frozen dataclass of the meso-level parameters with the paper's Section 6 defaults (Ballatore
    concrete), full input validation and the derived quantities: the strength function σ_0(ω), the
    branch angle ω_0, the characteristic lengths ℓ_t^cr, ℓ_s^cr and the slopes K_t, K_s, n_t of eq. (13).
``strut_constants(mat, length, l_a, l_m)``
    The (n_struts, NP) float64 array of per-strut constants read by the Numba kernel
    (``csl_fem.lattice.constitutive``); column indices are the module constants ``P_*``.
``global_constants(mat)``
    The 1D float64 array of material constants read by the kernel; indices ``G_*``.
``snapback_report(P)``
    How many struts the snap-back guard treated, and their length range.

Reconstructed parts (see docs/constitutive.md): σ_0(ω) hyperbola + elliptical cap (the paper only
describes it in words), the snap-back guard, and the reading of K(ω) of eq. (11) as a slope in the
Euclidean (ε_N, ε_T) plane (the plane in which eq. (13) is energy-consistent).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "CSLMaterial", "strut_constants", "global_constants", "snapback_report", "series_modulus",
    "STRENGTH_FUNCTIONS", "DEFAULT_LCR_RATIO_MIN", "LINKS", "INDEPENDENT",
    "P_E", "P_INV_E", "P_LEN", "P_KT", "P_KS", "P_NT", "P_SCALE", "P_ST", "P_SS", "NP", "NPK",
    "G_ALPHA", "G_INV_ALPHA", "G_SIGT", "G_SIGS", "G_SIGS2", "G_HB", "G_MU2", "G_SIGC", "G_CAPA",
    "G_BETA", "G_MU", "G_KC", "G_NC", "G_LAM0", "G_INV_LAM0", "G_W0", "G_SW0", "G_IW0T", "G_IW0C",
    "G_MODEL", "G_SLOPEC", "G_SIG0MIN", "NG", "SLOPE_PLANES",
]

HALF_PI = 0.5 * math.pi

#: Accepted values of ``CSLMaterial.strength_function`` (index = value stored in ``G_MODEL``).
STRENGTH_FUNCTIONS = ("hyperbola_cap", "ldpm_parabola")

#: Accepted values of ``CSLMaterial.slope_plane``: the plane in which K(ω) of eqs. (11)/(13) is a slope
#: (docs/constitutive.md §2.1). "effective" (default): the literal reading, K used directly as the slope
#: of eq. (10) — pure shear then dissipates ≈ 3.8–3.9 G_s; reproduces Table 1's G_F. "euclidean": the
#: (ε_N, ε_T) plane, converted by K_eff = K (sin²ω + cos²ω/α) — pure tension G_t, pure shear exactly G_s.
SLOPE_PLANES = ("euclidean", "effective")

#: Snap-back guard: every strut is given ℓ^cr ≥ DEFAULT_LCR_RATIO_MIN · ℓ (tension and shear).
DEFAULT_LCR_RATIO_MIN = 2.0

#: The linked parameters of Section 6: ``linked field → (source field, factor)``; the defaults are
#: ``linked = factor × source`` (E_a = 3 E_m, σ_s = 3 σ_t, σ_c = 40 σ_t, G_s = 16 G_t, K_c = 0.26 E_m; the paper
#: writes E_c for E_m). ``CSLMaterial.scaled``/``for_targets``/``replace(rederive=True)`` re-derive them from
#: their sources unless they are given (docs/constitutive.md §8).
LINKS = {
    "E_a": ("E_m", 3.0),
    "K_c": ("E_m", 0.26),
    "sigma_s": ("sigma_t", 3.0),
    "sigma_c": ("sigma_t", 40.0),
    "G_s": ("G_t", 16.0),
}

#: The fields no other field is derived from and that are not derived themselves, besides the sources of LINKS.
INDEPENDENT = ("E_m", "alpha", "sigma_t", "G_t", "lambda0", "beta", "mu", "n_c", "density")

#: Measured macroscopic properties of the Section 6 parameters and mix on the standard specimens
#: (docs/validation.md §1 and §7, three seeds; E in MPa, f_t and f_c in MPa, G_F in N/mm): the reference of
#: ``CSLMaterial.for_targets``. f_t by the adopted definition (issue 15: the interior strength of the prism with
#: elastic ends, ``--f-t-test dogbone``); ``SECTION6_F_T`` gives it by each definition of ``csl-fem calibrate``.
#: f_c: the 100 mm glued cube's (first) peak.
SECTION6_F_T = {"dogbone": 2.574, "prism": 1.979, "notched-cylinder": 2.416}
SECTION6_PROPERTIES = {"E": 38200.0, "nu": 0.193, "f_t": SECTION6_F_T["dogbone"], "G_F": 0.0851, "f_c": 54.89}

#: The measured scalings of the glued cube's f_c (docs/calibration.md "f_c: which knob"): d ln f_c / d ln σ_s with
#: G_s ∝ σ_s² (the f_c knob of ``csl-fem calibrate``), and d ln f_c / d ln σ_t with σ_s, σ_c following σ_t.
F_C_PER_SIGMA_S = 0.84
F_C_PER_SIGMA_T = 0.75

# ---------------------------------------------------------------------------------------------
# Column indices of the per-strut constants array P (shape (n_struts, NP), float64, C order)
# ---------------------------------------------------------------------------------------------
P_E = 0        #: series-coupled normal modulus E = ℓ/(ℓ_a/E_a + ℓ_m/E_m)  [MPa]
P_INV_E = 1    #: 1/E  [1/MPa]
P_KT = 2       #: K_t of eq. (13) (with this strut's E, ℓ and strength)  [MPa]
P_NT = 3       #: n_t of eq. (13)  [-]
P_SCALE = 4    #: strength scale s ≤ 1 of the snap-back guard: σ_0 of this strut = s·σ_0(ω)  [-]
NPK = 5        #: the kernel reads columns 0 … NPK−1 only; LatticeModel.P holds just these
P_LEN = 5      #: strut length ℓ  [mm] (information)
P_KS = 6       #: K_s of eq. (13)  [MPa] (enters n_t; information)
P_ST = 7       #: tensile strength of this strut s·σ_t  [MPa] (information; the kernel uses P_SCALE)
P_SS = 8       #: shear strength of this strut s·σ_s  [MPa] (information)
NP = 9

# ---------------------------------------------------------------------------------------------
# Indices of the global constants array g (shape (NG,), float64)
# ---------------------------------------------------------------------------------------------
G_ALPHA = 0      #: α  [-]
G_INV_ALPHA = 1  #: 1/α
G_SIGT = 2       #: σ_t  [MPa]
G_SIGS = 3       #: σ_s  [MPa]
G_SIGS2 = 4      #: σ_s²  [MPa²]
G_HB = 5         #: hyperbola coefficient b0 = (μ_h² σ_t² + σ_s²)/σ_t = 2 μ_h² σ_a  [MPa]
G_MU2 = 6        #: μ_h² used in σ_0: μ² for "hyperbola_cap", 0 for "ldpm_parabola"
G_SIGC = 7       #: σ_c  [MPa]
G_CAPA = 8       #: α/β² (elliptical cap)
G_BETA = 9       #: β  [-]
G_MU = 10        #: μ  [-] (information)
G_KC = 11        #: K_c  [MPa]
G_NC = 12        #: n_c  [-]
G_LAM0 = 13      #: λ_0  [-]
G_INV_LAM0 = 14  #: 1/λ_0
G_W0 = 15        #: ω_0  [rad]
G_SW0 = 16       #: sin ω_0 (branch test without atan: ω > ω_0  ⇔  sin ω > sin ω_0)
G_IW0T = 17      #: 1/(π/2 − ω_0)
G_IW0C = 18      #: 1/(ω_0 + π/2)
G_MODEL = 19     #: index of strength_function in STRENGTH_FUNCTIONS
G_SLOPEC = 20    #: c in K_eff = K (sin²ω + c cos²ω): 1/α for slope_plane "euclidean", 1 for "effective"
G_SIG0MIN = 21   #: lower bound of σ_0(ω) over the softening side ω_0 < ω ≤ π/2 (unscaled) [MPa]: below ε = sσ/E
                 #: a virgin strut is elastic and its confinement λ is not needed (kinematics skips it)
NG = 22


def _bad(name, value, valid):
    return ValueError(f"CSLMaterial: {name} = {value!r} is invalid; valid range: {valid}")


@dataclass(frozen=True)
class CSLMaterial:
    """Meso-level CSL parameters (paper §4, values of §6). Units: N, mm, s, tonne; stresses in MPa.

    Parameters (defaults = Section 6, Ballatore concrete)
    -----------------------------------------------------
    E_m : float
        Matrix modulus, the paper's "E_c = 37 GPa" [MPa]. Must be > 0.
    E_a : float
        Aggregate modulus, E_a = 3 E_c [MPa]. Must be > 0.
    alpha : float
        Normal–shear coupling α (E_T = αE), 0 < α ≤ 1.
    sigma_t : float
        Meso tensile strength σ_t [MPa] > 0.
    sigma_s : float
        Meso shear strength (cohesion) σ_s = 3σ_t [MPa] > 0; must exceed μσ_t (hyperbola) and be
        below βσ_c (so that ω_0 < 0 exists).
    G_t : float
        Mode-I meso fracture energy [N/mm] > 0.
    G_s : float
        Mode-II meso fracture energy G_s = 16 G_t [N/mm] > 0.
    lambda0 : float
        Characteristic confinement strain λ_0 of eq. (12) > 0.
    sigma_c : float
        Meso compressive strength σ_c = 40σ_t [MPa] > 0.
    K_c : float
        Initial compressive hardening modulus K_c = 0.26 E_c of eq. (11) [MPa] ≥ 0.
    beta : float
        Aspect ratio β of the elliptical cap > 0.
    mu : float
        Slope μ of the hyperbola asymptote ≥ 0.
    n_c : float
        Exponent n_c of eq. (11) > 0.
    density : float
        Mass density [tonne/mm³] > 0 (concrete ≈ 2.4e-9).
    strength_function : str
        "hyperbola_cap" (default, spec reconstruction) or "ldpm_parabola"
        (σ_0 = 2σ_t/(sin ω + √(sin²ω + 4α cos²ω/r_st²)), r_st = σ_s/σ_t — LDPM 2011; μ is then not
        used by σ_0). Both use the elliptical cap for ω ≤ ω_0.
    slope_plane : str
        Plane in which K(ω) of eqs. (11)/(13) is read as a slope. "effective" (default): literally, K is
        the slope of eq. (10) in the effective (ε, σ) plane; pure tension dissipates G_t, pure shear
        ≈ 3.8–3.9 G_s. With it the Section 6 parameters give the paper's Table 1 G_F (90 N/m vs 91.5).
        "euclidean": K is a slope in the (ε_N, ε_T) plane, K_eff = K(sin²ω + cos²ω/α); pure shear then
        dissipates exactly G_s, as §4's text says, but G_F comes out at half of Table 1 (47 N/m).
        See docs/constitutive.md §2.1.

    Linked parameters (``LINKS``): E_a = 3 E_m, K_c = 0.26 E_m, σ_s = 3 σ_t, σ_c = 40 σ_t, G_s = 16 G_t are
    the Section 6 defaults. ``CSLMaterial(...)`` and ``replace(...)`` take every field literally (a changed
    source does not move its linked fields; ``replace`` warns when it leaves a link broken);
    ``replace(..., rederive=True)``, ``scaled(...)`` and ``for_targets(...)`` re-derive the linked fields from
    their sources unless they are given.
    """

    E_m: float = 37000.0
    E_a: float = 3.0 * 37000.0
    alpha: float = 0.25
    sigma_t: float = 2.2
    sigma_s: float = 3.0 * 2.2
    G_t: float = 0.03
    G_s: float = 16.0 * 0.03
    lambda0: float = 1.0e-3
    sigma_c: float = 40.0 * 2.2
    K_c: float = 0.26 * 37000.0
    beta: float = 1.0
    mu: float = 0.2
    n_c: float = 2.0
    density: float = 2.4e-9
    strength_function: str = "hyperbola_cap"
    slope_plane: str = "effective"

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def paper_section6(cls) -> "CSLMaterial":
        """The parameter set of the paper's Section 6 (Ballatore concrete); the dataclass defaults."""
        return cls()

    def replace(self, rederive=None, **kw) -> "CSLMaterial":
        """A copy with some fields changed (validated again).

        rederive : None (default), True or False
            What happens to the linked fields (``LINKS``: E_a, K_c ← E_m; σ_s, σ_c ← σ_t; G_s ← G_t) of a changed
            source that are not given themselves. ``True``: re-derived (see :meth:`rederived`). ``None``: kept
            as they are, with a ``UserWarning`` naming them if they followed their link before (the behaviour
            of every earlier call, bit for bit). ``False``: kept, silently.
        """
        if rederive:
            return self.rederived(**kw)
        if rederive is None:
            broken = self._links_left_behind(kw)
            if broken:
                import warnings
                warnings.warn("CSLMaterial.replace: " + "; ".join(broken) + " kept (not re-derived): pass "
                              "rederive=True (or use scaled()/for_targets()) to re-derive them, or give them, or "
                              "rederive=False to keep them silently", UserWarning, stacklevel=2)
        return dataclasses.replace(self, **kw)

    def _links_left_behind(self, kw) -> list:
        out = []
        for lk, (src, f) in LINKS.items():
            if src in kw and lk not in kw and float(kw[src]) != getattr(self, src) \
                    and getattr(self, lk) == f * getattr(self, src):
                out.append(f"{lk} = {getattr(self, lk)!r} (= {f:g} {src} before; {src} changed to {kw[src]!r})")
        return out

    def rederived(self, **kw) -> "CSLMaterial":
        """A copy with the fields ``kw`` changed and every linked field (``LINKS``) whose source changed and which
        is not in ``kw`` re-derived: exactly ``factor × new source`` where the link held before (so
        ``CSLMaterial().rederived(sigma_t=2.5)`` equals ``CSLMaterial(sigma_t=2.5, sigma_s=3 * 2.5,
        sigma_c=40 * 2.5)`` bit for bit), otherwise the old ratio linked/source is kept."""
        new = dict(kw)
        for lk, (src, f) in LINKS.items():
            if src in kw and lk not in kw:
                old_src, old_lk = getattr(self, src), getattr(self, lk)
                v = float(kw[src])
                new[lk] = f * v if old_lk == f * old_src else old_lk * (v / old_src)
        return dataclasses.replace(self, **new)

    def scaled(self, **factors) -> "CSLMaterial":
        """A copy with fields multiplied by the given factors, e.g. ``scaled(E_m=1.1, sigma_t=0.9, G_t=1.3)``;
        the linked fields (``LINKS``) follow their source's factor unless a factor is given for them too.
        Only numeric fields; a factor must be a finite number > 0 (``ValueError`` naming the field otherwise)."""
        names = {f.name for f in dataclasses.fields(self)}
        new = {}
        for k, f in factors.items():
            if k not in names or k in ("strength_function", "slope_plane"):
                raise ValueError(f"CSLMaterial.scaled: {k!r} is not a numeric CSLMaterial field; valid: "
                                 f"{sorted(names - {'strength_function', 'slope_plane'})}")
            if isinstance(f, bool) or not isinstance(f, (int, float, np.integer, np.floating)) \
                    or not (math.isfinite(float(f)) and float(f) > 0):
                raise ValueError(f"CSLMaterial.scaled: the factor of {k} = {f!r} is invalid; valid: a finite "
                                 "number > 0")
            new[k] = getattr(self, k) * float(f)
        return self.rederived(**new)

    @classmethod
    def for_targets(cls, E=None, f_t=None, G_F=None, f_c=None, reference=None, base=None, f_t_test="dogbone",
                    **fields) -> "CSLMaterial":
        """A first estimate of the meso parameters for macroscopic targets, by the scalings the model obeys
        (no simulation): E ∝ E_m, f_t ≈ ∝ σ_t, G_F ≈ ∝ G_t, and f_c ∝ σ_s^0.84 σ_t^0.75 (``F_C_PER_SIGMA_S``,
        ``F_C_PER_SIGMA_T``: σ_s is the f_c knob, G_s ∝ σ_s² keeping ℓ_s^cr), each relative to ``reference``
        (default ``SECTION6_PROPERTIES`` with f_t by the definition ``f_t_test`` — "dogbone" (default, issue 15),
        "prism" or "notched-cylinder", ``SECTION6_F_T``: what ``base`` = the Section 6 parameters give on the
        standard specimens with the Section 6 mix). Units: E, f_t, f_c in MPa, G_F in N/mm. The linked fields
        follow (``scaled``); ``f_c`` then sets σ_s (and G_s) on its own. ``fields`` are set literally afterwards.
        Use ``csl_fem.calibrate`` to identify the parameters by the model's own tests.
        """
        if reference is None:
            if f_t_test not in SECTION6_F_T:
                raise ValueError(f"CSLMaterial.for_targets: f_t_test = {f_t_test!r} is invalid; valid: "
                                 f"{sorted(SECTION6_F_T)}")
            ref = dict(SECTION6_PROPERTIES, f_t=SECTION6_F_T[f_t_test])
        else:
            ref = dict(reference)
        base = cls() if base is None else base
        fac = {}
        for name, v, field in (("E", E, "E_m"), ("f_t", f_t, "sigma_t"), ("G_F", G_F, "G_t")):
            if v is not None:
                if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v) and v > 0):
                    raise ValueError(f"CSLMaterial.for_targets: {name} = {v!r} is invalid; valid: a finite number > 0")
                fac[field] = float(v) / ref[name]
        m = base.scaled(**fac) if fac else base
        if f_c is not None:
            if not (isinstance(f_c, (int, float, np.integer, np.floating)) and math.isfinite(f_c) and f_c > 0):
                raise ValueError(f"CSLMaterial.for_targets: f_c = {f_c!r} is invalid; valid: a finite number > 0")
            f_c_est = ref["f_c"] * fac.get("sigma_t", 1.0) ** F_C_PER_SIGMA_T   # σ_s, σ_c followed σ_t
            k = (float(f_c) / f_c_est) ** (1.0 / F_C_PER_SIGMA_S)
            m = dataclasses.replace(m, sigma_s=m.sigma_s * k, G_s=m.G_s * k * k)
        return dataclasses.replace(m, **fields) if fields else m

    def links(self) -> dict:
        """``{linked field: {"source", "factor" (Section 6), "ratio" (this material's linked/source), "follows"}}``."""
        return {lk: {"source": src, "factor": f, "ratio": getattr(self, lk) / getattr(self, src),
                     "follows": getattr(self, lk) == f * getattr(self, src)} for lk, (src, f) in LINKS.items()}

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        def num(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise _bad(name, v, "a real number")
            v = float(v)
            if not math.isfinite(v):
                raise _bad(name, v, "a finite real number")
            object.__setattr__(self, name, v)
            return v

        for name in ("E_m", "E_a", "sigma_t", "sigma_s", "G_t", "G_s", "lambda0", "sigma_c",
                     "beta", "n_c", "density"):
            if not num(name) > 0.0:
                raise _bad(name, getattr(self, name), "> 0")
        a = num("alpha")
        if not (0.0 < a <= 1.0):
            raise _bad("alpha", a, "(0, 1]")
        if not num("mu") >= 0.0:
            raise _bad("mu", self.mu, ">= 0")
        if not num("K_c") >= 0.0:
            raise _bad("K_c", self.K_c, ">= 0")
        if self.strength_function not in STRENGTH_FUNCTIONS:
            raise _bad("strength_function", self.strength_function, f"one of {STRENGTH_FUNCTIONS}")
        if self.slope_plane not in SLOPE_PLANES:
            raise _bad("slope_plane", self.slope_plane, f"one of {SLOPE_PLANES}")
        if self.strength_function == "hyperbola_cap" and not self.sigma_s > self.mu * self.sigma_t:
            raise _bad("sigma_s", self.sigma_s,
                       f"> mu*sigma_t = {self.mu * self.sigma_t!r} (hyperbola through (sigma_t,0) and "
                       "(0,sigma_s) with asymptote slope mu needs sigma_s > mu*sigma_t)")
        if not self.sigma_s < self.beta * self.sigma_c:
            raise ValueError(
                f"CSLMaterial: sigma_s = {self.sigma_s!r}, sigma_c = {self.sigma_c!r}, beta = {self.beta!r} "
                f"are invalid; valid range: sigma_s < beta*sigma_c (= {self.beta * self.sigma_c!r}); otherwise "
                "the elliptical cap lies below the shear strength and no omega_0 < 0 exists")
        # ω_0 must exist: computing it raises ValueError (naming sigma_c/beta) if not.
        _ = self.omega_0

    # ------------------------------------------------------------------ strength function σ_0(ω)
    @property
    def mu_h2(self) -> float:
        """μ² as used in σ_0: μ² for "hyperbola_cap", 0 for "ldpm_parabola" (the LDPM parabola is the
        μ → 0 limit of the hyperbola through (σ_t, 0) and (0, σ_s))."""
        return self.mu ** 2 if self.strength_function == "hyperbola_cap" else 0.0

    @property
    def sigma_a(self) -> float:
        """Centre of the hyperbola σ_a = (σ_t² + σ_s²/μ²)/(2σ_t) [MPa] (inf when μ_h = 0)."""
        m2 = self.mu_h2
        return math.inf if m2 == 0.0 else (self.sigma_t ** 2 + self.sigma_s ** 2 / m2) / (2 * self.sigma_t)

    @property
    def _hb(self) -> float:
        # b0 = 2 μ² σ_a written without dividing by μ (finite for μ = 0)
        return (self.mu_h2 * self.sigma_t ** 2 + self.sigma_s ** 2) / self.sigma_t

    def sigma0_tension_branch(self, omega):
        """Hyperbola (or LDPM parabola) branch of σ_0(ω) in effective stress [MPa], eq. (10) notation.

        Positive root of A σ² + B σ − σ_s² = 0, A = α cos²ω − μ² sin²ω, B = 2μ²σ_a sin ω, written as
        σ = 2σ_s²/(B + √(B² + 4Aσ_s²)) (no cancellation, finite at A = 0). Valid for ω > −atan(√α/μ);
        NaN/inf below (where the ray misses the branch)."""
        w = np.asarray(omega, dtype=float)
        s, c = np.sin(w), np.cos(w)
        A = self.alpha * c * c - self.mu_h2 * s * s
        B = self._hb * s
        with np.errstate(invalid="ignore", divide="ignore"):
            den = B + np.sqrt(np.maximum(B * B + 4.0 * A * self.sigma_s ** 2, 0.0))
            out = np.where(den > 0.0, 2.0 * self.sigma_s ** 2 / np.where(den > 0, den, 1.0), np.inf)
        return out if out.ndim else float(out)

    def sigma0_cap(self, omega):
        """Elliptical cap σ_N²/σ_c² + σ_T²/(βσ_c)² = 1 in effective stress: σ_c/√(sin²ω + α cos²ω/β²) [MPa]."""
        w = np.asarray(omega, dtype=float)
        out = self.sigma_c / np.sqrt(np.sin(w) ** 2 + self.alpha * np.cos(w) ** 2 / self.beta ** 2)
        return out if out.ndim else float(out)

    def sigma0(self, omega):
        """Initial effective strength σ_0(ω) [MPa] of eq. (10): hyperbola (or parabola) for ω > ω_0,
        elliptical cap for ω ≤ ω_0. ω in [−π/2, π/2] rad; accepts scalars or arrays."""
        w = np.asarray(omega, dtype=float)
        out = np.where(w > self.omega_0, self.sigma0_tension_branch(w), self.sigma0_cap(w))
        return out if out.ndim else float(out)

    @cached_property
    def omega_0(self) -> float:
        """ω_0 < 0 [rad]: the angle where the tension/shear branch meets the elliptical cap.

        The branch is finite on (ω_A, 0], ω_A = −atan2(√α, μ_h) (ray parallel to the asymptote), and
        → +∞ at ω_A; the cap is finite. Among the crossings in (ω_A, 0) we take the largest (so that the
        branch lies below the cap on (ω_0, 0]), bracketed by a grid scan and refined with brentq."""
        wA = -math.atan2(math.sqrt(self.alpha), math.sqrt(self.mu_h2))
        f = lambda w: float(self.sigma0_tension_branch(w)) - float(self.sigma0_cap(w))  # noqa: E731
        lo = wA + 1e-12 * max(1.0, abs(wA))
        grid = np.linspace(0.0, lo, 4001)
        vals = np.array([f(w) for w in grid])
        if not vals[0] < 0.0:
            raise _bad("sigma_c", self.sigma_c, f"> sigma_s/beta = {self.sigma_s / self.beta!r} (no omega_0)")
        idx = np.nonzero(~(vals < 0.0))[0]
        if idx.size == 0:  # pragma: no cover - branch → inf at ω_A guarantees a crossing
            raise _bad("beta", self.beta, "a value for which the cap meets the hyperbola (no omega_0 found)")
        k = idx[0]
        b_hi, b_lo = grid[k - 1], grid[k]
        if not math.isfinite(vals[k]):
            b_lo = grid[k]
            # refine the bracket next to the singularity
            while not math.isfinite(f(b_lo)):
                b_lo = 0.5 * (b_lo + b_hi)
        return float(brentq(f, b_lo, b_hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))

    @property
    def sigma0_at_omega0(self) -> float:
        """σ_0(ω_0) [MPa] (continuity point of the two branches)."""
        return float(self.sigma0_cap(self.omega_0))

    # ------------------------------------------------------------------ fracture constants, eq. (13)
    def lt_cr(self, E=None):
        """ℓ_t^cr = 2 E G_t / σ_t² [mm] (eq. 13); E defaults to E_m (=E_c). Array-friendly."""
        E = self.E_m if E is None else np.asarray(E, dtype=float)
        return 2.0 * E * self.G_t / self.sigma_t ** 2

    def ls_cr(self, E=None):
        """ℓ_s^cr = 2 α E G_s / σ_s² [mm] (eq. 13); E defaults to E_m (=E_c). Array-friendly."""
        E = self.E_m if E is None else np.asarray(E, dtype=float)
        return 2.0 * self.alpha * E * self.G_s / self.sigma_s ** 2

    def K_t(self, length, E=None):
        """K_t = 2E/(ℓ_t^cr/ℓ − 1) [MPa] of eq. (13) (no snap-back guard; see strut_constants)."""
        E = self.E_m if E is None else np.asarray(E, dtype=float)
        return 2.0 * E / (self.lt_cr(E) / np.asarray(length, dtype=float) - 1.0)

    def K_s(self, length, E=None):
        """K_s = 2αE/(ℓ_s^cr/ℓ − 1) [MPa] of eq. (13) (no snap-back guard)."""
        E = self.E_m if E is None else np.asarray(E, dtype=float)
        return 2.0 * self.alpha * E / (self.ls_cr(E) / np.asarray(length, dtype=float) - 1.0)

    def n_t(self, length, E=None):
        """n_t = ln[K_t/(K_t − K_s)] / ln(1 − 2ω_0/π) of eq. (13) [-] (no snap-back guard).
        Raises ValueError where it is undefined (K_s ≥ K_t or ℓ ≥ ℓ^cr)."""
        kt, ks = self.K_t(length, E), self.K_s(length, E)
        kt, ks = np.broadcast_arrays(np.asarray(kt, float), np.asarray(ks, float))
        bad = ~((kt > 0) & (ks > 0) & (ks < kt))
        if np.any(bad):
            raise ValueError(f"n_t of eq. (13) undefined for length(s) {np.asarray(length)[bad]!r} mm: "
                             "needs 0 < K_s < K_t, i.e. l < l_t^cr, l < l_s^cr and K_s < K_t")
        out = np.log(kt / (kt - ks)) / math.log(1.0 - 2.0 * self.omega_0 / math.pi)
        return out if out.ndim else float(out)


def series_modulus(mat: CSLMaterial, length, l_a, l_m):
    """Series-coupled normal modulus E = ℓ/(ℓ_a/E_a + ℓ_m/E_m) [MPa] (paper §4). Lengths in mm."""
    length = np.asarray(length, dtype=float)
    return length / (np.asarray(l_a, float) / mat.E_a + np.asarray(l_m, float) / mat.E_m)


def strut_constants(mat: CSLMaterial, length, l_a, l_m, *, lcr_ratio_min: float = DEFAULT_LCR_RATIO_MIN,
                    return_report: bool = False):
    """Per-strut constants for the kernel: array (n_struts, NP) float64, columns P_*.

    Parameters
    ----------
    mat : CSLMaterial
    length, l_a, l_m : array_like (n_struts,)
        Strut length ℓ, aggregate part ℓ_a = R_i + R_j and matrix part ℓ_m = ℓ − ℓ_a [mm].
        ℓ > 0, ℓ_a ≥ 0, ℓ_m ≥ 0 and ℓ_a + ℓ_m = ℓ (relative tolerance 1e-6; tiny negative ℓ_m
        from round-off, ≥ −1e-9 ℓ, is clipped to 0).
    lcr_ratio_min : float > 1
        Snap-back guard. A strut whose ℓ_t^cr/ℓ or ℓ_s^cr/ℓ (with its own E) is below this ratio would
        snap back (ratio ≤ 1, negative K) or have an absurdly steep softening (ratio → 1⁺, K → ∞).
        Its whole strength function is scaled, σ_0 → s σ_0 (σ_t, σ_s, σ_c by the same s ≤ 1, so ω_0 is
        unchanged), with s² = min(ℓ_t^cr/ℓ, ℓ_s^cr/ℓ)/lcr_ratio_min. Since ℓ^cr ∝ 1/σ², both ratios
        become ≥ lcr_ratio_min and K_t, K_s of eq. (13) with the scaled strengths keep the dissipated
        energy per unit area equal to G_t (tension) and G_s (shear). Treated struts have P_SCALE < 1;
        see ``snapback_report``.
    return_report : bool
        If True return (P, snapback_report(P)).

    Raises
    ------
    ValueError
        Bad lengths; or K_s ≥ K_t for some struts (n_t of eq. (13) undefined) — the message names the
        number of such struts and their length range.
    """
    length = np.atleast_1d(np.asarray(length, dtype=float)).ravel()
    l_a = np.broadcast_to(np.asarray(l_a, dtype=float), length.shape).astype(float)
    l_m = np.broadcast_to(np.asarray(l_m, dtype=float), length.shape).astype(float)
    if not lcr_ratio_min > 1.0:
        raise ValueError(f"strut_constants: lcr_ratio_min = {lcr_ratio_min!r} is invalid; valid range: > 1")
    if not np.all(np.isfinite(length) & (length > 0)):
        bad = np.nonzero(~(np.isfinite(length) & (length > 0)))[0]
        raise ValueError(f"strut_constants: length must be finite and > 0 [mm]; {bad.size} struts violate "
                         f"it (first index {bad[0]}, value {length[bad[0]]!r})")
    if not np.all(np.isfinite(l_a) & (l_a >= 0)):
        bad = np.nonzero(~(np.isfinite(l_a) & (l_a >= 0)))[0]
        raise ValueError(f"strut_constants: l_a must be finite and >= 0 [mm]; {bad.size} struts violate it "
                         f"(first index {bad[0]}, value {l_a[bad[0]]!r})")
    if np.any(~np.isfinite(l_m)) or np.any(l_m < -1e-9 * length):
        bad = np.nonzero(~np.isfinite(l_m) | (l_m < -1e-9 * length))[0]
        raise ValueError(f"strut_constants: l_m must be finite and >= 0 [mm]; {bad.size} struts violate it "
                         f"(first index {bad[0]}, value {l_m[bad[0]]!r})")
    l_m = np.maximum(l_m, 0.0)
    mism = np.abs(l_a + l_m - length) > 1e-6 * length
    if np.any(mism):
        i = int(np.nonzero(mism)[0][0])
        raise ValueError(f"strut_constants: l_a + l_m must equal length; {int(mism.sum())} struts violate it "
                         f"(first index {i}: {l_a[i]!r} + {l_m[i]!r} != {length[i]!r})")

    n = length.size
    E = series_modulus(mat, length, l_a, l_m)
    rt = mat.lt_cr(E) / length
    rs = mat.ls_cr(E) / length
    rmin = np.minimum(rt, rs)
    scale = np.where(rmin < lcr_ratio_min, np.sqrt(np.maximum(rmin, 0.0) / lcr_ratio_min), 1.0)
    # ℓ^cr scales with 1/s²; compute the guarded ratios directly (exact for treated struts)
    with np.errstate(divide="ignore"):
        rt_g = np.where(scale < 1.0, rt / scale ** 2, rt)
        rs_g = np.where(scale < 1.0, rs / scale ** 2, rs)
    # a strut with ℓ_a = ℓ and E_a huge is fine; a zero ratio (cannot happen with ℓ > 0) is guarded above
    Kt = 2.0 * E / (rt_g - 1.0)
    Ks = 2.0 * mat.alpha * E / (rs_g - 1.0)
    undefined = ~(Ks < Kt)
    if np.any(undefined):
        idx = np.nonzero(undefined)[0]
        raise ValueError(
            f"strut_constants: n_t of eq. (13) is undefined (K_s >= K_t) for {idx.size} of {n} struts, "
            f"length range [{length[idx].min():.6g}, {length[idx].max():.6g}] mm (first index {idx[0]}: "
            f"K_s = {Ks[idx[0]]:.6g} MPa >= K_t = {Kt[idx[0]]:.6g} MPa). With alpha={mat.alpha}, "
            f"G_t={mat.G_t}, G_s={mat.G_s}, sigma_t={mat.sigma_t}, sigma_s={mat.sigma_s} the material "
            "cannot represent these struts; shorten them or change the fracture parameters.")
    nt = np.log(Kt / (Kt - Ks)) / math.log(1.0 - 2.0 * mat.omega_0 / math.pi)

    P = np.empty((n, NP), dtype=np.float64)
    P[:, P_E] = E
    P[:, P_INV_E] = 1.0 / E
    P[:, P_LEN] = length
    P[:, P_KT] = Kt
    P[:, P_KS] = Ks
    P[:, P_NT] = nt
    P[:, P_SCALE] = scale
    P[:, P_ST] = scale * mat.sigma_t
    P[:, P_SS] = scale * mat.sigma_s
    if return_report:
        return P, snapback_report(P)
    return P


def snapback_report(P) -> dict:
    """Summary of the snap-back guard applied by ``strut_constants`` (struts with P_SCALE < 1).

    Returns dict: n_struts, n_treated, indices (int array), length_min / length_max of the treated
    struts [mm] (nan if none), scale_min (smallest strength scale, 1.0 if none)."""
    P = np.asarray(P)
    treated = np.nonzero(P[:, P_SCALE] < 1.0)[0]
    return {
        "n_struts": int(P.shape[0]),
        "n_treated": int(treated.size),
        "indices": treated,
        "length_min": float(P[treated, P_LEN].min()) if treated.size else math.nan,
        "length_max": float(P[treated, P_LEN].max()) if treated.size else math.nan,
        "scale_min": float(P[treated, P_SCALE].min()) if treated.size else 1.0,
    }


def sigma0_min_softening(mat: CSLMaterial, n: int = 20001, margin: float = 0.99) -> float:
    """A safe lower bound [MPa] of the unscaled σ_0(ω) on the softening side ω_0 < ω ≤ π/2: the minimum on a
    dense grid times ``margin`` (σ_0 is smooth there; the margin covers the grid). A strut whose effective strain
    stays below (scale · this)/E has never left its elastic domain, so f(λ) of eq. (12) cannot enter its law."""
    w = np.linspace(mat.omega_0, HALF_PI, n)[1:]
    s0 = np.asarray(mat.sigma0_tension_branch(w), dtype=float)
    return float(margin * min(np.min(s0[np.isfinite(s0)]), mat.sigma_t))


def global_constants(mat: CSLMaterial) -> np.ndarray:
    """1D float64 array (NG,) of the material constants read by the kernel; indices G_*."""
    g = np.zeros(NG, dtype=np.float64)
    w0 = mat.omega_0
    g[G_ALPHA] = mat.alpha
    g[G_INV_ALPHA] = 1.0 / mat.alpha
    g[G_SIGT] = mat.sigma_t
    g[G_SIGS] = mat.sigma_s
    g[G_SIGS2] = mat.sigma_s ** 2
    g[G_HB] = mat._hb
    g[G_MU2] = mat.mu_h2
    g[G_SIGC] = mat.sigma_c
    g[G_CAPA] = mat.alpha / mat.beta ** 2
    g[G_BETA] = mat.beta
    g[G_MU] = mat.mu
    g[G_KC] = mat.K_c
    g[G_NC] = mat.n_c
    g[G_LAM0] = mat.lambda0
    g[G_INV_LAM0] = 1.0 / mat.lambda0
    g[G_W0] = w0
    g[G_SW0] = math.sin(w0)
    g[G_IW0T] = 1.0 / (HALF_PI - w0)
    g[G_IW0C] = 1.0 / (w0 + HALF_PI)
    g[G_MODEL] = float(STRENGTH_FUNCTIONS.index(mat.strength_function))
    g[G_SLOPEC] = 1.0 / mat.alpha if mat.slope_plane == "euclidean" else 1.0
    g[G_SIG0MIN] = sigma0_min_softening(mat)
    return g
