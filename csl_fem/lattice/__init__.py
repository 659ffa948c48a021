"""Lattice mechanics: kinematics (eqs. 1–9), the CSL constitutive law (Section 4), the model and its forces.

Units: N, mm, s, tonne.

Numba's on-disk cache (``cache=True``) revalidates a compiled function only against the file that defines it.
The force kernels of ``kinematics.py`` inline ``constitutive.stress_update``, so an edit of constitutive.py
(or of the column layout in material.py) would leave ``kinematics``' cached machine code stale and running the
old law. The guard below hashes the three sources and drops the cached kernels of this package when the hash
changes (done once, before any submodule is imported).
"""
from __future__ import annotations


def _numba_cache_guard() -> None:
    import glob
    import hashlib
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha1()
    for name in ("material.py", "constitutive.py", "kinematics.py"):
        try:
            with open(os.path.join(here, name), "rb") as f:
                h.update(f.read())
        except OSError:
            return
    digest = h.hexdigest()
    cache = os.path.join(here, "__pycache__")
    stamp = os.path.join(cache, "jit_sources.sha1")
    try:
        with open(stamp) as f:
            if f.read().strip() == digest:
                return
    except OSError:
        pass
    for pat in ("kinematics.*.nbi", "kinematics.*.nbc", "constitutive.*.nbi", "constitutive.*.nbc",
                "model.*.nbi", "model.*.nbc"):
        for p in glob.glob(os.path.join(cache, pat)):
            try:
                os.remove(p)
            except OSError:
                pass
    try:
        os.makedirs(cache, exist_ok=True)
        tmp = f"{stamp}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(digest)
        os.replace(tmp, stamp)
    except OSError:
        pass


_numba_cache_guard()
