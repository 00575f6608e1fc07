"""The Atalante exoskeleton, a robot of the flat-foot 3D family (:mod:`hzd_core.flat_foot`), with its wearers.

Its model builder from ``atalante.yaml`` and a wearer (:mod:`.model`), what its registry descriptor names
(:mod:`.robot`), its planner and packaged gait library (:mod:`.planning`, :mod:`.library`), the Schatten
surrogate of its saltation matrix (:mod:`.surrogate`), placeholder standing gaits (:mod:`.gaits`) and the
paper's exoskeleton study (:mod:`.study`).
"""
