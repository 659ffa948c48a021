"""Stability at the extremes of the speed/accuracy knobs (docs/speed_accuracy.md), on the four-point-shear smoke
scene (D = 50 mm, 30 mm thick, c/D = 0.2). Units: N, mm, s, tonne.

The fastest setting of each knob either stays stable (energy balance closed, a peak and softening) or stops with the
solver's instability message:

* time step above the limit (Δt = 1.3 × 2/ω_max) → :class:`InstabilityError` naming Δt and the critical step; the
  CLI returns 3 and writes the message into its JSON;
* fastest loading rate (peak at 2.5 loading periods): stable, fewer steps than the default, energy balance closed;
* mass scale 16 (at a quarter of that speed): Δt × 4 (= √16) and the same run on a time axis × 4 (to 1e-7) —
  mass scaling is a loading-rate change in disguise; stable, energy balance closed;
* no damping: stable, zero damping work, energy balance closed;
* coarsest d_0 (8 mm: sizes 8/10): fewer particles, stable;
* smallest lattice zone (partial, a = 25 mm): stable, the lever still holds;
* Nooru-Mohamed (smoke plate): Δt factor 1.0, mass × 16, d_0 = 8 mm, the narrowest lattice band, twice the rate and
  the heaviest damping of the table stable and close to the base; Δt factor 1.2 refused.
"""
import json
import math

import numpy as np
import pytest

from csl_fem.experiments import four_point_shear as fps

SMOKE = dict(D=fps.SMOKE["D"], c_over_D=0.2, seed=1, thickness=fps.SMOKE["thickness"], verbose=False)
FAST = 2.5          # fastest --periods-to-peak of the table


def _run(**kw):
    args = dict(SMOKE, lattice="full")
    args.update(kw)
    return fps.run_one(**args)


def _stable_checks(s, cur):
    """Physics of a stable run: energy balance closed, finite forces, a peak followed by softening, dissipation
    never decreasing and ≥ 0, the steel lever intact."""
    assert s["energy_balance_error"] < 1e-6
    F = np.asarray(cur["F_N"])
    assert np.all(np.isfinite(F))
    k = int(np.argmax(F))
    assert 0 < k < len(F) - 3
    assert s["F_end_over_peak"] < 0.6                              # softening after the peak
    assert 1.0 < s["nominal_strength_MPa"] < 8.0
    Wd = np.asarray(cur["W_diss_N"]) + np.asarray(cur["W_diss_T"])
    assert Wd[-1] > 0 and np.all(np.diff(Wd) >= -1e-9)
    assert s["F2_over_F1_prepeak"] == pytest.approx(s["lever_ratio"], rel=0.1)     # the steel lever: F_2/F_1 = c/S
    assert s["steel_self_equilibrium"] < 1e-8


@pytest.fixture(scope="module")
def fast():
    """The smoke beam at the fastest loading rate of the table (the reference of the mass-scale and damping
    extremes)."""
    return _run(n_periods_peak=FAST)


def test_mix_for_d0():
    """d_0 knob: the Section 6 mix by default; dropping the 4.75 class keeps 6.35/10 mm with the given fractions
    scaled to the Fuller coarse fraction F(d_a) − F(d_0); another d_0 uses the Fuller formula; d_0 ≥ d_a refused."""
    m = fps.mix_for_d0(None)
    assert m.sizes == (4.75, 6.35, 10.0) and m.fractions == (0.05, 0.10, 0.16)
    assert fps.mix_for_d0(4.75) == m
    m2 = fps.mix_for_d0(6.35)
    assert m2.sizes == (6.35, 10.0)
    assert sum(m2.fractions) == pytest.approx(1 - math.sqrt(0.635), rel=1e-12)
    assert m2.fractions[1] / m2.fractions[0] == pytest.approx(1.6, rel=1e-12)
    m3 = fps.mix_for_d0(8.0)
    assert m3.sizes == (8.0, 10.0) and m3.fractions is None
    assert m3.mass_fractions().sum() == pytest.approx(1 - math.sqrt(0.8), rel=1e-12)
    # fewer, coarser particles per unit volume as d_0 grows
    n = [mm.counts(1e6).sum() for mm in (m, m2, m3)]
    assert n[0] > n[1] > n[2] > 0
    with pytest.raises(ValueError, match="d_a"):
        fps.mix_for_d0(10.0)


