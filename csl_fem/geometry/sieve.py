"""Mix design and discrete sieve curve (paper Section 2, Fig. 1).

Units: N, mm, s, tonne. Densities and contents are in tonne/mm³ (1 kg/m³ = 1e-12 t/mm³); sizes in mm.

The coarse aggregates are represented by N characteristic sizes d_1 = d_0 < … < d_N = d_a on the Fuller
curve F(d) = (d/d_a)^n. The mass fraction ψ_i of size i (mass of size i / total aggregate mass) is either

* ``"fuller"``: the paper's formula ψ_i = (F_{i+1} − F_{i−1})/2, ψ_1 = (F_2 − F_1)/2, ψ_N = (F_N − F_{N−1})/2,
* or given directly (``fractions=...``), as the paper's Section 6 does (5 %/10 %/16 % for 4.75/6.35/10 mm).

Either way the fractions must sum to the coarse fraction F(d_a) − F(d_0). The number of particles of size
i in a volume V is N_i = ψ_i a V/(ρ_a v_i), v_i = π d_i³/6 (Section 2).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math

import numpy as np

KG_M3 = 1e-12  # 1 kg/m³ in tonne/mm³


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} is invalid: it must be a finite number > 0")


@dataclass(frozen=True)
class MixDesign:
    """Concrete mix and aggregate grading (tonne/mm³, mm).

    Defaults are the paper's Section 6 (Ballatore) mix: cement content c = 460 kg/m³, w/c = 0.46,
    a/c = 3.65, d_a = 10 mm, sizes 4.75/6.35/10 mm with mass fractions 5 %/10 %/16 %.

    Attributes
    ----------
    cement_content : cement mass per unit volume of concrete, t/mm³.
    water_cement_ratio, aggregate_cement_ratio : mass ratios w/c and a/c.
    sizes : characteristic sizes d_1 = d_0 < … < d_N = d_a, mm.
    fractions : mass fractions ψ_i (aggregate mass of size i / total aggregate mass), or ``None`` to use
        the Fuller formula of Section 2.
    fuller_exponent : n of F(d) = (d/d_a)^n.
    aggregate_density : ρ_a in t/mm³, or ``None`` to derive it from the volume balance
        c/ρ_c + w/ρ_w + a/ρ_a + air = 1 (Section 2, "[15]").
    cement_density, water_density : ρ_c, ρ_w in t/mm³.
    air_content : volume fraction of entrapped/entrained air.
    """

    cement_content: float = 460 * KG_M3
    water_cement_ratio: float = 0.46
    aggregate_cement_ratio: float = 3.65
    sizes: tuple = (4.75, 6.35, 10.0)
    fractions: tuple | None = (0.05, 0.10, 0.16)
    fuller_exponent: float = 0.5
    aggregate_density: float | None = None
    cement_density: float = 3150 * KG_M3
    water_density: float = 1000 * KG_M3
    air_content: float = 0.02

    def __post_init__(self):
        _positive("cement_content", self.cement_content)
        _positive("water_cement_ratio", self.water_cement_ratio)
        _positive("aggregate_cement_ratio", self.aggregate_cement_ratio)
        _positive("fuller_exponent", self.fuller_exponent)
        _positive("cement_density", self.cement_density)
        _positive("water_density", self.water_density)
        if self.aggregate_density is not None:
            _positive("aggregate_density", self.aggregate_density)
        if not (0.0 <= self.air_content < 0.5):
            raise ValueError(f"air_content = {self.air_content!r} is invalid: it must be in [0, 0.5)")
        sizes = tuple(float(s) for s in self.sizes)
        object.__setattr__(self, "sizes", sizes)
        if len(sizes) < 1:
            raise ValueError("sizes = () is invalid: give at least one characteristic size")
        for s in sizes:
            _positive("sizes[i]", s)
        if any(b <= a for a, b in zip(sizes, sizes[1:])):
            raise ValueError(f"sizes = {sizes} is invalid: they must increase strictly from d_0 to d_a "
                             "(d_0 must be < d_a)")
        if self.fractions is None and len(sizes) == 1:
            # the Fuller formula gives ψ = F(d_a) − F(d_0) = 0 for d_0 = d_a: no particles at all (issue 13)
            raise ValueError(f"sizes = {sizes} is a single aggregate size with Fuller-curve fractions: d_0 = d_a "
                             "represents F(d_a) − F(d_0) = 0 of the aggregate mass, i.e. no particles; give the mass "
                             "fraction of that size (fractions = (ψ,), e.g. --fractions 0.3) or at least two sizes "
                             "d_0 < d_a")
        if self.fractions is not None:
            fr = tuple(float(f) for f in self.fractions)
            object.__setattr__(self, "fractions", fr)
            if len(fr) != len(sizes):
                raise ValueError(f"fractions has {len(fr)} entries but sizes has {len(sizes)}: give one "
                                 "mass fraction per size")
            for f in fr:
                if not (math.isfinite(f) and f > 0):
                    raise ValueError(f"fractions = {fr} is invalid: every fraction must be > 0")
            target = self.coarse_fraction
            if len(sizes) > 1 and abs(sum(fr) - target) > 0.01:
                raise ValueError(
                    f"fractions = {fr} sum to {sum(fr):.4f}, but the coarse fraction of the Fuller curve "
                    f"F(d_a) - F(d_0) = {target:.4f} (n = {self.fuller_exponent}); they must agree within 0.01")
        if self.aggregate_density is None and not (1500 * KG_M3 <= self.rho_a <= 3500 * KG_M3):
            raise ValueError(
                f"the derived aggregate density ρ_a = {self.rho_a / KG_M3:.0f} kg/m³ (from c/ρ_c + w/ρ_w + a/ρ_a + "
                "air = 1) is implausible (valid: 1500–3500 kg/m³): check aggregate_cement_ratio, "
                "water_cement_ratio and air_content, or give aggregate_density")
        if self.volume_fraction_target_total >= 0.55:
            raise ValueError(
                f"the aggregate volume fraction {self.volume_fraction_target_total:.3f} implied by the mix is "
                "beyond what random sequential placement can reach (about 0.55 for this kind of grading); "
                "reduce aggregate_cement_ratio or the fractions")

    # ---- derived quantities -------------------------------------------------------------------------
    @property
    def d0(self) -> float:
        return self.sizes[0]

    @property
    def da(self) -> float:
        return self.sizes[-1]

    @property
    def water_content(self) -> float:
        return self.water_cement_ratio * self.cement_content

    @property
    def aggregate_content(self) -> float:
        """a: total aggregate mass per unit volume of concrete (t/mm³)."""
        return self.aggregate_cement_ratio * self.cement_content

    @property
    def rho_a(self) -> float:
        """ρ_a (t/mm³): given, or from c/ρ_c + w/ρ_w + a/ρ_a + air = 1."""
        if self.aggregate_density is not None:
            return self.aggregate_density
        rest = 1.0 - self.cement_content / self.cement_density - self.water_content / self.water_density \
            - self.air_content
        if rest <= 0:
            raise ValueError("the mix leaves no volume for aggregates (c/ρ_c + w/ρ_w + air ≥ 1): "
                             "check cement_content, water_cement_ratio and air_content")
        return self.aggregate_content / rest

    def fuller(self, d) -> np.ndarray:
        """F(d) = (d/d_a)^n."""
        return (np.asarray(d, dtype=float) / self.da) ** self.fuller_exponent

    @property
    def coarse_fraction(self) -> float:
        """F(d_a) − F(d_0): the mass fraction of all aggregate that the lattice represents."""
        return float(1.0 - self.fuller(self.d0))

    def fuller_fractions(self) -> np.ndarray:
        """ψ_i from the paper's Section 2 formula."""
        F = self.fuller(np.array(self.sizes))
        N = len(F)
        if N == 1:
            return np.array([self.coarse_fraction])
        psi = np.empty(N)
        psi[0] = (F[1] - F[0]) / 2
        psi[-1] = (F[-1] - F[-2]) / 2
        for i in range(1, N - 1):
            psi[i] = (F[i + 1] - F[i - 1]) / 2
        return psi

    @property
    def fraction_source(self) -> str:
        return "fuller" if self.fractions is None else "given"

    def mass_fractions(self) -> np.ndarray:
        """ψ_i actually used (given or Fuller)."""
        return np.array(self.fractions) if self.fractions is not None else self.fuller_fractions()

    def volume_fractions_target(self) -> np.ndarray:
        """Target aggregate volume fraction per size: ψ_i a/ρ_a."""
        return self.mass_fractions() * self.aggregate_content / self.rho_a

    @property
    def volume_fraction_target_total(self) -> float:
        return float(self.volume_fractions_target().sum())

    def counts(self, volume: float) -> np.ndarray:
        """N_i = ψ_i a V/(ρ_a v_i), rounded to the nearest integer, for a specimen volume V (mm³)."""
        _positive("volume", volume)
        v = math.pi * np.array(self.sizes) ** 3 / 6
        return np.rint(self.volume_fractions_target() * volume / v).astype(np.int64)

    def replace(self, **kw) -> "MixDesign":
        return replace(self, **kw)

    @classmethod
    def paper_section6(cls) -> "MixDesign":
        return cls()

    def report(self, volume: float, placed_counts=None) -> dict:
        """Target vs realised grading for a specimen of volume V (mm³)."""
        sizes = np.array(self.sizes)
        v = math.pi * sizes ** 3 / 6
        target_vf = self.volume_fractions_target()
        n = self.counts(volume) if placed_counts is None else np.asarray(placed_counts)
        realised_vf = n * v / volume
        # realised passing curve of the placed coarse aggregate, normalised like F(d)
        return {
            "fraction_source": self.fraction_source,
            "sizes_mm": sizes.tolist(),
            "mass_fractions": self.mass_fractions().tolist(),
            "fuller_fractions": self.fuller_fractions().tolist(),
            "aggregate_density_t_mm3": self.rho_a,
            "aggregate_content_t_mm3": self.aggregate_content,
            "counts": [int(x) for x in n],
            "volume_fraction_target": target_vf.tolist(),
            "volume_fraction_realised": realised_vf.tolist(),
        }


