"""Elastic block continuing a lattice zone (far field): gmsh builder + script.  Units: mm.

From Python::

    from csl_fem.compat import gmsh_session
    from meshes.elastic_block import build       # == csl_fem.fe.gmsh_builders.build_elastic_block
    with gmsh_session():
        info = build(size=(100, 100, 100), interface="zmin", loaded="zmax", lc=20)

As a script (writes a .msh, MSH 4.1)::

    .venv/bin/python meshes/elastic_block.py -o meshes/block.msh --size 100 100 100 --lc 20
"""
import argparse
import json

from csl_fem.fe.gmsh_builders import FACES, build_elastic_block as build, write_msh

__all__ = ["build", "main"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="elastic_block.msh")
    p.add_argument("--size", type=float, nargs=3, default=(100.0, 100.0, 100.0), help="[mm]")
    p.add_argument("--origin", type=float, nargs=3, default=(0.0, 0.0, 0.0), help="[mm]")
    p.add_argument("--interface", choices=FACES, default="zmin")
    p.add_argument("--loaded", choices=FACES, default="zmax")
    p.add_argument("--support", choices=FACES, default=None)
    p.add_argument("--lc", type=float, default=None, help="element size [mm] (default min(size)/4)")
    p.add_argument("--lc-interface", type=float, default=None, help="element size on the interface [mm]")
    a = p.parse_args(argv)
    info = write_msh(build, a.output, size=tuple(a.size), origin=tuple(a.origin), interface=a.interface,
                     loaded=a.loaded, support=a.support, lc=a.lc, lc_interface=a.lc_interface)
    print(json.dumps({"output": a.output, **info}))


if __name__ == "__main__":
    main()
