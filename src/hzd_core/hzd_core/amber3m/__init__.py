"""AMBER-3M, the paper's planar biped, a robot of the planar point-foot family (:mod:`hzd_core.planar`): its model
is its parameter file (``models/amber3m.yaml``); what its registry descriptor names beyond that is in :mod:`.robot`."""
