"""Named configurations for synthetic captures (``dynhair synth --preset NAME``).

Every field can be overridden from the command line (``--views 21 --size 1280x720``) or in
Python (``make_capture(out, preset="demo", views=6)``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines a synthetic capture; the same config and seed give the same bytes.

    Attributes
    ----------
    views : number of cameras (≤ 21), spread over 270° of longitude like the paper's rig.
    width, height : image size in pixels (320×240 … 1280×720).
    frames : number of frames written.
    fps : capture frame rate (frames per second).
    strands : number of simulated (and rendered) hair strands.
    points : points per strand (uniform arc length); None = the hairstyle's recommended K.
    hairstyle : a key of :data:`dynhair.synth.hairstyle.HAIRSTYLES`.
    motion : ``"shake"``, ``"nod"``, ``"still"`` (head motion); wind is separate.
    motion_amplitude_deg, motion_frequency_hz : head motion size and rate.
    wind : wind strength in m/s (0 for none); spatially varying gusts.
    blur_samples : sub-frame samples averaged per frame (odd; the middle one is the GT pose).
    shutter : exposure as a fraction of the frame interval (0 = no motion blur).
    frame_step : simulate at ``fps × frame_step`` and keep every ``frame_step``-th frame,
        i.e. the camera drops frames: motion per frame grows → temporal aliasing.
    noise : sensor noise standard deviation (fraction of full scale).
    distortion : radial distortion k1 (0 for an ideal pinhole).
    masks : number of "painted" GT hair masks written for background-removal training.
    hair_friction : hair–hair interaction rate, 1/s (0 = independent strands), see
        :class:`dynhair.synth.dynamics.HairSimParams`.
    lead_in : seconds simulated before the first frame (head motion and wind ease in from
        rest at time 0, so without a lead-in the first frames barely move). None: half a
        period of the head motion, so frame 0 shows the head in its rest pose (the pose the
        head mesh is given in, as the paper's user-aligned head) while already moving; 0.3 s
        for a still head (the wind's ramp).
    """

    views: int = 12
    width: int = 640
    height: int = 480
    frames: int = 60
    fps: float = 120.0
    strands: int = 10000
    points: int | None = None
    hairstyle: str = "wavy_long"
    motion: str = "shake"
    motion_amplitude_deg: float = 20.0
    motion_frequency_hz: float = 1.5
    wind: float = 0.0
    blur_samples: int = 3
    shutter: float = 0.5
    frame_step: int = 1
    noise: float = 0.01
    distortion: float = 0.0
    masks: int = 2
    lead_in: float | None = None
    hair_friction: float = 0.0

    def __post_init__(self):
        problems = []
        if not 1 <= self.views <= 21:
            problems.append(f"views={self.views}: use 1..21")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            problems.append(f"size {self.width}x{self.height}: use e.g. 640x480 (320x240..1280x720)")
        if self.frames < 1 or self.strands < 1 or (self.points is not None and self.points < 3):
            problems.append("frames ≥ 1, strands ≥ 1 and points ≥ 3 are required")
        if self.blur_samples < 1 or self.blur_samples % 2 == 0:
            problems.append(f"blur_samples={self.blur_samples}: use an odd number (1, 3, 5)")
        if not 0 <= self.shutter <= 1:
            problems.append(f"shutter={self.shutter}: a fraction of the frame interval, 0..1")
        if self.lead_in is not None and self.lead_in < 0:
            problems.append("lead_in must be ≥ 0 seconds")
        if not self.hair_friction >= 0:
            problems.append(f"hair_friction={self.hair_friction}: a rate in 1/s, ≥ 0")
        if self.frame_step < 1:
            problems.append("frame_step must be ≥ 1")
        if self.motion not in ("shake", "nod", "still"):
            problems.append(f"motion={self.motion!r}: use shake, nod or still")
        if problems:
            raise ValueError("invalid synthetic capture config: " + "; ".join(problems))

    @property
    def lead_in_s(self) -> float:
        """The lead-in in seconds (resolving ``lead_in=None``)."""
        if self.lead_in is not None:
            return float(self.lead_in)
        if self.motion == "still":
            return 0.3
        return 0.5 / self.motion_frequency_hz

    def to_dict(self) -> dict:
        return asdict(self)

    def with_overrides(self, **overrides) -> SynthConfig:
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown synth option(s) {unknown}; known: {sorted(known)}")
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


PRESETS: dict[str, SynthConfig] = {
    # Small enough for `make demo` and the end-to-end test (well under a minute).
    "demo": SynthConfig(views=6, width=320, height=240, frames=20, strands=4000, points=32,
                        hairstyle="wavy_long", motion="shake"),
    # Tiny: unit tests.
    "tiny": SynthConfig(views=3, width=320, height=240, frames=4, strands=200, points=8,
                        hairstyle="straight_short", blur_samples=1, shutter=0.0, masks=1),
    # The speed bar: 12 views, 60 frames, 640×480, 10k strands.
    "standard": SynthConfig(points=25),
    # hair–hair friction: without it neighbouring strands flutter independently in wind
    "wind": SynthConfig(motion="still", wind=4.0, hairstyle="straight_long", hair_friction=50.0),
    "curly": SynthConfig(hairstyle="curly_long", motion="nod"),
    "ponytail": SynthConfig(hairstyle="ponytail", motion="shake"),
    # A calibration recording: a ChArUco board in `frames` poses through the paper's 21-view
    # rig (no head, no hair; see dynhair.synth.calibration). --views/--size/--seed/
    # distortion as another preset's give exactly that preset's cameras.
    "calibration": SynthConfig(views=21, frames=72, fps=30.0, strands=1, masks=0),
    # The paper's scale.
    "paper": SynthConfig(views=21, width=1280, height=720, frames=1200, strands=40000),
}


def get_preset(name: str) -> SynthConfig:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None
