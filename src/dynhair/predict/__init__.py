"""§4.2: warp a strand from frame t to frame t′ along the motion paths of every view.

The per-strand solve (:mod:`.solve`), the targets collected from the paths (:mod:`.targets`),
spatial coherence over 3D neighbours (:mod:`.coherence`) and the driver
:func:`.predict.predict_strands`.
"""
