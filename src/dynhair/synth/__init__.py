"""Synthetic captures with exact ground truth (``dynhair synth``).

Modules: :mod:`.head` (mannequin, scalp, chessboard), :mod:`.hairstyle` and :mod:`.grooms`
(rest shapes), :mod:`.motion` and :mod:`.wind` (what moves the hair), :mod:`.dynamics`
(strand simulation), :mod:`.rig` (cameras), :mod:`.render` (numba renderer),
:mod:`.capture` (assembles a capture folder), :mod:`.presets` (named configurations).
"""

from .presets import PRESETS, SynthConfig, get_preset


def make_capture(out, preset: str = "demo", seed: int = 0, **kwargs):
    """Generate a synthetic capture; see :func:`dynhair.synth.capture.make_capture`."""
    from .capture import make_capture as _make

    return _make(out, preset=preset, seed=seed, **kwargs)


__all__ = ["PRESETS", "SynthConfig", "get_preset", "make_capture"]