def test_dt_above_limit_stops_with_instability_message(tmp_path):
    """Δt = 1.3 × the exact elastic limit 2/ω_max: the highest mode grows by |λ| ≈ 3 per step; the solver's
    runtime detector stops the run with its message (Δt, critical Δt, the advice), long before the peak; the
    CLI reports it (rc 3, JSON with the message) instead of a result."""
    from csl_fem.solver.explicit import InstabilityError
    with pytest.raises(InstabilityError, match=r"became unstable at step \d+.*critical Δt.*reduce dt or dt_factor"):
        _run(dt_factor=1.3, n_periods_peak=FAST)
    js = tmp_path / "dt.json"
    assert fps.main(["--smoke", "--dt-factor", "1.3", "--periods-to-peak", str(FAST), "--json", str(js)]) == 3
    s = json.loads(js.read_text())
    assert s["unstable"] is True and "became unstable" in s["instability"]
    assert s["knobs"]["dt_factor"] == 1.3
    step = int(s["instability"].split("at step ")[1].split()[0])
    assert step < 2000                                   # caught early (a stable run needs ≈ 5 000 steps here)


def test_fastest_rate_stable(fast):
    """Peak at 2.5 loading periods: stable, the energy balance closes, the peak is reached near the requested
    time and the kinetic energy at the peak is still small."""
    s, cur = fast
    _stable_checks(s, cur)
    assert s["knobs"]["periods_to_peak"] == FAST
    assert s["dt_s"] <= 0.9 * s["dt_exact_limit_s"] * (1 + 1e-12)
    assert 1.0 < s["t_peak_over_T_loading"] < 3 * FAST
    assert s["E_kin_over_W_ext_at_peak"] < 0.1                    # still mostly quasi-static up to the peak


def test_mass_scale_16_is_a_time_rescaling(fast):
    """Density × 16 at a quarter of the actuator speed is the fastest-rate run on a time axis stretched by √16 = 4:
    the material law is rate-independent, the damping is a ratio of ω_load and the soft ramp lasts 2 T_load, so
    M → 16 M, v → v/4 maps t → 4 t, Δt → 4 Δt (ω_max ÷ 4) step by step (equal to ≈ 1e-7, the tolerance of the
    iterative ω_max eigen-solve). Mass scaling at a fixed speed is therefore exactly a faster loading rate (mass × 16
    at the default speed = peak at 1.25 periods), not a separate knob; stable, energy balance closed."""
    s0, cur0 = fast
    s, cur = _run(n_periods_peak=FAST, rate=s0["rate_mm_per_s"] / 4, mass_scale=16.0)
    assert s["knobs"]["mass_scale"] == 16.0 and s["mass_scale"] == 16.0
    assert s["dt_s"] / s0["dt_s"] == pytest.approx(4.0, rel=1e-7)
    assert s["T_loading_s"] / s0["T_loading_s"] == pytest.approx(4.0, rel=1e-9)
    assert s["n_steps"] == s0["n_steps"]
    assert s["peak_F_kN"] == pytest.approx(s0["peak_F_kN"], rel=1e-6)
    assert s["delta_at_peak_mm"] == pytest.approx(s0["delta_at_peak_mm"], rel=1e-6)
    assert s["W_diss_end_Nmm"] == pytest.approx(s0["W_diss_end_Nmm"], rel=1e-5)
    np.testing.assert_allclose(cur["F_N"], cur0["F_N"], rtol=0, atol=1e-5 * float(np.max(cur0["F_N"])))
    _stable_checks(s, cur)


def test_no_damping_stable(fast):
    """Damping ratio 0: stable (the central-difference scheme needs no damping below the limit), no damping work,
    energy balance closed; the peak stays within 15 % of the damped run."""
    s0, _ = fast
    s, cur = _run(n_periods_peak=FAST, damping_ratio=0.0)
    assert s["damping_per_s"] == 0.0 and s["knobs"]["damping_ratio"] == 0.0
    assert np.max(np.abs(cur["W_damp"])) == 0.0
    _stable_checks(s, cur)
    assert s["peak_F_kN"] == pytest.approx(s0["peak_F_kN"], rel=0.15)


def test_coarsest_d0_stable(fast):
    """d_0 = 8 mm (sizes 8/10 mm): fewer nodes and struts than the Section 6 mix, stable, a peak and softening."""
    s0, _ = fast
    s, cur = _run(n_periods_peak=FAST, d0=8.0)
    assert s["knobs"]["d0_mm"] == 8.0 and s["knobs"]["mix_sizes_mm"] == [8.0, 10.0]
    assert s["n_struts"] < 0.8 * s0["n_struts"]
    _stable_checks(s, cur)


