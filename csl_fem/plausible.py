"""Is this a concrete? Ranges of the material properties, with the likely unit slip named (docs/calibration.md
"Plausible ranges"). Units: N, mm, s (stress and moduli MPa, fracture energy N/mm).

Two bounds per property:

* the **ordinary range** — where the model and its calibration are known to hold (normal-weight concretes of
  fib Model Code 2010, §5.1, C12–C120, and the calibration range of docs/calibration.md): outside it a
  :class:`PlausibilityWarning` names the value and the likely unit slip;
* the **possible range** — past it no concrete (nor steel, for an FE modulus) exists: an :class:`InputError`, with
  the same hint (``E = 37 MPa: the unit is MPa; did you mean 37000?``).

``f_t ≥ f_c`` is refused; ``f_c/f_t < 5`` warns.
"""
from __future__ import annotations

import warnings

from .validate import InputError

__all__ = ["PlausibilityWarning", "RANGES", "check", "check_targets", "check_meso", "check_fe_modulus"]


class PlausibilityWarning(UserWarning):
    """A value outside the ordinary range of concrete (a likely unit slip)."""


#: property → (unit, ordinary lo, ordinary hi, possible lo, possible hi, hint when too small, hint when too large)
#: hints: a factor that turns the value into the unit meant, and the unit the user probably thought in
RANGES = {
    # macroscopic targets of csl-fem calibrate
    "E": ("MPa", 15_000.0, 60_000.0, 1_000.0, 200_000.0, (1000.0, "GPa"), None),
    "f_t": ("MPa", 1.0, 8.0, 0.05, 30.0, None, (1e-3, "kPa")),
    "f_c": ("MPa", 10.0, 150.0, 1.0, 300.0, None, (1e-3, "kPa")),
    "G_F": ("N/mm", 0.02, 0.3, 0.002, 3.0, None, (1e-3, "N/m")),
    # meso parameters of a scene's [material] (CSLMaterial)
    "E_m": ("MPa", 10_000.0, 120_000.0, 1_000.0, 400_000.0, (1000.0, "GPa"), None),
    "E_a": ("MPa", 10_000.0, 400_000.0, 1_000.0, 1_000_000.0, (1000.0, "GPa"), None),
    "sigma_t": ("MPa", 0.5, 15.0, 0.05, 50.0, None, (1e-3, "kPa")),
    "G_t": ("N/mm", 0.002, 0.3, 1e-4, 3.0, None, (1e-3, "N/m")),
    # an elastic FE region (steel, far-field concrete)
    "E_fe": ("MPa", 5_000.0, 250_000.0, 1_000.0, 1_000_000.0, (1000.0, "GPa"), None),
}


def _hint(value, hint, unit, lo, hi):
    """The unit-slip hint, only where the converted value is an ordinary one."""
    if hint is None or not lo <= value * hint[0] <= hi:
        return ""
    factor, meant = hint
    return f"; did you mean {value * factor:.6g} ({value:g} {meant} in {unit})?"


def check(prop: str, value: float, name: str | None = None) -> float:
    """Check ``value`` of ``prop`` (a key of :data:`RANGES`) against both ranges (module docstring); ``name`` is the
    parameter as the user wrote it (e.g. ``--E`` or ``[material] E_m``). Returns the value."""
    unit, lo, hi, plo, phi, small, large = RANGES[prop]
    name = name or prop
    v = float(value)
    if v < plo or v > phi:
        hint = _hint(v, small if v < plo else large, unit, lo, hi)
        raise InputError(f"{name} = {v:g} {unit} is not a concrete's (possible: {plo:g}–{phi:g} {unit}): the unit is "
                         f"{unit}{hint}")
    if v < lo or v > hi:
        hint = _hint(v, small if v < lo else large, unit, lo, hi)
        warnings.warn(PlausibilityWarning(
            f"{name} = {v:g} {unit} is outside the ordinary range of concrete ({lo:g}–{hi:g} {unit}, "
            f"docs/calibration.md) where the model is known to hold: the unit is {unit}{hint}"), stacklevel=2)
    return v


def check_targets(targets: dict, names: dict | None = None) -> None:
    """The macroscopic targets of a calibration ({"E", "f_t", "G_F", "f_c"} → value; MPa, N/mm): each against its
    ranges, and f_t < f_c."""
    names = names or {}
    for k in ("E", "f_t", "G_F", "f_c"):
        if targets.get(k) is not None:
            check(k, targets[k], names.get(k, f"--{k.replace('_', '-')}"))
    ft, fc = targets.get("f_t"), targets.get("f_c")
    if ft is not None and fc is not None:
        if ft >= fc:
            raise InputError(f"--f-t = {ft:g} MPa ≥ --f-c = {fc:g} MPa: a concrete's tensile strength is a tenth or so "
                             "of its compressive strength; check the two values (and that f_c is not f_t)")
        if fc / ft < 5.0:
            warnings.warn(PlausibilityWarning(
                f"--f-c / --f-t = {fc / ft:.3g}: ordinary concretes have 8–20 (fib Model Code 2010); check the values"),
                stacklevel=2)


def check_meso(material, where: str = "[material]") -> None:
    """The meso parameters of a CSLMaterial that a unit slip would move by 10³: E_m, E_a, σ_t, G_t."""
    for k in ("E_m", "E_a", "sigma_t", "G_t"):
        check(k, getattr(material, k), f"{where} {k}")


def check_fe_modulus(value: float, where: str) -> float:
    """Young's modulus of an elastic FE region [MPa] (concrete far field or steel)."""
    return check("E_fe", value, where)