def mix_for_d0(d0=None) -> "MixDesign":
    """The paper's Section 6 mix with the smallest lattice aggregate size d_0 [mm] (``None``: the paper's 4.75 mm).

    The lattice represents the aggregate coarser than d_0: the coarse mass fraction F(d_a) − F(d_0) of the Fuller
    curve (n = 0.5, d_a = 10 mm). d_0 one of the Section 6 sizes (4.75, 6.35): the classes ≥ d_0 are kept and their
    given mass fractions (5/10/16 %) are scaled to sum to F(d_a) − F(d_0) (their ratio kept); for d_0 = 6.35:
    6.35/10 mm with 7.8/12.5 % (sum 20.3 % instead of 31 %). Any other d_0 < d_a: sizes (d_0, the Section 6 sizes
    above it) with the Fuller formula of Section 2. The meso-level parameters (calibrated with d_0 = 4.75) are not
    changed: a coarser d_0 is a cheaper but different lattice (the speed–accuracy knob of docs/speed_accuracy.md)."""
    base = MixDesign()
    if d0 is None:
        return base
    sizes6, fr6 = tuple(base.sizes), tuple(base.fractions)
    d0 = float(d0)
    da = sizes6[-1]
    if not (0 < d0 < da):
        raise ValueError(f"d0 = {d0!r} mm is invalid: it must be > 0 and below the maximum aggregate size "
                         f"d_a = {da:g} mm")
    if any(abs(d0 - x) < 1e-9 for x in sizes6):
        keep = [i for i, x in enumerate(sizes6) if x >= d0 - 1e-9]
        if len(keep) == len(sizes6):
            return base
        sizes = tuple(sizes6[i] for i in keep)
        fr = np.array([fr6[i] for i in keep])
        coarse = 1.0 - math.sqrt(sizes[0] / da)
        return MixDesign(sizes=sizes, fractions=tuple(fr * coarse / fr.sum()))
    sizes = (d0,) + tuple(x for x in sizes6 if x > d0)
    return MixDesign(sizes=sizes, fractions=None)
