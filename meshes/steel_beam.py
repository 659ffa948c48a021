"""Steel loading beam of the four-point-shear test (gmsh builder + script).  Units: mm.

From Python::

    from csl_fem.compat import gmsh_session
    from meshes.steel_beam import build          # == csl_fem.fe.gmsh_builders.build_steel_beam
    with gmsh_session():
        info = build(lc=20.0)                    # physical groups: interface_1, interface_2, actuator, steel

As a script (writes a .msh, MSH 4.1)::

    .venv/bin/python meshes/steel_beam.py -o meshes/steel_beam.msh --lc 20 --lc-patch 5
"""
import argparse
import json

from csl_fem.fe.gmsh_builders import build_steel_beam as build, write_msh

__all__ = ["build", "main"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="steel_beam.msh")
    p.add_argument("--length", type=float, default=480.0, help="beam length S_b [mm]")
    p.add_argument("--height", type=float, default=60.0, help="beam height h [mm]")
    p.add_argument("--thickness", type=float, default=100.0, help="beam thickness t [mm]")
    p.add_argument("--x-bearings", type=float, nargs=2, default=(40.0, 440.0), help="bearing x [mm]")
    p.add_argument("--bearing-width", type=float, default=10.0, help="[mm]")
    p.add_argument("--x-actuator", type=float, default=None, help="[mm] (default: F1/F2 = 20 lever point)")
    p.add_argument("--actuator-width", type=float, default=10.0, help="[mm]")
    p.add_argument("--actuator", choices=("patch", "line"), default="patch")
    p.add_argument("--lc", type=float, default=None, help="element size [mm] (default height/3)")
    p.add_argument("--lc-patch", type=float, default=None, help="element size on the patches [mm]")
    a = p.parse_args(argv)
    info = write_msh(build, a.output, length=a.length, height=a.height, thickness=a.thickness,
                     x_bearings=tuple(a.x_bearings), bearing_width=a.bearing_width, x_actuator=a.x_actuator,
                     actuator_width=a.actuator_width, actuator=a.actuator, lc=a.lc, lc_patch=a.lc_patch)
    print(json.dumps({"output": a.output, **info}))


if __name__ == "__main__":
    main()
