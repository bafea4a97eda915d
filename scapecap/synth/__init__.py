"""Synthetic takes with ground truth (``scapecap synth``).

- :mod:`.rig`: ``studio_ring(n, rng)`` cameras; ``distortion_warp(camera)`` / ``distort_image`` apply
  the lens distortion to ideal renders.
- :mod:`.motion`: ``make_motion('walk' | 'poses' | 'stand', n_frames, rng, tpose=...)`` pose sequences.
- :mod:`.scene`: room textures, light, clothing colours; :mod:`.render`: ``StudioRenderer`` (moderngl EGL).
- :mod:`.subject`: ``make_subject(rng)`` a held-out MakeHuman body, ``height_and_span``.
- :mod:`.take`: ``synthesize_take(out_dir, n_cameras, n_frames, motion, seed, boards, ...)``.
- :mod:`.cli`: the click command ``command`` (``scapecap synth``).
"""
