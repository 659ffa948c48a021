"""Is a scene's run plan sane, and was its loading quasi-static? Units: N, mm, s.

Before the time loop (:func:`check_plan`): the plan line every run prints (steps, struts, ETA), a driver target far
beyond what the body carries refused, a plan beyond the ceiling (10⁸ steps, an ETA above 24 h; ``[control]
max_steps`` / ``--max-steps`` lift it) refused naming what made it large. After the run (:func:`quasi_static`): the
time to the driver's peak in fundamental periods T₁ and the kinetic energy's share of the external work there
(docs/reliability.md "Before computing").
"""
from __future__ import annotations

import numpy as np

from ..validate import InputError

__all__ = ["check_plan", "quasi_static", "PLAN_RATE", "MAX_STEPS", "MAX_ETA_S", "ABSURD_LOAD", "ABSURD_TRAVEL",
           "QS_MIN_PERIODS", "QS_MAX_KINETIC"]

#: strut-steps per second and thread the plan's ETA assumes (the damaged-state kernel rate of docs/performance.md
#: less the records and FE products: a rough figure, for the plan line and the 24 h ceiling only)
PLAN_RATE = 3.0e6
MAX_STEPS = 10 ** 8
MAX_ETA_S = 24 * 3600.0
#: a driver's target value beyond this multiple of the body's estimated peak load (load control) or peak
#: displacement (displacement control) is refused as absurd: a unit slip, not a loading
ABSURD_LOAD = 20.0
ABSURD_TRAVEL = 200.0


def check_plan(scene, probe, el, rate, drv, log) -> None:
    """Print the run's plan (steps, struts, ETA) on one line, and refuse a plan beyond the ceiling before computing:
    more than ``[control] max_steps`` steps (default 10⁸), or an ETA above 24 h when max_steps is not given."""
    import numba
    n_steps, ns = int(probe.n_steps), int(probe.m.n_struts)
    threads = max(1, numba.get_num_threads()) if ns >= 20_000 else 1
    eta = n_steps * max(ns, 1) / (PLAN_RATE * threads)
    if log is not None:
        log(f"[csl-fem] plan: {n_steps:,} steps × {ns:,} struts (Δt = {probe.dt:.3g} s to t_end = {probe.t_end:.3g} s), "
            f"ETA ≈ {_duration(eta)} on {threads} thread{'s' if threads > 1 else ''}")
    est = el.delta_peak_est if drv.control == "displacement" else el.force_peak_est
    unit = "mm" if drv.control == "displacement" else "N"
    most = ABSURD_TRAVEL if drv.control == "displacement" else ABSURD_LOAD
    if drv.value is not None and est > 0 and abs(drv.value) > most * est:
        raise InputError(f"scene '{scene.name}': fixture '{drv.name}' value = {drv.value:.4g} {unit} is "
                         f"{abs(drv.value) / est:.3g} × the estimated peak {'displacement' if unit == 'mm' else 'load'}"
                         f" of the body ({est:.3g} {unit}, from the elastic analysis); more than {most:g} × is not a "
                         f"loading this body can carry: check the unit ({unit}) and the value")
    limit = scene.control.max_steps
    over = n_steps > (limit or MAX_STEPS)
    if not over and not (limit is None and eta > MAX_ETA_S):
        return
    peak = f"{est:.3g} {unit}"
    target = (f" and its target value = {drv.value:.3g} {unit}, {drv.value / est:.3g} × that peak"
              if drv.value is not None and est > 0 else "")
    why = (f"{n_steps:.3g} steps (more than {limit or MAX_STEPS:.3g})" if over
           else f"an estimated {_duration(eta)} of wall time (more than 24 h)")
    raise InputError(f"scene '{scene.name}': the run would take {why}: t_end = {probe.t_end:.3g} s at Δt = "
                     f"{probe.dt:.3g} s (the critical step of the stiffest strut × dt_factor); t_end follows from the "
                     f"fundamental period T₁ = {el.period_1:.3g} s and the driver's rate {rate:.3g} {unit}/s towards an "
                     f"estimated peak of {peak}{target}. A very long T₁ or a far peak means a loose or disconnected body, a "
                     "unit slip in E or a load far above the strength; if the plan is right, lift the ceiling with "
                     "[control] max_steps or --max-steps N")


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 3 * 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.3g} days"


#: the quasi-static check: the driver's peak at least this many fundamental periods T₁ after its stage started,
#: and the kinetic energy at the peak at most this share of the external work (the shipped scenes: 5–8 T₁, ≤ 0.2 %)
QS_MIN_PERIODS = 2.0
QS_MAX_KINETIC = 0.02


def quasi_static(F, h, T1, t_start) -> dict:
    """Was the loading slow enough to be quasi-static? The driver's force F per record, the history ``h`` (time,
    E_kin, W_ext), the fundamental period T₁ [s] and the time [s] its stage started. Returns time_to_peak_T1,
    kinetic_share_at_peak, ok and (when not ok) why."""
    from ..io.results import peak_status
    k = peak_status(np.asarray(F), drop=0.10)["peak_index"]
    if k is None:
        return {"time_to_peak_T1": None, "kinetic_share_at_peak": None, "ok": True}
    t = (float(h["time"][k]) - t_start) / T1
    W = float(h["W_ext"][k])
    ek = float(h["E_kin"][k]) / W if W > 0 else 0.0
    out = {"time_to_peak_T1": t, "kinetic_share_at_peak": ek, "ok": t >= QS_MIN_PERIODS and ek <= QS_MAX_KINETIC}
    if not out["ok"]:
        out["why"] = (f"the loading may not be quasi-static: the peak came {t:.3g} T₁ after the driver started "
                      f"(T₁ = {T1:.3g} s; at least {QS_MIN_PERIODS:g} wanted) with the kinetic energy {100 * ek:.2g} % "
                      f"of the external work (at most {100 * QS_MAX_KINETIC:g} % wanted): inertia adds to the peak; "
                      "load slower (a lower fixture rate, or [control] periods_to_peak)")
    return out
