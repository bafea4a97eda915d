"""MakeHuman bodies for learning SCAPE: assets, bodies, the 15-part skeleton, skinning, sets.

- :mod:`.assets`: read the pinned ``anny`` wheel (base mesh, targets, rig, weights).
- :mod:`.bodies`: bodies from macro parameters and local modifiers; the template.
- :mod:`.skeleton`: parts, joints, the 35-angle pose vector, forward kinematics (no assets
  needed at run time for the kinematics).
- :mod:`.lbs`: linear blend skinning driven by the pose vector.
- :mod:`.trainset`: pose, shape and held-out sets for learning.
"""
