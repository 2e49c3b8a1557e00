"""From a real rig to a capture folder (``dynhair new-capture``).

* :mod:`.template_head` — the project's template head (the synthetic mannequin's head and
  neck, meshed from its SDF) with its scalp, for users without a head scan;
* :mod:`.head_fit` — placing it in a capture's world from the chessboard on the face (and an
  optional silhouette refinement);
* :mod:`.hull_fit` — how well a head fits the images (``dynhair info``): skin outline → mesh
  distance, and the share of face/neck vertices outside the foreground;
* :mod:`.assemble` — the capture folder from per-view videos, a ``cameras.json`` of
  ``dynhair calibrate`` and a head.

It sits beside :mod:`dynhair.synth` (the template is synth's mannequin), above the algorithms.
"""
