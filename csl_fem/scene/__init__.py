"""csl_fem.scene — an experiment as a declarative scene: body (CSG), lattice zone, fixtures, loads, probes.

Units: N, mm, s, tonne (MPa). From Python::

    from csl_fem.scene import load_scene, run
    res = run(load_scene("examples/three_point_bending.toml"), seed=1, out="out/tpb")
    res.peak("load.F"), res.series("CMOD")

or from the shell: ``csl-fem run examples/three_point_bending.toml --out out/tpb --json out/tpb.json``.
The TOML schema is docs/scenes.md.
"""
from .body import BodyShape, FaceSelector
from .build import Built, build, material_of, mix_of
from .csg import Box, Cylinder, Difference, Intersection, Prism, Solid, Union
from .run import Channel, ElasticAnalysis, SceneResult, StaticSolution, elastic_analysis, run, static_solution
from .spec import Control, Fixture, Gauge, Scene, Stop, Zone, load_scene, scene_from_dict

__all__ = ["BodyShape", "FaceSelector", "Built", "build", "material_of", "mix_of", "Box", "Cylinder", "Difference",
           "Intersection", "Prism", "Solid", "Union", "Channel", "ElasticAnalysis", "SceneResult", "StaticSolution",
           "elastic_analysis", "run", "static_solution", "Control", "Fixture", "Gauge", "Scene", "Stop", "Zone",
           "load_scene", "scene_from_dict"]
