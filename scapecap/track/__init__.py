"""The cylinder-body tracker (paper section 4.1): ``scapecap track-cylinders``.

Modules
-------
- :mod:`scapecap.track.cylinders`: truncated elliptic cones, their mesh, fitting them to a mesh.
- :mod:`scapecap.track.model`: :class:`CylinderBody` on the SCAPE skeleton; state = (35 angles, T).
- :mod:`scapecap.track.visual_hull`: voxel carving; centroid, height, heading candidates.
- :mod:`scapecap.track.cost`: silhouette (the fit's eq. 5 code) + edges + interpenetration.
- :mod:`scapecap.track.tracker`: :class:`Tracker` (annealed particle filter, automatic
  initialization, lost-track re-initialization), :func:`track_frames`.
- :mod:`scapecap.track.run`: :func:`track_take` (reads a take, writes ``track/``).
- :mod:`scapecap.track.output`: ``cylinders.json`` layout, overlays, contact sheet.
- :mod:`scapecap.track.synthetic`: camera ring and walking cylinder body for tests and benchmarks.
- :mod:`scapecap.track.quality`: joint errors against a synthetic take's ``truth/subject.json``.
- :mod:`scapecap.track.bench`: ``make bench`` rows (seconds per frame, 4 views).
- The annealing itself is generic and lives in :mod:`scapecap.fit.anneal` (shared with the fit).
"""