def test_smallest_zone_stable():
    """Partial lattice in x_m ± 25 mm (the elastic FE ends carry support B and bearing 2): stable, the lever and
    the energy balance hold."""
    s, cur = _run(lattice="partial", zone=25.0, n_periods_peak=FAST)
    assert s["knobs"]["lattice"] == "partial" and s["knobs"]["zone_mm"] == pytest.approx(25.0)
    assert s["geometry"]["x_lattice"][1] - s["geometry"]["x_lattice"][0] == pytest.approx(50.0)
    _stable_checks(s, cur)


# ---------------------------------------------------------------------------------------------------------------
# Nooru-Mohamed (smoke plate, path 0): the extremes of its knobs
# ---------------------------------------------------------------------------------------------------------------
def _nm(tmp_path, *args):
    from csl_fem.experiments import nooru_mohamed as nm
    js = tmp_path / f"nm{abs(hash(args))}.json"
    assert nm.main(["--smoke", "--path", "0", "--json", str(js), *args]) == 0
    return json.loads(js.read_text())


def test_nm_knob_extremes_stay_stable_and_close(tmp_path):
    base = _nm(tmp_path, "--dt-estimate", "power")
    fast = _nm(tmp_path, "--dt-estimate", "power", "--dt-factor", "1.0")      # the largest Δt the solver allows
    # ×16 mass at ¼ of the speed over a 4× longer time (at 1 ms it stopped 0.9 % after its maximum: no peak, issue 13)
    heavy = _nm(tmp_path, "--mass-scale", "16", "--rate", "10", "--t-end", "4e-3")
    coarse = _nm(tmp_path, "--d0", "8")
    from csl_fem.experiments.nooru_mohamed import band_range
    lo, _ = band_range(100.0)
    narrow = _nm(tmp_path, "--dt-estimate", "power", "--lattice", "partial", "--band", str(lo))   # smallest band
    rapid = _nm(tmp_path, "--dt-estimate", "power", "--rate", "80")           # twice the smoke rate (table: 2×)
    damped = _nm(tmp_path, "--dt-estimate", "power", "--damping", "8000")     # the table's heaviest damping
    pk = lambda s: s["peak_loads_kN"]["0"]["peak_T_kN"]["mean"]   # noqa: E731
    for s in (base, fast, heavy, coarse, narrow, rapid, damped):
        assert s["runs"][0]["peak_reached"] and abs(s["energy_balance_error"]) < 1e-3
    assert fast["knobs"]["dt_factor"] == 1.0 and fast["n_steps"] < base["n_steps"]
    assert pk(fast) == pytest.approx(pk(base), rel=0.02)
    # mass ×16 at a quarter of the speed is the default (40 mm/s) run on a 4× longer time axis, up to the script's
    # soft start, whose duration is fixed in time (seen: −2.5 %)
    assert heavy["knobs"]["mass_scale"] == 16.0 and pk(heavy) == pytest.approx(pk(_nm(tmp_path)), rel=0.05)
    assert coarse["n_struts"] < base["n_struts"] and coarse["knobs"]["d0_mm"] == 8.0
    # the narrowest lattice band (coupled ω_max for Δt, FE blocks following the frames): stable and within 5 %
    assert narrow["knobs"]["band_mm"] == lo and narrow["n_struts"] < 0.7 * base["n_struts"]
    assert pk(narrow) == pytest.approx(pk(base), rel=0.05)
    assert rapid["knobs"]["rate_mm_s"] == 80.0 and pk(rapid) == pytest.approx(pk(base), rel=0.05)
    assert damped["knobs"]["damping_per_s"] == 8000.0 and pk(damped) == pytest.approx(pk(base), rel=0.05)


@pytest.mark.parametrize("extra", [[], ["--lattice", "partial"]])
def test_nm_dt_factor_above_one_is_refused(tmp_path, extra):
    """Refused in both lattice modes (the partial mode forms its Δt from the coupled ω_max itself)."""
    from csl_fem.experiments import nooru_mohamed as nm
    with pytest.raises(ValueError, match="dt_factor"):
        nm.main(["--smoke", "--path", "0", "--dt-estimate", "power", "--dt-factor", "1.2"] + extra)
    with pytest.raises(ValueError, match="dt_factor"):
        nm.main(["--smoke", "--path", "0", "--dt-factor", "1.2"] + extra)
